"""Segment-to-segment transition log-probabilities, dense or sparse.

Assembly states move one action at a time, so a state has few successors; a sparse edge list
makes the transition product O(E) instead of O(S^2). Either way the product is

    beta[b, s] = (+)_{s'} alpha[b, s'] (x) w[s', s]

in the caller's semiring, for a batch of B rows, with ``w = -inf`` for impossible moves. The
semiring owns it (``semiring.matmul(alpha, transitions)``, see
:mod:`factorasm.segmental.semiring`); a :class:`Transitions` supplies the primitives it
composes: the dense matrix or the edges grouped by destination (CSR), the column maxima ``c``,
and the product with ``exp(w - c)`` (BLAS for the dense path, compiled over the edges for the
sparse one).
Self-transitions are not allowed (a segment is a maximal run of one state).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import SegmentalInputError
from factorasm.segmental import kernels
from factorasm.segmental.kernels import Array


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
        self._dense = None if dense_matrix is None else np.ascontiguousarray(dense_matrix)
        self._ptr = np.searchsorted(self.dst, np.arange(num_states + 1))
        # Column maxima c[s] (0 where nothing enters) and exp(w - c), per edge and, for the
        # dense path, as an (S_from, S_to) matrix for BLAS.
        self._column_peak = np.zeros(num_states)
        has_incoming = np.diff(self._ptr) > 0
        if self.src.size:
            self._column_peak[has_incoming] = np.maximum.reduceat(self.weight, self._ptr[:-1][has_incoming])
        self._exp_weight = np.exp(self.weight - self._column_peak[self.dst])
        self._exp_from_to = None
        if not self.is_sparse:
            self._exp_from_to = np.zeros((num_states, num_states))
            self._exp_from_to[self.src, self.dst] = self._exp_weight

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

    @property
    def dense_weights(self) -> Array | None:
        """The (S, S) matrix when the dense path is used (see :attr:`is_sparse`), else None."""
        return None if self.is_sparse else self._dense

    @property
    def column_peak(self) -> Array:
        """(S,) ``c[s] = max_{s'} w[s', s]``, 0 where nothing enters ``s``."""
        return self._column_peak

    @property
    def incoming(self) -> tuple[NDArray[np.intp], NDArray[np.intp], Array]:
        """``(ptr, src, weight)``: the edges into ``s`` are ``ptr[s]:ptr[s+1]`` (CSR by destination)."""
        return self._ptr, self.src, self.weight

    def exp_product(self, values: Array) -> Array:
        """(B, S) ``values @ exp(w - c)``: BLAS for the dense path, the edge list otherwise."""
        if self._exp_from_to is not None:
            return values @ self._exp_from_to
        return kernels.product_incoming(values, self._ptr, self.src, self._exp_weight)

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
