"""Segmental F1 at an IoU threshold (Lea et al., CVPR 2017), per video and pooled over videos.

``pred`` and ``true`` are (T,) integer frame-label arrays on one timeline; segments are those of
:func:`factorasm.evaluation.sequences.segments` (``end`` inclusive) and IoU is measured in
frames. :func:`pooled_f1_at_k` sums the true positives, false positives and false negatives of
every video before the F1, the convention of MS-TCN's evaluation script (Abu Farha and Gall,
CVPR 2019).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike

from factorasm.evaluation.checks import as_pair, check_background, check_k
from factorasm.evaluation.sequences import overlaps, segments, without_background


def f1_counts(pred: ArrayLike, true: ArrayLike, k: float, background: int | None = None) -> tuple[int, int, int]:
    """``(TP, FP, FN)`` of the segmental F1 at IoU threshold ``k`` percent (Lea et al., CVPR 2017).

    With ``tau = k / 100`` and background segments removed from both: take the predicted
    segments in frame order; for each, pick the true segment of the same label with the highest
    IoU (ties: the earliest). It is a true positive if that IoU ``>= tau`` and that true segment
    is not yet matched (it then becomes matched); otherwise, including when no true segment
    has its label, a false positive. ``FN`` is the number of true segments left unmatched, so
    ``TP + FP = P`` and ``TP + FN = G`` (the numbers of predicted and true segments). The test
    ``IoU >= tau`` is exact (rational arithmetic), so ``IoU = 1/10`` passes ``k = 10``.

    Parameters
    ----------
    pred, true : array_like of int, shape (T,)
        Same length: IoU is measured on one timeline.
    k : float
        Threshold in percent, ``0 < k <= 100``.
    background : int, optional
        Label whose segments are ignored in both.

    Returns
    -------
    (int, int, int)
        ``(TP, FP, FN)``, each ``>= 0``.
    """
    p, t = as_pair(pred, true)
    kk = check_k(k)
    bg = check_background(background)
    ps, ts = without_background(segments(p), bg), without_background(segments(t), bg)
    tp = 0
    if ps and ts:
        inter, union, same = overlaps(ps, ts)
        iou = np.where(same, inter / union, -1.0)
        matched = np.zeros(len(ts), dtype=bool)
        threshold = Fraction(kk) / 100
        for i in range(len(ps)):
            j = int(np.argmax(iou[i]))
            if not same[i, j] or matched[j]:
                continue
            if Fraction(int(inter[i, j]), int(union[i, j])) >= threshold:
                matched[j] = True
                tp += 1
    return tp, len(ps) - tp, len(ts) - tp


def f1_from_counts(tp: int, fp: int, fn: int) -> float:
    """``100 * 2 P R / (P + R)`` with ``P = TP / (TP + FP)`` and ``R = TP / (TP + FN)`` (each 0
    when its denominator is 0; the F1 is 0 when ``P + R == 0``), and ``100`` when there are no
    segments at all (``TP = FP = FN = 0``). In ``[0, 100]``; equal to ``100 * 2 TP / (2 TP + FP +
    FN)``."""
    for name, value in (("tp", tp), ("fp", fp), ("fn", fn)):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < 0:
            raise ValueError(f"{name}: expected a non-negative integer count, got {value!r}")
    if tp == fp == fn == 0:
        return 100.0
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    if precision + recall == 0:
        return 0.0
    return 100.0 * 2.0 * precision * recall / (precision + recall)


def f1_at_k(pred: ArrayLike, true: ArrayLike, k: float, background: int | None = None) -> float:
    """Segmental F1 score at IoU threshold ``k`` percent of one video (Lea et al., CVPR 2017,
    "Temporal convolutional networks for action segmentation and detection").

    With ``(TP, FP, FN)`` the matching of :func:`f1_counts`, ``precision = TP / (TP + FP)``,
    ``recall = TP / (TP + FN)`` (each 0 when its denominator is 0) and::

        F1@k = 100 * 2 * precision * recall / (precision + recall)      (0 if P + R == 0)

    ``100`` when there are neither true nor predicted segments (:func:`f1_from_counts`).

    Parameters
    ----------
    pred, true : array_like of int, shape (T,)
        Same length: IoU is measured on one timeline.
    k : float
        Threshold in percent, ``0 < k <= 100`` (the usual values are 10, 25 and 50).
    background : int, optional
        Label whose segments are ignored in both.

    Returns
    -------
    float
        In ``[0, 100]``; non-increasing in ``k``.
    """
    return f1_from_counts(*f1_counts(pred, true, k, background))


def pooled_f1_at_k(preds: Sequence[ArrayLike], trues: Sequence[ArrayLike], k: float,
                   background: int | None = None) -> float:
    """Segmental F1 at ``k`` percent pooled over videos (MS-TCN's convention, Abu Farha and
    Gall, CVPR 2019): with ``(TP_v, FP_v, FN_v)`` the :func:`f1_counts` of video ``v``,

        F1@k pooled = f1_from_counts(sum_v TP_v, sum_v FP_v, sum_v FN_v)

    (:func:`f1_from_counts`), which weighs every segment alike, where the mean of
    :func:`f1_at_k` over videos weighs every video alike.

    Parameters
    ----------
    preds, trues : sequence of array_like of int
        One ``(T_v,)`` prediction and truth per video, ``len(preds) == len(trues) >= 1``.
    k : float
        Threshold in percent, ``0 < k <= 100``.
    background : int, optional
        Label whose segments are ignored.

    Returns
    -------
    float
        In ``[0, 100]``; equal to :func:`f1_at_k` for one video.
    """
    if isinstance(preds, (str, bytes, np.ndarray)) or isinstance(trues, (str, bytes, np.ndarray)):
        raise ValueError(  # noqa: TRY004 - one except ValueError catches every bad argument (module docstring)
            "preds, trues: expected sequences (lists) of per-video label arrays, one per video")
    if len(preds) != len(trues) or not preds:
        raise ValueError(f"preds, trues: expected one prediction per truth, at least one video; "
                         f"got {len(preds)} predictions and {len(trues)} truths")
    totals = np.zeros(3, dtype=np.int64)
    for v, (pred, true) in enumerate(zip(preds, trues)):
        try:
            totals += f1_counts(pred, true, k, background)
        except ValueError as error:
            raise ValueError(f"video {v}: {error}") from None
    return f1_from_counts(*(int(x) for x in totals))
