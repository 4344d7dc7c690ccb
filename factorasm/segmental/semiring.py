"""Semirings for the one segmental dynamic program (the torch-struct idea: Rush, "Torch-Struct:
Deep Structured Prediction Library", ACL 2020 demos).

The log semiring (``plus`` = log-sum-exp, ``times`` = +) gives log-partition functions; the
max semiring (``plus`` = max) gives Viterbi scores. Both use ``-inf`` as their zero (an
impossible path) and never exponentiate without shifting by a maximum. Back-pointers are not
recorded during the recursion: the Viterbi path is recovered afterwards by recomputing the
arg-max of the few cells on the path (see ``SemiMarkovCRF.decode_segments``).

As torch-struct's semirings own ``matmul``, each semiring here owns the transition product

    beta[b, s] = (+)_{s'} alpha[b, s'] (x) w[s', s]          (B, S) x (S, S) -> (B, S)

for a dense or sparse transition set (:class:`TransitionSet`, implemented by
:class:`factorasm.segmental.transitions.Transitions`), composed from its primitives and the
compiled loops of :mod:`factorasm.segmental.kernels`:

* max: ``max_{s'} alpha[b, s'] + w[s', s]`` over the dense (S, S) matrix, or over the incoming
  edges of each state (CSR by destination) when the set is sparse.
* log: a matrix product in scaled exponential space,
  ``beta = m + c + log(exp(alpha - m) @ exp(w - c))`` with ``m`` the row maximum of ``alpha``
  and ``c`` the column maximum of ``w``: one BLAS (or sparse) product and S exponentials
  instead of S^2. Where the product is below :data:`~factorasm.segmental.kernels.TINY`, terms
  may have underflowed, and those cells are recomputed exactly by log-sum-exp over their
  incoming edges (``-inf`` where no predecessor is alive); above it, each dropped or subnormal
  term is below 2.3e-308 (relative to ``exp(m + c)``), so the relative error of the product
  is under ``S * 2.3e-308 / TINY < S * 1e-27`` beside the rounding of the product itself
  (``S`` ulps).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from factorasm.segmental import kernels
from factorasm.segmental.kernels import Array


class TransitionSet(Protocol):
    """The primitives of a transition set ``w[s_from, s_to]`` that the semiring products compose."""

    @property
    def dense_weights(self) -> Array | None:
        """The (S, S) log weights when the dense path is used, else None (sparse)."""

    @property
    def incoming(self) -> tuple[NDArray[np.intp], NDArray[np.intp], Array]:
        """``(ptr, src, weight)``: the edges into ``s`` are ``ptr[s]:ptr[s+1]``, from ``src`` with
        log weight ``weight``."""

    @property
    def column_peak(self) -> Array:
        """(S,) ``c[s] = max_{s'} w[s', s]`` (0 where nothing enters ``s``)."""

    def exp_product(self, values: Array) -> Array:
        """(B, S) ``values @ exp(w - c)`` for (B, S) ``values`` (0 for absent edges)."""


@dataclass(frozen=True)
class Semiring:
    """``plus(a, b)`` elementwise, ``accumulate(x, axis)`` its running reduction, ``sum(x,
    axis)`` its reduction, ``matmul(alpha, transitions)`` the transition product of the module
    docstring (``times`` is always +)."""

    name: str
    plus: Callable[[Array, Array], Array]
    accumulate: Callable[..., Array]
    sum: Callable[..., Array]
    matmul: Callable[[Array, TransitionSet], Array]


def _log_sum_exp(x: Array, axis: int) -> Array:
    """log-sum-exp along ``axis`` as ``m + log(sum(exp(x - m)))``; all ``-inf`` gives ``-inf``."""
    peak = np.max(x, axis=axis, keepdims=True)
    safe = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        total = np.log(np.sum(np.exp(x - safe), axis=axis, keepdims=True)) + safe
    return np.squeeze(np.where(np.isfinite(peak), total, peak), axis=axis)


def _max_matmul(alpha: Array, transitions: TransitionSet) -> Array:
    """``max_{s'} alpha[b, s'] + w[s', s]`` (dense matrix or incoming edges)."""
    alpha = np.ascontiguousarray(alpha)  # one compiled signature (a batch's row t is strided)
    dense = transitions.dense_weights
    if dense is not None:
        return kernels.max_plus_dense(alpha, dense)
    return kernels.max_plus_incoming(alpha, *transitions.incoming)


def _log_matmul(alpha: Array, transitions: TransitionSet) -> Array:
    """``log sum_{s'} exp(alpha[b, s'] + w[s', s])`` by the scaled product, exact where it may
    have underflowed (module docstring)."""
    alpha = np.ascontiguousarray(alpha)  # one compiled signature (a batch's row t is strided)
    scaled, peak = kernels.shifted_exp(alpha)
    return kernels.log_of_product(transitions.exp_product(scaled), peak, transitions.column_peak, alpha,
                                  *transitions.incoming)


LogSemiring = Semiring("log", np.logaddexp, lambda x, axis: np.logaddexp.accumulate(x, axis=axis), _log_sum_exp,
                       _log_matmul)
MaxSemiring = Semiring("max", np.maximum, lambda x, axis: np.maximum.accumulate(x, axis=axis),
                       lambda x, axis: np.max(x, axis=axis), _max_matmul)
