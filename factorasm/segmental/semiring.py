"""Semirings for the one segmental dynamic program (the torch-struct idea: Rush, 2020).

The log semiring (``plus`` = log-sum-exp, ``times`` = +) gives log-partition functions; the
max semiring (``plus`` = max) gives Viterbi scores. Both use ``-inf`` as their zero (an
impossible path) and never exponentiate without shifting by a maximum. Back-pointers are not
recorded during the recursion: the Viterbi path is recovered afterwards by recomputing the
arg-max of the few cells on the path (see ``SemiMarkovCRF.decode_segments``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Semiring:
    """``plus(a, b)`` elementwise, ``accumulate(x, axis)`` its running reduction, ``sum(x,
    axis)`` its reduction (``times`` is always +)."""

    name: str
    plus: Callable[[Array, Array], Array]
    accumulate: Callable[..., Array]
    sum: Callable[..., Array]


def _log_sum_exp(x: Array, axis: int) -> Array:
    """log-sum-exp along ``axis`` as ``m + log(sum(exp(x - m)))``; all ``-inf`` gives ``-inf``."""
    peak = np.max(x, axis=axis, keepdims=True)
    safe = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        total = np.log(np.sum(np.exp(x - safe), axis=axis, keepdims=True)) + safe
    return np.squeeze(np.where(np.isfinite(peak), total, peak), axis=axis)


LogSemiring = Semiring("log", np.logaddexp, lambda x, axis: np.logaddexp.accumulate(x, axis=axis), _log_sum_exp)
MaxSemiring = Semiring("max", np.maximum, lambda x, axis: np.maximum.accumulate(x, axis=axis),
                       lambda x, axis: np.max(x, axis=axis))
