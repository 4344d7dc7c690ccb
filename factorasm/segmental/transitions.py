"""Segment-to-segment transition log-probabilities, dense or sparse.

Assembly states move one action at a time, so a state has few successors; a sparse edge list
makes the transition step O(E) instead of O(S^2). Either way the step is

    beta[s] = (+)_{s'} alpha[s'] (x) w[s', s]

in the semiring of the caller (log-sum-exp or max), with ``w = -inf`` for impossible moves.
Self-transitions are not allowed (a segment is a maximal run of one state).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import SegmentalInputError
from factorasm.segmental.semiring import Array, LogSemiring, Semiring


class Transitions:
    """Transition log-probabilities ``w[s_from, s_to]`` for ``S`` states.

    Build with :meth:`dense` from an (S, S) array (``-inf`` = impossible; the diagonal must be
    ``-inf``) or with :meth:`sparse` from edge arrays. ``scaled(k)`` multiplies every finite
    weight by ``k`` (the paper's W_seq).
    """

    def __init__(self, num_states: int, src: NDArray[np.intp], dst: NDArray[np.intp], weight: Array,
                 dense_matrix: Array | None) -> None:
        order = np.lexsort((src, dst))
        self.num_states = num_states
        self.src, self.dst, self.weight = src[order], dst[order], weight[order]
        self._dense = dense_matrix
        # reduceat needs one slot per destination: group starts, and which states have any.
        self._has_incoming = np.zeros(num_states, dtype=bool)
        self._has_incoming[self.dst] = True
        self._group_starts = np.searchsorted(self.dst, np.arange(num_states))[self._has_incoming]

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

    @property
    def is_sparse(self) -> bool:
        """Whether the edge-list path is used (fewer than a quarter of all pairs present)."""
        return self._dense is None or self.src.size < self.num_states**2 / 4

    def step(self, semiring: Semiring, alpha: Array) -> tuple[Array, NDArray[np.intp] | None]:
        """``beta[s] = (+)_{s'} alpha[s'] (x) w[s', s]`` for an (S,) ``alpha``; with the max
        semiring also the arg-max predecessor of each ``s`` (-1 where none is possible)."""
        if not self.is_sparse:
            values, arg = semiring.argsum(alpha[:, None] + self._dense, axis=0)
            return values, arg
        beta = np.full(self.num_states, -np.inf)
        if self.src.size == 0:
            return beta, (np.full(self.num_states, -1, dtype=np.intp) if semiring.records_backpointers else None)
        values = alpha[self.src] + self.weight
        peak = np.maximum.reduceat(values, self._group_starts)
        beta[self._has_incoming] = peak
        if semiring is LogSemiring:
            safe = np.where(np.isfinite(peak), peak, 0.0)
            shift = np.repeat(safe, np.diff(np.append(self._group_starts, values.size)))
            totals = np.add.reduceat(np.exp(values - shift), self._group_starts)
            with np.errstate(divide="ignore"):
                beta[self._has_incoming] = np.where(np.isfinite(peak), np.log(totals) + safe, peak)
            return beta, None
        # Max semiring: the first edge of each group that attains the group's maximum.
        best = np.repeat(peak, np.diff(np.append(self._group_starts, values.size)))
        candidate = np.where(values == best, np.arange(values.size), values.size)
        first = np.minimum.reduceat(candidate, self._group_starts)
        arg = np.full(self.num_states, -1, dtype=np.intp)
        arg[self._has_incoming] = np.where(np.isfinite(peak), self.src[np.minimum(first, values.size - 1)], -1)
        return beta, arg


def _check_weights(values: Array, name: str) -> None:
    if np.isnan(values).any():
        raise SegmentalInputError(f"{name} contain NaN at {np.argwhere(np.isnan(values))[0].tolist()}")
    if np.isposinf(values).any():
        raise SegmentalInputError(f"{name} contain +inf at {np.argwhere(np.isposinf(values))[0].tolist()}")
