"""Summaries of per-video scores as the paper's tables print them (``69.0+/-13.3``)."""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike


def mean_std(values: ArrayLike) -> tuple[float, float]:
    """Mean and *population* standard deviation (``ddof=0``) of per-video scores.

    ``mean = (1/n) sum_i x_i`` and ``std = sqrt((1/n) sum_i (x_i - mean)^2)``.

    Parameters
    ----------
    values : array_like of float, shape (n,)
        ``n >= 1`` finite numbers.

    Returns
    -------
    (float, float)
        ``(mean, std)``.

    Raises
    ------
    ValueError
        If ``values`` is empty, not 1-D, not numeric, or holds NaN or infinities.
    """
    expected = "a non-empty 1-D array (or list) of finite numbers"
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"values: expected {expected}, got {values!r} ({exc})") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"values: expected {expected}, got an array of shape {arr.shape}")
    if not np.isfinite(arr).all():
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"values: expected {expected}, got {float(arr[i])} at index {i}")
    return float(arr.mean()), float(arr.std(ddof=0))


def format_mean_std(values: ArrayLike, digits: int = 1) -> str:
    """``'mean+/-std'`` with ``digits`` decimals, as in the paper's tables (``'69.0+/-13.3'``).

    The standard deviation is the population one (``ddof=0``), see :func:`mean_std`.

    Parameters
    ----------
    values : array_like of float, shape (n,)
    digits : int, default 1
        Decimal places, ``>= 0``.

    Returns
    -------
    str
    """
    if isinstance(digits, (bool, np.bool_)) or not isinstance(digits, numbers.Integral) or digits < 0:
        raise ValueError(f"digits: expected a non-negative integer, got {digits!r}")
    mean, std = mean_std(values)
    d = int(digits)
    return f"{mean:.{d}f}+/-{std:.{d}f}"
