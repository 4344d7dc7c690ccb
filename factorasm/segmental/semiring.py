"""Semirings for the one segmental dynamic program (the torch-struct idea: Rush, 2020).

The log semiring (``plus`` = log-sum-exp, ``times`` = +) gives log-partition functions; the
max semiring (``plus`` = max) gives Viterbi scores and, through arg-reductions, back-pointers.
Both use ``-inf`` as their zero (an impossible path), and never exponentiate without shifting
by the maximum.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class LogSemiring:
    """``plus`` = log-sum-exp, computed as ``m + log(sum(exp(x - m)))`` with ``m = max(x)``."""

    name = "log"
    records_backpointers = False

    @staticmethod
    def sum(x: Array, axis: int) -> Array:
        """log-sum-exp along ``axis``; all ``-inf`` gives ``-inf`` (no warning, no NaN)."""
        peak = np.max(x, axis=axis, keepdims=True)
        safe = np.where(np.isfinite(peak), peak, 0.0)
        with np.errstate(divide="ignore"):
            total = np.log(np.sum(np.exp(x - safe), axis=axis, keepdims=True)) + safe
        return np.squeeze(np.where(np.isfinite(peak), total, peak), axis=axis)

    @staticmethod
    def argsum(x: Array, axis: int) -> tuple[Array, None]:
        """Like :meth:`sum`; the log semiring records no back-pointers."""
        return LogSemiring.sum(x, axis), None


class MaxSemiring:
    """``plus`` = max; :meth:`argsum` also returns the arg-max (first one on ties)."""

    name = "max"
    records_backpointers = True

    @staticmethod
    def sum(x: Array, axis: int) -> Array:
        """Maximum along ``axis``."""
        return np.max(x, axis=axis)

    @staticmethod
    def argsum(x: Array, axis: int) -> tuple[Array, NDArray[np.intp]]:
        """Maximum and its index along ``axis``."""
        index = np.argmax(x, axis=axis)
        return np.take_along_axis(x, np.expand_dims(index, axis), axis=axis).squeeze(axis), index


Semiring = type[LogSemiring] | type[MaxSemiring]
