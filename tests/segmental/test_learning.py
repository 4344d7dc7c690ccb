"""Learning weights and factor parameters by conditional log-likelihood, and by grid search."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from factorasm.errors import SegmentalInputError
from factorasm.segmental import Posterior, SemiMarkovCRF, labels_to_segments, segments_to_labels
from factorasm.segmental.learning import (
    conditional_log_likelihood,
    fit_weights,
    grid_search,
    log_partition,
    path_terms,
)


def chain_crf(num_states: int = 4, max_duration: int = 8, durations: bool = True, **weights) -> SemiMarkovCRF:
    rng = np.random.default_rng(3)
    matrix = np.log(rng.dirichlet(np.ones(num_states), size=num_states))
    np.fill_diagonal(matrix, -np.inf)
    matrix -= np.log(np.exp(matrix).sum(axis=1, keepdims=True))
    table = np.log(rng.dirichlet(np.ones(max_duration), size=num_states)) if durations else None
    return SemiMarkovCRF(matrix, np.log(np.full(num_states, 1 / num_states)), np.zeros(num_states),
                         max_duration, table, **weights)


def test_log_partition_gradients_equal_finite_differences():
    crf = chain_crf(num_states=3, max_duration=4)
    scores = torch.tensor(np.random.default_rng(0).normal(size=(7, 3)), requires_grad=True)
    weights = torch.tensor([0.8, 1.3, 0.6], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x, w: log_partition(crf, [x], w), (scores, weights), atol=1e-6)


def test_log_partition_gradients_are_the_enumerated_posteriors():
    """README, "Learning": the gradient of log Z comes exactly from the posteriors. By
    enumerating every labelling ``y`` (probability ``p(y) = exp(score(y) - log Z)``):
    ``d log Z / d x[t, s] = w_obs P(y_t = s)`` and ``d log Z / d w = E_p[terms(y)]``, the
    unweighted observation, sequence and duration terms, to 1e-9."""
    crf = chain_crf(num_states=2, max_duration=3, w_obs=0.8, w_seq=1.3, w_dur=0.6)
    scores = np.random.default_rng(10).normal(size=(6, 2))
    values, frames, terms = [], [], []
    for states in itertools.product(range(2), repeat=len(scores)):
        labels = np.array(states)
        value = crf.score(scores, labels_to_segments(labels))
        if not np.isfinite(value):
            continue
        observation, sequence, duration = path_terms(crf, torch.from_numpy(scores), labels)
        values.append(value)
        frames.append(np.eye(2)[labels])
        terms.append([float(observation), sequence, duration])
    probability = np.exp(np.array(values) - np.logaddexp.reduce(values))
    x = torch.tensor(scores, requires_grad=True)
    w = torch.tensor(crf.weights, dtype=torch.float64, requires_grad=True)
    log_z = log_partition(crf, [x], w)
    log_z.sum().backward()
    assert float(log_z.detach()[0]) == pytest.approx(np.logaddexp.reduce(values), abs=1e-9)
    frame_posterior = np.einsum("n,nts->ts", probability, np.array(frames))
    np.testing.assert_allclose(x.grad.numpy(), crf.w_obs * frame_posterior, atol=1e-9)
    np.testing.assert_allclose(w.grad.numpy(), probability @ np.array(terms), atol=1e-9)


def test_gradients_of_a_padded_batch_reach_each_sequence():
    crf = chain_crf()
    rng = np.random.default_rng(1)
    tensors = [torch.tensor(rng.normal(size=(n, 4)), requires_grad=True) for n in (5, 9, 2)]
    log_partition(crf, tensors).sum().backward()
    for x in tensors:
        single = torch.tensor(x.detach().numpy(), requires_grad=True)
        log_partition(crf, [single]).sum().backward()
        np.testing.assert_allclose(x.grad.numpy(), single.grad.numpy(), atol=1e-12)
        # d log Z / d x[t] sums to w_obs over the states: every frame is in exactly one.
        np.testing.assert_allclose(x.grad.numpy().sum(axis=1), crf.w_obs, atol=1e-9)


def test_posterior_samples_follow_the_enumerated_distribution():
    crf = chain_crf(num_states=2, max_duration=3)
    scores = np.random.default_rng(2).normal(size=(5, 2))
    labellings = {}
    for states in itertools.product(range(2), repeat=5):
        segments = labels_to_segments(np.array(states))
        value = crf.score(scores, segments)
        if np.isfinite(value):
            labellings[tuple(states)] = value
    log_z = np.logaddexp.reduce(list(labellings.values()))
    samples = Posterior(crf, scores).sample(10_000, seed=0)
    assert samples == Posterior(crf, scores).sample(10_000, seed=0)  # seeded
    counts: dict[tuple[int, ...], int] = {}
    for segments in samples:
        key = tuple(segments_to_labels(segments).tolist())
        counts[key] = counts.get(key, 0) + 1
    assert set(counts) <= set(labellings)
    for key, value in labellings.items():
        p = np.exp(value - log_z)
        assert abs(counts.get(key, 0) / 10_000 - p) < 4 * np.sqrt(p * (1 - p) / 10_000) + 1e-3


def _sampled_data(crf: SemiMarkovCRF, score_arrays, seed: int):
    rng = np.random.default_rng(seed)
    return [segments_to_labels(Posterior(crf, x).sample(1, rng)[0]) for x in score_arrays]


def test_cll_learning_recovers_the_weights_that_generated_the_labels():
    truth = chain_crf(w_obs=0.6, w_seq=1.6, w_dur=1.2)
    rng = np.random.default_rng(4)
    scores = [rng.normal(size=(40, 4)) * 2 for _ in range(150)]
    labels = _sampled_data(truth, scores, seed=5)
    start = truth.with_weights(1.0, 1.0, 1.0)
    result = fit_weights(start, scores, labels)
    assert result.log_likelihood > float(conditional_log_likelihood(start, scores, labels))
    np.testing.assert_allclose(result.crf.weights, truth.weights, rtol=0.1)
    # The CLL is concave in the weights: no grid point beats the optimum.
    grid = grid_search(start, scores, labels, {"w_obs": [0.4, 0.6, 0.8], "w_seq": [1.2, 1.6, 2.0], "w_dur": [0.8, 1.2, 1.6]})
    assert grid.value <= result.log_likelihood + 1e-6
    assert len(grid.table) == 27


def test_a_factor_parameter_given_as_a_tensor_is_learned_jointly():
    truth = chain_crf(durations=False, w_seq=1.0)
    rng = np.random.default_rng(6)
    features = [rng.normal(size=(30, 4)) for _ in range(120)]
    labels = _sampled_data(truth, [2.5 * f for f in features], seed=7)
    theta = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
    result = fit_weights(truth, lambda: [theta * torch.from_numpy(f) for f in features], labels,
                         learn=["w_seq"], parameters=[theta])
    assert float(theta.detach()) == pytest.approx(2.5, rel=0.05)
    assert result.crf.w_seq == pytest.approx(1.0, rel=0.15)
    assert result.history[-1] >= result.history[0]


def test_grid_search_by_accuracy_and_by_a_callable():
    crf = chain_crf()
    rng = np.random.default_rng(8)
    scores = [rng.normal(size=(20, 4)) for _ in range(5)]
    labels = _sampled_data(crf, scores, seed=9)
    by_accuracy = grid_search(crf, scores, labels, {"w_obs": [0.0, 1.0]}, objective="accuracy")
    assert [row[0]["w_obs"] for row in by_accuracy.table] == [0.0, 1.0]
    assert by_accuracy.value == max(v for _, v in by_accuracy.table)
    first = grid_search(crf, scores, labels, {"w_seq": [0.5, 2.0]}, objective=lambda p, t: 1.0)
    assert first.crf.w_seq == 0.5  # ties keep the first


def test_bad_learning_input_is_refused_by_name():
    crf = chain_crf(num_states=2, max_duration=3)
    scores = np.zeros((4, 2))
    scores[2, 1] = -np.inf
    with pytest.raises(SegmentalInputError, match="sequence 0: frame 2 is labelled 1"):
        conditional_log_likelihood(crf, [scores], [np.array([0, 0, 1, 1])])
    with pytest.raises(SegmentalInputError, match="longer than max_duration"):
        conditional_log_likelihood(crf, [np.zeros((4, 2))], [np.zeros(4, dtype=int)])
    with pytest.raises(SegmentalInputError, match="cannot learn"):
        fit_weights(crf, [np.zeros((4, 2))], [np.array([0, 0, 1, 1])], learn=["w_x"])
    with pytest.raises(SegmentalInputError, match="choose from"):
        grid_search(crf, [np.zeros((4, 2))], [np.array([0, 0, 1, 1])], {"lambda": [1.0]})
    with pytest.raises(SegmentalInputError, match="unknown objective"):
        grid_search(crf, [np.zeros((4, 2))], [np.array([0, 0, 1, 1])], {"w_obs": [1.0]}, objective="f1")
    closed = SemiMarkovCRF(np.array([[-np.inf, 0.0], [-np.inf, -np.inf]]), np.zeros(2), np.zeros(2), 3)
    with pytest.raises(SegmentalInputError, match="probability 0"):
        conditional_log_likelihood(closed, [np.zeros((4, 2))], [np.array([1, 1, 0, 0])])

