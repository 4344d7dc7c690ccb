"""Segment-to-segment transition log-probabilities, dense or sparse.

Assembly states move one action at a time, so a state has few successors; a sparse edge list
makes the transition step O(E) instead of O(S^2). Either way the step is

    beta[b, s] = (+)_{s'} alpha[b, s'] (x) w[s', s]

in the caller's semiring, for a batch of B rows, with ``w = -inf`` for impossible moves.
Self-transitions are not allowed (a segment is a maximal run of one state).

The log step is a matrix product in scaled exponential space,
``beta = m + c + log(exp(alpha - m) @ exp(w - c))`` with ``m`` the row maximum of ``alpha`` and
``c`` the column maximum of ``w``: one BLAS (or sparse) product instead of S^2 exponentials.
Where the product is below ``_TINY`` although some predecessor is alive, terms may have
underflowed, and those cells are recomputed exactly by log-sum-exp; above it, the dropped
terms are below 1e-308 each, a relative error under ``S * 1e-28``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import SegmentalInputError
from factorasm.segmental.semiring import Array, LogSemiring, MaxSemiring, Semiring

_TINY = 1e-280


class Transitions:
    """Transition log-probabilities ``w[s_from, s_to]`` for ``S`` states.

    Build with :meth:`dense` from an (S, S) array (``-inf`` = impossible; the diagonal must be
    ``-inf``) or with :meth:`sparse` from edge arrays. ``scaled(k)`` multiplies every finite
    weight by ``k`` (the paper's W_seq). Edges are kept sorted by destination, so the incoming
    edges of ``s`` are ``src[ptr[s]:ptr[s+1]]``.
    """

    def __init__(self, num_states: int, src: NDArray[np.intp], dst: NDArray[np.intp], weight: Array,
                 dense_matrix: Array | None) -> None:
        order = np.lexsort((src, dst))
        self.num_states = num_states
        self.src, self.dst, self.weight = src[order], dst[order], weight[order]
        self._dense = dense_matrix
        self._ptr = np.searchsorted(self.dst, np.arange(num_states + 1))
        self._has_incoming = np.diff(self._ptr) > 0
        self._group_starts = self._ptr[:-1][self._has_incoming]
        # Column maxima c[s] (0 where nothing enters) and exp(w - c) as a sparse (to, from) matrix.
        self._column_peak = np.zeros(num_states)
        if self.src.size:
            self._column_peak[self._has_incoming] = np.maximum.reduceat(self.weight, self._group_starts)
        shape = (num_states, num_states)
        exp_to_from = scipy.sparse.csr_array(
            (np.exp(self.weight - self._column_peak[self.dst]), (self.dst, self.src)), shape=shape)
        self._exp_to_from = exp_to_from if self.is_sparse else exp_to_from.toarray()
        self._adjacency_to_from = scipy.sparse.csr_array((np.ones(self.src.size), (self.dst, self.src)), shape=shape)

    @classmethod
    def dense(cls, matrix: ArrayLike) -> Transitions:
        """From an (S, S) float array of log-probabilities, rows = from, columns = to."""
        w = np.asarray(matrix, dtype=np.float64)
        if w.ndim != 2 or w.shape[0] != w.shape[1]:
            raise SegmentalInputError(f"transitions must be a square (S, S) array, got shape {w.shape}")
        _check_weights(w, "transitions")
        diagonal = np.flatnonzero(np.isfinite(np.diag(w)))
        if diagonal.size:
            raise SegmentalInputError(
                f"transitions[{diagonal[0]}, {diagonal[0]}] = {w[diagonal[0], diagonal[0]]}: "
                f"self-transitions must be -inf (a segment is a maximal run of one state)"
            )
        src, dst = np.nonzero(np.isfinite(w))
        return cls(w.shape[0], src, dst, w[src, dst], w)

    @classmethod
    def sparse(cls, num_states: int, src: ArrayLike, dst: ArrayLike, weight: ArrayLike) -> Transitions:
        """From edges ``src[k] -> dst[k]`` with log-probability ``weight[k]`` (absent = -inf)."""
        src_a = np.asarray(src, dtype=np.intp)
        dst_a = np.asarray(dst, dtype=np.intp)
        weight_a = np.asarray(weight, dtype=np.float64)
        if not (src_a.shape == dst_a.shape == weight_a.shape and src_a.ndim == 1):
            raise SegmentalInputError("sparse transitions need 1-D src, dst and weight of one length")
        if src_a.size and (min(src_a.min(), dst_a.min()) < 0 or max(src_a.max(), dst_a.max()) >= num_states):
            raise SegmentalInputError(f"sparse transitions name a state outside 0..{num_states - 1}")
        if np.any(src_a == dst_a):
            k = int(np.flatnonzero(src_a == dst_a)[0])
            raise SegmentalInputError(f"edge {k} is a self-transition {src_a[k]} -> {dst_a[k]}")
        _check_weights(weight_a, "transition weights")
        if len(set(zip(src_a.tolist(), dst_a.tolist()))) != src_a.size:
            raise SegmentalInputError("sparse transitions repeat an edge")
        keep = np.isfinite(weight_a)
        return cls(num_states, src_a[keep], dst_a[keep], weight_a[keep], None)

    def to_dense(self) -> Array:
        """(S, S) log-probability matrix."""
        matrix = np.full((self.num_states, self.num_states), -np.inf)
        matrix[self.src, self.dst] = self.weight
        return matrix

    def scaled(self, factor: float) -> Transitions:
        """Every weight multiplied by ``factor`` (``-inf`` stays ``-inf``)."""
        dense = None if self._dense is None else np.where(np.isfinite(self._dense), self._dense * factor, -np.inf)
        return Transitions(self.num_states, self.src, self.dst, self.weight * factor, dense)

    def transposed(self) -> Transitions:
        """``w.T``: the same moves read backwards in time."""
        dense = None if self._dense is None else self._dense.T
        return Transitions(self.num_states, self.dst, self.src, self.weight, dense)

    @property
    def is_sparse(self) -> bool:
        """Whether the edge-list path is used (fewer than a quarter of all pairs present)."""
        return self._dense is None or self.src.size < self.num_states**2 / 4

    def step(self, semiring: Semiring, alpha: Array) -> Array:
        """``beta[b, s] = (+)_{s'} alpha[b, s'] (x) w[s', s]`` for a (B, S) ``alpha``."""
        if semiring is LogSemiring:
            return self._log_step(alpha)
        if semiring is not MaxSemiring:
            raise TypeError(f"unknown semiring {semiring!r}")
        if not self.is_sparse:
            return np.max(alpha[:, :, None] + self._dense[None], axis=1)
        beta = np.full(alpha.shape, -np.inf)
        if self.src.size:
            beta[:, self._has_incoming] = np.maximum.reduceat(alpha[:, self.src] + self.weight, self._group_starts, axis=1)
        return beta

    def _log_step(self, alpha: Array) -> Array:
        peak = np.max(alpha, axis=1, keepdims=True)
        peak = np.where(np.isfinite(peak), peak, 0.0)
        product = (self._exp_to_from @ np.exp(alpha - peak).T).T
        beta = np.full(alpha.shape, -np.inf)
        fine = product >= _TINY
        with np.errstate(divide="ignore"):
            beta[fine] = (np.log(product) + peak + self._column_peak)[fine]
        if fine.all():
            return beta
        suspect = ~fine & ((self._adjacency_to_from @ np.isfinite(alpha).T.astype(np.float64)).T > 0)
        for b, s in zip(*np.nonzero(suspect)):
            beta[b, s] = LogSemiring.sum(self.predecessor_values(alpha[b], s)[1], axis=0)
        return beta

    def predecessor_values(self, alpha: Array, state: int) -> tuple[NDArray[np.intp], Array]:
        """For an (S,) ``alpha``: the predecessors ``s'`` of ``state`` and ``alpha[s'] + w[s', state]``."""
        lo, hi = self._ptr[state], self._ptr[state + 1]
        return self.src[lo:hi], alpha[self.src[lo:hi]] + self.weight[lo:hi]

    def best_predecessor(self, alpha: Array, state: int) -> int:
        """``argmax_{s'} alpha[s'] + w[s', state]`` for an (S,) ``alpha`` (-1 if all are -inf)."""
        sources, values = self.predecessor_values(alpha, state)
        if not sources.size or not np.isfinite(values).any():
            return -1
        return int(sources[np.argmax(values)])


def _check_weights(values: Array, name: str) -> None:
    if np.isnan(values).any():
        raise SegmentalInputError(f"{name} contain NaN at {np.argwhere(np.isnan(values))[0].tolist()}")
    if np.isposinf(values).any():
        raise SegmentalInputError(f"{name} contain +inf at {np.argwhere(np.isposinf(values))[0].tolist()}")
