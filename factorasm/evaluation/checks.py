"""Checks of the metrics' arguments: frame-label arrays, a background label, an IoU threshold.

Errors are plain :class:`ValueError` (also for wrong types, so that one ``except ValueError``
catches every bad argument of :mod:`factorasm.evaluation.metrics`); the message names the
argument, what was expected and what was received.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

_INT64_MAX = np.iinfo(np.int64).max


def as_labels(labels: ArrayLike, name: str) -> NDArray[np.int64]:
    """Check that ``labels`` is a 1-D array of integer labels and return it as ``int64``.

    Integer arrays and lists are accepted as they are; float arrays are accepted only when every
    entry is finite and integral (``[0.0, 1.0]``). Booleans, NaN, infinities, non-integral
    floats, strings, objects and arrays of any other dimension are rejected.
    """
    expected = "a 1-D array (or list) of integer frame labels"
    if isinstance(labels, (str, bytes)):
        raise ValueError(f"{name}: expected {expected}, got the string {labels!r}")  # noqa: TRY004
    try:
        arr = np.asarray(labels)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected {expected}, got an object that is not an array ({exc})") from exc
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected {expected}, got an array of shape {arr.shape}")
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    kind = arr.dtype.kind
    if kind == "b":
        raise ValueError(f"{name}: expected {expected}, got booleans (dtype bool)")
    if kind in "iu":
        if kind == "u" and int(arr.max()) > _INT64_MAX:
            raise ValueError(f"{name}: expected {expected} within int64, got {int(arr.max())}")
        return arr.astype(np.int64, copy=False)
    if kind == "f":
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{name}: expected {expected}, got {float(arr[i])} at frame {i}")
        bad = arr != np.round(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{name}: expected {expected}, got the non-integer {float(arr[i])} at frame {i}")
        if arr.max() >= 2.0**63 or arr.min() < -(2.0**63):
            raise ValueError(f"{name}: expected {expected} within int64, got values out of range")
        return arr.astype(np.int64)
    raise ValueError(f"{name}: expected {expected}, got an array of dtype {arr.dtype}")


def as_pair(pred: ArrayLike, true: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Validate ``pred`` and ``true`` as label arrays of one length ``T``."""
    p, t = as_labels(pred, "pred"), as_labels(true, "true")
    if p.shape != t.shape:
        raise ValueError(f"pred: expected the same number of frames as true ({t.size}), got {p.size} frames")
    return p, t


def check_background(background: int | None) -> int | None:
    """``None`` or an integer label (``bool`` is rejected)."""
    if background is None:
        return None
    if isinstance(background, (bool, np.bool_)) or not isinstance(background, numbers.Integral):
        raise ValueError(f"background: expected None or an integer label, got {background!r}")  # noqa: TRY004
    return int(background)


def check_k(k: float) -> int | float:
    """``k`` is a real percentage with ``0 < k <= 100``."""
    if isinstance(k, (bool, np.bool_)) or not isinstance(k, numbers.Real):
        raise ValueError(f"k: expected an IoU threshold in percent, 0 < k <= 100, got {k!r}")  # noqa: TRY004
    value: int | float = int(k) if isinstance(k, numbers.Integral) else float(k)
    if not (math.isfinite(value) and 0 < value <= 100):
        raise ValueError(f"k: expected an IoU threshold in percent, 0 < k <= 100, got {k!r}")
    return value

