"""The known-segment chain (``segmental/chain.py``) against the semi-Markov CRF it is a case of:
``log Z`` and the marginals against :class:`SemiMarkovCRF` with one frame per segment and
``max_duration = 1``, ``d log Z / d w_seq`` against finite differences, and the batch order."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from factorasm.errors import SegmentalInputError
from factorasm.segmental import SemiMarkovCRF, marginals
from factorasm.segmental.chain import ChainBatch

V = 5


def _chains(rng: np.random.Generator, count: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Random normalised transitions (diagonal and one more move impossible) and priors."""
    chains = []
    for _ in range(count):
        moves = rng.gamma(1.0, size=(V, V))
        np.fill_diagonal(moves, 0.0)
        moves[0, 1] = 0.0
        with np.errstate(divide="ignore"):
            transitions = np.log(moves / moves.sum(axis=1, keepdims=True))
        start, end = rng.dirichlet(np.ones(V)), rng.dirichlet(np.ones(V))
        chains.append((transitions, np.log(start), np.log(end)))
    return chains


@pytest.fixture
def batch() -> tuple[ChainBatch, np.ndarray, list]:
    rng = np.random.default_rng(4)
    lengths = [3, 1, 6, 4]
    chains = _chains(rng, len(lengths))
    scores = rng.normal(0.0, 2.0, size=(len(lengths), max(lengths), V))
    return ChainBatch.create(lengths, chains), scores, chains


def _crf(chain: tuple, w_seq: float) -> SemiMarkovCRF:
    transitions, start, end = chain
    return SemiMarkovCRF(transitions, start, end, max_duration=1, w_seq=w_seq)


@pytest.mark.parametrize("w_seq", [0.3, 1.0, 4.0])
def test_log_z_and_marginals_equal_the_semi_markov_crf_with_one_frame_per_segment(batch, w_seq) -> None:
    chain_batch, scores, chains = batch
    total, posterior, _ = chain_batch.forward_backward(scores, w_seq)
    for n, (length, chain) in enumerate(zip([3, 1, 6, 4], chains)):
        crf = _crf(chain, w_seq)
        assert total[n] == pytest.approx(crf.log_partition(scores[n, :length]), abs=1e-9)
        np.testing.assert_allclose(posterior[n, :length], marginals(crf, scores[n, :length]), atol=1e-9)
        assert (posterior[n, length:] == 0).all()  # padding


def test_the_w_seq_gradient_equals_finite_differences_and_the_score_gradient_the_marginals(batch) -> None:
    chain_batch, scores, _ = batch
    w_seq = torch.tensor(0.7, dtype=torch.float64, requires_grad=True)
    x = torch.tensor(scores, requires_grad=True)
    chain_batch.log_partition(x, w_seq).sum().backward()
    step = 1e-6
    up = chain_batch.forward_backward(scores, 0.7 + step)[0].sum()
    down = chain_batch.forward_backward(scores, 0.7 - step)[0].sum()
    assert float(w_seq.grad) == pytest.approx((up - down) / (2 * step), rel=1e-6)
    np.testing.assert_allclose(x.grad.numpy(), chain_batch.forward_backward(scores, 0.7)[1], atol=1e-12)
    # the control: the finite difference of another batch's log Z is not this gradient
    other = ChainBatch.create([3, 1, 6, 4], _chains(np.random.default_rng(9), 4))
    moved = (other.forward_backward(scores, 0.7 + step)[0].sum() - other.forward_backward(scores, 0.7 - step)[0].sum())
    assert float(w_seq.grad) != pytest.approx(moved / (2 * step), rel=1e-3)


def test_results_come_back_in_the_given_order_whatever_the_lengths(batch) -> None:
    chain_batch, scores, chains = batch
    total, posterior, expected = chain_batch.forward_backward(scores, 1.3)
    flipped = ChainBatch.create([4, 6, 1, 3], chains[::-1])
    total_flipped, posterior_flipped, expected_flipped = flipped.forward_backward(scores[::-1], 1.3)
    np.testing.assert_allclose(total_flipped, total[::-1], atol=1e-12)
    np.testing.assert_allclose(posterior_flipped, posterior[::-1], atol=1e-12)
    assert expected_flipped == pytest.approx(expected, rel=1e-12)


def test_bad_batches_are_refused() -> None:
    chains = _chains(np.random.default_rng(0), 2)
    with pytest.raises(SegmentalInputError, match="one length >= 1 per chain"):
        ChainBatch.create([3, 0], chains)
    transitions, start, end = chains[0]
    with pytest.raises(SegmentalInputError, match="finite"):
        ChainBatch.create([2], [(transitions, np.full(V, -np.inf), end)])
    with pytest.raises(SegmentalInputError, match="scores of shape"):
        ChainBatch.create([3, 2], chains).forward_backward(np.zeros((2, 2, V)), 1.0)
