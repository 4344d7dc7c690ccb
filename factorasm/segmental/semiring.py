"""Semirings for the one segmental dynamic program (the torch-struct idea: Rush, 2020).

The log semiring (``plus`` = log-sum-exp, ``times`` = +) gives log-partition functions; the
max semiring (``plus`` = max) gives Viterbi scores. Both use ``-inf`` as their zero (an
impossible path) and never exponentiate without shifting by a maximum. Back-pointers are not
recorded during the recursion: the Viterbi path is recovered afterwards by recomputing the
arg-max of the few cells on the path (see ``SemiMarkovCRF.decode_segments``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class LogSemiring:
    """``plus`` = log-sum-exp, computed as ``m + log(sum(exp(x - m)))`` with ``m = max(x)``."""

    name = "log"

    @staticmethod
    def plus(a: Array, b: Array) -> Array:
        """Elementwise ``log(exp(a) + exp(b))`` (``-inf`` with ``-inf`` gives ``-inf``)."""
        return np.logaddexp(a, b)

    @staticmethod
    def accumulate(x: Array, axis: int) -> Array:
        """Running log-sum-exp along ``axis`` (``np.logaddexp.accumulate``)."""
        return np.logaddexp.accumulate(x, axis=axis)

    @staticmethod
    def sum(x: Array, axis: int) -> Array:
        """log-sum-exp along ``axis``; all ``-inf`` gives ``-inf`` (no warning, no NaN)."""
        peak = np.max(x, axis=axis, keepdims=True)
        safe = np.where(np.isfinite(peak), peak, 0.0)
        with np.errstate(divide="ignore"):
            total = np.log(np.sum(np.exp(x - safe), axis=axis, keepdims=True)) + safe
        return np.squeeze(np.where(np.isfinite(peak), total, peak), axis=axis)


class MaxSemiring:
    """``plus`` = max (the Viterbi semiring)."""

    name = "max"

    @staticmethod
    def plus(a: Array, b: Array) -> Array:
        """Elementwise maximum."""
        return np.maximum(a, b)

    @staticmethod
    def accumulate(x: Array, axis: int) -> Array:
        """Running maximum along ``axis``."""
        return np.maximum.accumulate(x, axis=axis)

    @staticmethod
    def sum(x: Array, axis: int) -> Array:
        """Maximum along ``axis``."""
        return np.max(x, axis=axis)


Semiring = type[LogSemiring] | type[MaxSemiring]
