"""The semi-Markov CRF against brute-force enumeration of every segmentation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.special import logsumexp

from factorasm.errors import SegmentalInputError
from factorasm.segmental import (
    Posterior,
    Segment,
    SemiMarkovCRF,
    Transitions,
    fit_crf,
    labels_to_segments,
    marginals,
    segments_to_labels,
)
from factorasm.segmental.semiring import MaxSemiring


def all_labellings(crf: SemiMarkovCRF, num_frames: int):
    """Every segmentation of 0..T-1 and every state sequence with no repeated neighbours."""
    for cuts in itertools.product((False, True), repeat=num_frames - 1):
        starts = [0] + [i + 1 for i, cut in enumerate(cuts) if cut]
        ends = [i for i, cut in enumerate(cuts) if cut] + [num_frames - 1]
        for states in itertools.product(range(crf.num_states), repeat=len(starts)):
            if any(a == b for a, b in itertools.pairwise(states)):
                continue
            yield [Segment(s, b, e) for s, b, e in zip(states, starts, ends)]


@st.composite
def problems(draw):
    """A random CRF (dense or sparse, some -inf entries, durations or not) and scores."""
    num_states = draw(st.integers(1, 3))
    num_frames = draw(st.integers(1, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    weights = rng.normal(size=(num_states, num_states))
    weights[rng.random(weights.shape) < 0.25] = -np.inf
    np.fill_diagonal(weights, -np.inf)
    if draw(st.booleans()):
        src, dst = np.nonzero(np.isfinite(weights))
        transitions = Transitions.sparse(num_states, src, dst, weights[src, dst])
    else:
        transitions = Transitions.dense(weights)
    max_duration = rng.integers(1, num_frames + 2, size=num_states)
    durations = rng.normal(size=(num_states, max_duration.max())) if draw(st.booleans()) else None
    start = rng.normal(size=num_states)
    start[rng.random(num_states) < 0.2] = -np.inf
    crf = SemiMarkovCRF(transitions, start, rng.normal(size=num_states), max_duration, durations,
                        w_obs=rng.uniform(0.2, 2), w_seq=rng.uniform(0.2, 2), w_dur=rng.uniform(0.2, 2))
    scores = rng.normal(size=(num_frames, num_states))
    scores[rng.random(scores.shape) < 0.1] = -np.inf
    return crf, scores


@given(problems())
def test_decode_log_partition_and_marginals_equal_enumeration(problem):
    crf, scores = problem
    labellings = list(all_labellings(crf, scores.shape[0]))
    values = np.array([crf.score(scores, segments) for segments in labellings])
    if not np.isfinite(values).any():
        with pytest.raises(SegmentalInputError, match="impossible"):
            crf.decode(scores)
        assert crf.log_partition(scores) == -np.inf
        return
    log_z = logsumexp(values)
    assert crf.log_partition(scores) == pytest.approx(log_z, abs=1e-9)
    best = crf.decode_segments(scores)
    assert crf.score(scores, best) == pytest.approx(values.max(), abs=1e-9)
    assert crf.forward(crf.check_scores(scores, None), MaxSemiring).total[0] == pytest.approx(values.max(), abs=1e-9)
    frames = np.zeros(scores.shape)
    starts = np.zeros(scores.shape)
    ends = np.zeros(scores.shape)
    for segments, value in zip(labellings, values):
        p = np.exp(value - log_z)
        for state, first, last in segments:
            frames[first:last + 1, state] += p
            starts[first, state] += p
            ends[last, state] += p
    every = Posterior(crf, scores).marginals()
    np.testing.assert_allclose(marginals(crf, scores), frames, atol=1e-9)
    np.testing.assert_allclose(every.frames, frames, atol=1e-9)
    np.testing.assert_allclose(every.starts, starts, atol=1e-9)
    np.testing.assert_allclose(every.ends, ends, atol=1e-9)
    assert every.log_partition == pytest.approx(log_z, abs=1e-9)


@given(problems())
def test_segment_and_pair_posteriors_and_expected_terms_equal_enumeration(problem):
    crf, scores = problem
    labellings = list(all_labellings(crf, scores.shape[0]))
    values = np.array([crf.score(scores, segments) for segments in labellings])
    if not np.isfinite(values).any():
        with pytest.raises(SegmentalInputError, match="impossible"):
            Posterior(crf, scores)
        return
    probabilities = np.exp(values - logsumexp(values))
    edges = list(zip(crf.transitions.src.tolist(), crf.transitions.dst.tolist()))
    segment_p: dict[Segment, float] = {}
    counts = np.zeros(len(edges))
    expected = np.zeros(3)
    for segments, p in zip(labellings, probabilities):
        if p == 0:
            continue
        for segment in segments:
            segment_p[segment] = segment_p.get(segment, 0.0) + p
        for a, b in itertools.pairwise(segments):
            counts[edges.index((a.state, b.state))] += p
        expected += p * np.array(unweighted_terms(crf, scores, segments))
    posterior = Posterior(crf, scores)
    every = [Segment(s, b, e) for s in range(crf.num_states) for b in range(scores.shape[0])
             for e in range(b, scores.shape[0])]
    truth = np.array([segment_p.get(segment, 0.0) for segment in every])
    np.testing.assert_allclose(posterior.segment_probability(every), truth, atol=1e-9)
    np.testing.assert_allclose(posterior.transition_counts()[0], counts, atol=1e-9)
    np.testing.assert_allclose(posterior.expected_terms()[0], expected, atol=1e-8)


def unweighted_terms(crf: SemiMarkovCRF, scores, segments) -> tuple[float, float, float]:
    """(observation, sequence, duration) sums of one labelling, before the weights."""
    dense = crf.transitions.to_dense()
    observation = sum(scores[b:e + 1, s].sum() for s, b, e in segments)
    sequence = crf.start[segments[0].state] + crf.end[segments[-1].state] + sum(
        dense[a.state, b.state] for a, b in itertools.pairwise(segments))
    duration = 0.0 if crf.duration_log_prob is None else sum(
        crf.duration_log_prob[s, e - b] for s, b, e in segments)
    return observation, sequence, duration


@given(st.lists(problems(), min_size=1, max_size=4), st.booleans())
def test_a_padded_batch_gives_each_sequence_its_own_results(problem_list, garbage_padding):
    """Problems with one model (the first) and several lengths, padded to the longest."""
    crf = problem_list[0][0]
    sequences = [scores[:, :1].repeat(crf.num_states, axis=1) if scores.shape[1] < crf.num_states
                 else scores[:, :crf.num_states] for _, scores in problem_list]
    lengths = np.array([len(x) for x in sequences])
    batch = np.full((len(sequences), lengths.max(), crf.num_states), np.nan if garbage_padding else 0.0)
    for item, scores in enumerate(sequences):
        batch[item, :len(scores)] = scores
    singles = [crf.log_partition(scores) for scores in sequences]
    np.testing.assert_allclose(crf.log_partition(batch, lengths), singles, atol=1e-9)
    if not np.isfinite(singles).all():
        with pytest.raises(SegmentalInputError, match="sequence"):
            crf.decode(batch, lengths)
        return
    decoded = crf.decode_segments(batch, lengths)
    for scores, path in zip(sequences, decoded):
        assert crf.score(scores, path) == pytest.approx(crf.score(scores, crf.decode_segments(scores)), abs=1e-9)
    frames = marginals(crf, batch, lengths)
    for item, scores in enumerate(sequences):
        np.testing.assert_allclose(frames[item, :len(scores)], marginals(crf, scores), atol=1e-9)
        assert not frames[item, len(scores):].any()


@given(problems(), st.data())
def test_known_segments_mode_equals_enumeration(problem, data):
    crf, scores = problem
    num_frames = scores.shape[0]
    cuts = data.draw(st.lists(st.booleans(), min_size=num_frames - 1, max_size=num_frames - 1))
    starts = [0] + [i + 1 for i, cut in enumerate(cuts) if cut]
    ends = [i for i, cut in enumerate(cuts) if cut] + [num_frames - 1]
    boundaries = list(zip(starts, ends))
    candidates = []
    for states in itertools.product(range(crf.num_states), repeat=len(boundaries)):
        if all(a != b for a, b in itertools.pairwise(states)):
            segments = [Segment(s, b, e) for s, (b, e) in zip(states, boundaries)]
            candidates.append((crf.score(scores, segments), states))
    best = max((c for c in candidates), default=(-np.inf, None), key=lambda c: c[0])
    if not np.isfinite(best[0]):
        with pytest.raises(SegmentalInputError):
            crf.classify_segments(scores, boundaries)
        return
    states = crf.classify_segments(scores, boundaries)
    chosen = [Segment(int(s), b, e) for s, (b, e) in zip(states, boundaries)]
    assert crf.score(scores, chosen) == pytest.approx(best[0], abs=1e-9)


def test_long_sequences_stay_finite_and_normalised():
    rng = np.random.default_rng(1)
    num_states, num_frames = 6, 5000
    weights = np.log(rng.dirichlet(np.ones(num_states - 1), size=num_states))
    matrix = np.full((num_states, num_states), -np.inf)
    for s in range(num_states):
        matrix[s, [k for k in range(num_states) if k != s]] = weights[s]
    crf = SemiMarkovCRF(matrix, np.zeros(num_states), np.zeros(num_states), 40)
    scores = rng.normal(size=(num_frames, num_states)) * 3
    every = Posterior(crf, scores).marginals()
    assert np.isfinite(every.log_partition)
    np.testing.assert_allclose(every.frames.sum(axis=1), 1.0, atol=1e-8)
    assert every.frames.min() > -1e-9
    labels = crf.decode(scores)
    assert labels.shape == (num_frames,)
    assert max(seg.end - seg.start + 1 for seg in labels_to_segments(labels)) <= 40


def test_fit_counts_segments_not_frames():
    sequences = [np.array([0, 0, 0, 1, 1, 2, 2, 2]), np.array([0, 0, 1, 1, 1, 2])]
    crf = fit_crf(sequences, 3, max_duration=[3, 3, 3], end="counted")
    dense = crf.transitions.to_dense()
    assert dense[0, 1] == 0.0 and dense[1, 2] == 0.0  # log 1: 0 -> 1 -> 2 always
    assert np.isneginf(dense[0, 2]) and np.isneginf(np.diag(dense)).all()
    assert crf.start[0] == 0.0 and np.isneginf(crf.start[1:]).all()
    assert crf.end[2] == 0.0 and np.isneginf(crf.end[:2]).all()
    # State 0 lasted 3 and 2 frames: histogram (0, 1, 1) + 1 smoothing over d = 1..3.
    np.testing.assert_allclose(np.exp(crf.duration_log_prob[0]), [1 / 5, 2 / 5, 2 / 5])
    # With flat scores only the sequence model speaks: 0 -> 1 -> 2 over 8 frames, durations
    # (3, 2, 3) or (2, 3, 3) (each (2/5)^3) beat (3, 3, 2) ((2/5)^2 * 1/5).
    assert crf.decode(np.zeros((8, 3))).tolist() in ([0, 0, 0, 1, 1, 2, 2, 2], [0, 0, 1, 1, 1, 2, 2, 2])
    smoothed = fit_crf(sequences, 3, max_duration=3, transition_smoothing=1.0)
    np.testing.assert_allclose(np.exp(smoothed.transitions.to_dense()[0]), [0, 3 / 4, 1 / 4])


def test_segments_and_labels_convert_both_ways():
    labels = np.array([2, 2, 0, 1, 1, 1])
    segments = labels_to_segments(labels)
    assert segments == [Segment(2, 0, 1), Segment(0, 2, 2), Segment(1, 3, 5)]
    assert segments_to_labels(segments).tolist() == labels.tolist()


# -------------------------------------------------------------------------------- bad input
def _crf(num_states: int = 2, max_duration=3) -> SemiMarkovCRF:
    matrix = np.zeros((num_states, num_states))
    np.fill_diagonal(matrix, -np.inf)
    return SemiMarkovCRF(matrix, np.zeros(num_states), np.zeros(num_states), max_duration)


def test_nan_and_shape_errors_name_the_culprit():
    scores = np.zeros((4, 2))
    scores[2, 1] = np.nan
    with pytest.raises(SegmentalInputError, match=r"log_scores\[2, 1\] is NaN"):
        _crf().decode(scores)
    with pytest.raises(SegmentalInputError, match=r"\(T, S=2\)"):
        _crf().log_partition(np.zeros((4, 3)))
    with pytest.raises(SegmentalInputError, match="start must have shape"):
        SemiMarkovCRF(np.full((2, 2), -np.inf), np.zeros(3), np.zeros(2), 2)


def test_duration_bound_below_one_and_self_transitions_are_refused():
    with pytest.raises(SegmentalInputError, match="max_duration must be integers >= 1"):
        _crf(max_duration=0)
    with pytest.raises(SegmentalInputError, match="self-transitions"):
        SemiMarkovCRF(np.zeros((2, 2)), np.zeros(2), np.zeros(2), 2)


def test_transitions_that_rule_out_every_path_name_the_frame():
    # No transitions at all and segments of at most 3 frames: frame 3 cannot be reached.
    crf = SemiMarkovCRF(np.full((2, 2), -np.inf), np.zeros(2), np.zeros(2), 3)
    with pytest.raises(SegmentalInputError, match="frame 3"):
        crf.decode(np.zeros((6, 2)))
    assert crf.log_partition(np.zeros((6, 2))) == -np.inf
    assert crf.decode(np.zeros((3, 2))).tolist() in ([0, 0, 0], [1, 1, 1])


@pytest.mark.parametrize("sparse", [False, True])
def test_blocked_windows_equal_the_table_windows(sparse):
    """Uniform durations take the O(S)-a-step blocked path; a zero duration table the compiled
    O(D*S) table windows. Same model, so same tables, on a long problem with impossible frames."""
    rng = np.random.default_rng(7)
    num_states, num_frames = 5, 300
    weights = rng.normal(size=(num_states, num_states))
    np.fill_diagonal(weights, -np.inf)
    weights[rng.random(weights.shape) < 0.3] = -np.inf
    transitions = Transitions.dense(weights)
    if sparse:
        src, dst = np.nonzero(np.isfinite(weights))
        transitions = Transitions.sparse(num_states, src, dst, weights[src, dst])
    bounds = np.array([7, 7, 3, 12, 1])
    scores = rng.normal(size=(num_frames, num_states))
    scores[rng.random(scores.shape) < 0.05] = -np.inf
    blocked = SemiMarkovCRF(transitions, np.zeros(num_states), np.zeros(num_states), bounds)
    table = SemiMarkovCRF(transitions, np.zeros(num_states), np.zeros(num_states), bounds,
                          np.zeros((num_states, 12)))
    assert blocked.log_partition(scores) == pytest.approx(table.log_partition(scores), rel=1e-12)
    np.testing.assert_allclose(marginals(blocked, scores), marginals(table, scores), atol=1e-10)
    assert blocked.score(scores, blocked.decode_segments(scores)) == pytest.approx(
        table.score(scores, table.decode_segments(scores)), rel=1e-12)


def test_fitted_defaults_let_a_recording_stop_mid_assembly_and_a_segment_outlast_training():
    """``fit``'s defaults hold on new recordings: a recording may stop in a state no training
    video ended in, and a segment twice as long as any training segment stays one segment
    (with the paper's counted end priors it decodes wrongly; with each state's longest segment
    as its bound it cannot decode at all)."""
    training = [np.repeat([0, 1, 2], [6, 5, 6]), np.repeat([0, 1, 2], [5, 6, 5])]
    crf = fit_crf(training, 3)
    stops = np.full((10, 3), -5.0)
    stops[:5, 0] = stops[5:, 1] = 0.0
    assert crf.decode(stops).tolist() == [0] * 5 + [1] * 5
    assert fit_crf(training, 3, end="counted").decode(stops)[-1] == 2
    long = np.full((24, 3), -5.0)
    long[:6, 0] = long[6:18, 1] = long[18:, 2] = 0.0
    expected = [Segment(0, 0, 5), Segment(1, 6, 17), Segment(2, 18, 23)]
    assert labels_to_segments(crf.decode(long)) == expected
    tight = fit_crf(training, 3, max_duration=[6, 6, 6])  # the old default: each state's longest
    with pytest.raises(SegmentalInputError, match="every labelling is impossible"):
        tight.decode(long)
    with pytest.raises(SegmentalInputError, match="end must be one of counted, any"):
        fit_crf(training, 3, end="last")
    with pytest.raises(TypeError, match="fit"):
        fit_crf(training, 3, w_ob=2.0)


def test_the_model_is_frozen_so_its_cached_transitions_cannot_go_stale():
    """Assigning a weight after construction is refused (it would leave the cached scaled
    transitions of the old weight); ``with_weights`` gives a model whose log Z is that of one
    built with the new weight, and a negative weight is refused there too."""
    import dataclasses

    crf = fit_crf([np.repeat([0, 1, 2], [3, 2, 3])], 3, transition_smoothing=1.0)
    scores = np.random.default_rng(0).normal(size=(9, 3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        crf.w_seq = 3.0
    changed = crf.with_weights(w_seq=3.0)
    fresh = SemiMarkovCRF(crf.transitions, crf.start, crf.end, crf.max_duration, crf.duration_log_prob, w_seq=3.0)
    assert changed.log_partition(scores) == pytest.approx(fresh.log_partition(scores), abs=1e-12)
    assert changed.log_partition(scores) != pytest.approx(crf.log_partition(scores))
    with pytest.raises(SegmentalInputError, match="w_seq must be finite and >= 0"):
        crf.with_weights(w_seq=-1.0)
