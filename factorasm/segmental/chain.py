"""Linear chains over known segments, a batch at a time, with exact gradients.

With the segments known, a labelling gives each of a sequence's M segments one state, and
consecutive segments differ (each segment lies between two actions). Its score is

    sum_m x[m, y_m] + w_seq [log pi_start(y_1) + sum_m log A(y_m-1, y_m) + log pi_end(y_M)]

the semi-Markov CRF (:class:`~factorasm.segmental.SemiMarkovCRF`) with one frame per segment and
``max_duration = 1``, ``A`` with ``-inf`` on the diagonal. :class:`ChainBatch` holds B sequences
padded to the longest, each with its own ``A``, ``pi_start`` and ``pi_end`` (cross-fitted
training videos each get transitions counted without themselves), and
:meth:`ChainBatch.log_partition` gives the (B,) ``log Z`` as a torch function of the (B, M, V)
scores and ``w_seq``, differentiable in both.

The recursions run in numpy in exponential space, one batched matrix product a step, each
row scaled by its largest entry and each column of ``exp(w_seq A)`` by its largest move
(``F = exp(w_seq A - peak)``, entries in [0, 1]):

    alpha_1 = w_seq pi_start + x_1,   alpha_m[s] = log sum_s' exp(alpha_m-1[s']) F[s', s] + peak[s] + x_m[s]
    beta_M = w_seq pi_end,            beta_m[s'] = log sum_s F[s', s] exp(x_m+1[s] + peak[s] + beta_m+1[s])

The gradient is the posterior (Lafferty et al., ICML 2001): ``d log Z / d x[m, s]`` is the
marginal ``exp(alpha_m + beta_m - log Z)``, and ``d log Z / d w_seq`` the expected sequence
term, ``sum_m sum_{s', s} xi_m(s', s) A(s', s)`` with the pair marginals ``xi``, plus the start
and end priors' expectations; the pair sum is one more batched product with ``F * A``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from factorasm.errors import SegmentalInputError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ChainBatch:
    """B sequences' chain terms, stored longest first: ``order`` (B,) the given sequence at each
    place, ``lengths`` (B,) segments each, ``transitions`` (B, V, V) unweighted log-probabilities
    (``-inf`` on the diagonal and for impossible moves), ``start`` and ``end`` (B, V) finite
    log-priors. Scores and results are in the given order."""

    order: NDArray[np.intp]
    lengths: NDArray[np.intp]
    transitions: Array
    start: Array
    end: Array

    @classmethod
    def create(cls, lengths: Sequence[int], chains: Sequence[tuple[Array, Array, Array]]) -> ChainBatch:
        """From each sequence's length and ``(A, pi_start, pi_end)``."""
        sizes = np.asarray(lengths, dtype=np.intp)
        if len(sizes) != len(chains) or not len(sizes) or (sizes < 1).any():
            raise SegmentalInputError(f"a chain batch needs one length >= 1 per chain, got {list(sizes)} for "
                                      f"{len(chains)} chains")
        order = np.argsort(-sizes, kind="stable")
        transitions, start, end = (np.stack([np.asarray(chains[n][k], dtype=np.float64) for n in order])
                                   for k in range(3))
        if not (np.isfinite(start).all() and np.isfinite(end).all()):
            raise SegmentalInputError("chain start and end priors must be finite (smooth the counts)")
        return cls(order, sizes[order], transitions, start, end)

    def log_partition(self, scores: torch.Tensor, w_seq: torch.Tensor) -> torch.Tensor:
        """(B,) ``log Z`` for (B, M_max, V) ``scores`` (padding ignored) and a scalar ``w_seq`` > 0."""
        return _ChainLogPartition.apply(scores, w_seq, self)

    @staticmethod
    def _moves_of(transitions: Array, w_seq: float) -> tuple[Array, Array]:
        """``F`` (B, V, V) and ``peak`` (B, V) of ``transitions`` at ``w_seq`` (module docstring)."""
        impossible = np.isneginf(transitions)
        weighted = np.where(impossible, -np.inf, w_seq * np.where(impossible, 0.0, transitions))
        peak = weighted.max(axis=1)
        return np.where(impossible, 0.0, np.exp(weighted - peak[:, None, :])), peak

    def forward_backward(self, scores: Array, w_seq: float) -> tuple[Array, Array, float]:
        """``log Z`` (B,), the segment marginals (B, M_max, V) (0 on padding) and ``d log Z /
        d w_seq`` summed over the batch, for numpy ``scores`` (B, M_max, V). Step ``m`` works on
        the sequences longer than ``m`` only: sorted longest first, they are a prefix (a view)."""
        size, longest, _ = scores.shape
        if size != len(self.lengths) or longest < self.lengths.max():
            raise SegmentalInputError(f"scores of shape {scores.shape} for a batch of lengths {list(self.lengths)}")
        lengths, x, start, end, transitions = self.lengths, scores[self.order], self.start, self.end, self.transitions
        moves, peak = self._moves_of(transitions, w_seq)
        active = [int((lengths > m).sum()) for m in range(longest)]  # sequences still running at step m
        alpha = np.zeros_like(x)
        alpha[:, 0] = w_seq * start + x[:, 0]
        for m in range(1, longest):
            k = active[m]
            alpha[:k, m] = _log_product(alpha[:k, m - 1], moves[:k]) + peak[:k] + x[:k, m]
        last, rows = lengths - 1, np.arange(size)
        total = _log_sum(alpha[rows, last] + w_seq * end)
        beta = np.zeros_like(x)
        beta[rows, last] = w_seq * end
        backwards = np.swapaxes(moves, 1, 2)
        for m in range(longest - 2, -1, -1):
            k = active[m + 1]
            beta[:k, m] = _log_product(x[:k, m + 1] + peak[:k] + beta[:k, m + 1], backwards[:k])
        valid = np.arange(longest)[None, :] <= last[:, None]
        marginals = np.where(valid[:, :, None], np.exp(alpha + beta - total[:, None, None]), 0.0)
        expected = (marginals[:, 0] * start).sum() + (marginals[rows, last] * end).sum()
        weighted_moves = moves * np.where(np.isneginf(transitions), 0.0, transitions)
        for m in range(1, longest):
            k = active[m]
            before, ahead = alpha[:k, m - 1], x[:k, m] + peak[:k] + beta[:k, m]
            a, b = before.max(axis=1, keepdims=True), ahead.max(axis=1, keepdims=True)
            reached = np.matmul(np.exp(before - a)[:, None, :], weighted_moves[:k])[:, 0]
            expected += ((reached * np.exp(ahead - b)).sum(axis=1) * np.exp(a[:, 0] + b[:, 0] - total[:k])).sum()
        back = np.argsort(self.order)
        return total[back], marginals[back], float(expected)


class _ChainLogPartition(torch.autograd.Function):
    """``log Z`` of a :class:`ChainBatch`; its backward pass is the posterior (module docstring)."""

    @staticmethod
    def forward(ctx, scores: torch.Tensor, w_seq: torch.Tensor, batch: ChainBatch) -> torch.Tensor:
        total, marginals, expected = batch.forward_backward(scores.detach().numpy(), float(w_seq))
        ctx.save_for_backward(torch.from_numpy(marginals), torch.tensor(expected, dtype=torch.float64))
        return torch.from_numpy(total)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        marginals, expected = ctx.saved_tensors
        if not torch.all(grad == grad[0]):
            raise SegmentalInputError("the chain's w_seq gradient is kept for the sum of log Z over the batch only")
        return grad[:, None, None] * marginals, grad[0] * expected, None


def _log_product(log_rows: Array, matrix: Array) -> Array:
    """(B, V) ``log sum_i exp(log_rows[b, i]) matrix[b, i, j]``, each row scaled by its largest entry."""
    top = log_rows.max(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        return np.log(np.matmul(np.exp(log_rows - top)[:, None, :], matrix)[:, 0]) + top


def _log_sum(values: Array) -> Array:
    top = values.max(axis=1, keepdims=True)
    return np.log(np.exp(values - top).sum(axis=1)) + top[:, 0]
