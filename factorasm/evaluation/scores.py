"""Frame accuracy and the segmental edit and overlap scores (in percent) of one video.

``pred`` and ``true`` are (T,) integer frame-label arrays; segments are those of
:func:`factorasm.evaluation.sequences.segments` (``end`` inclusive); background segments, where
a ``background`` label is given, are removed before a segmental score and neighbours left
behind are not merged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from factorasm.evaluation.checks import as_labels, as_pair, check_background
from factorasm.evaluation.sequences import overlaps, segments, without_background


def accuracy(pred: ArrayLike, true: ArrayLike) -> float:
    """Frame-wise accuracy in percent.

    ``100 * (1/T) * sum_t [pred_t == true_t]``. Every frame counts, background included.

    Parameters
    ----------
    pred, true : array_like of int, shape (T,)
        Predicted and ground-truth frame labels, ``T >= 1``.

    Returns
    -------
    float
        In ``[0, 100]``.

    Raises
    ------
    ValueError
        If either is not a 1-D integer array, the lengths differ, or ``T == 0``.
    """
    p, t = as_pair(pred, true)
    if t.size == 0:
        raise ValueError("true: expected at least one frame for accuracy, got an empty array")
    return 100.0 * float(np.count_nonzero(p == t)) / t.size


def _levenshtein(a: Sequence[int], b: Sequence[int]) -> int:
    """Edit distance with unit insertion, deletion and substitution costs (two-row DP)."""
    if len(a) < len(b):
        a, b = b, a
    row = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        prev_diag, row[0] = row[0], i
        for j, y in enumerate(b, 1):
            cur = min(row[j] + 1, row[j - 1] + 1, prev_diag + (x != y))
            prev_diag, row[j] = row[j], cur
    return row[-1]


def edit_score(pred: ArrayLike, true: ArrayLike, background: int | None = None) -> float:
    """Segmental edit score (Lea, Vidal and Hager, "Learning convolutional action primitives
    for fine-grained action recognition", ICRA 2016: the paper's reference ``lea-icra-2016``).

    With ``P`` and ``G`` the label sequences of the segments of ``pred`` and ``true`` (see
    :func:`~factorasm.evaluation.sequences.segments`), after removing segments labelled ``background``::

        edit = 100 * (1 - Levenshtein(P, G) / max(|P|, |G|))

    with unit costs. ``100`` when ``P`` and ``G`` are both empty, ``0`` when exactly one is.
    Segments are computed before background removal and are not merged afterwards: ``[1, 0,
    1]`` with background 0 gives ``P = (1, 1)``.

    Parameters
    ----------
    pred : array_like of int, shape (T_pred,)
    true : array_like of int, shape (T_true,)
        The lengths may differ: only the segment label sequences are compared.
    background : int, optional
        Label whose segments are ignored in both.

    Returns
    -------
    float
        In ``[0, 100]``; symmetric in ``pred`` and ``true``.
    """
    bg = check_background(background)
    p = [seg.state for seg in without_background(segments(as_labels(pred, "pred")), bg)]
    t = [seg.state for seg in without_background(segments(as_labels(true, "true")), bg)]
    if not p and not t:
        return 100.0
    if not p or not t:
        return 0.0
    return 100.0 * (1.0 - _levenshtein(p, t) / max(len(p), len(t)))


def overlap_score(pred: ArrayLike, true: ArrayLike, background: int | None = None) -> float:
    """Segmental overlap score (Lea, Vidal and Hager, "Learning convolutional action
    primitives for fine-grained action recognition", ICRA 2016; as ``LCTM.metrics.overlap_score``
    computes it, the implementation the paper's authors used).

    For true segments ``g_1..g_G`` and predicted segments ``p_1..p_P`` (background segments
    removed from both), with ``IoU(p, g) = |p ∩ g| / |p ∪ g|`` in frames::

        overlap = 100 * (1/G) * sum_j max_{i : label(p_i) == label(g_j)} IoU(p_i, g_j)

    where the max over no segment is 0. A predicted segment may serve several true segments.
    With no true segments: ``100`` if there are no predicted segments either, else ``0``.

    Parameters
    ----------
    pred, true : array_like of int, shape (T,)
        Same length: IoU is measured on one timeline.
    background : int, optional
        Label whose segments are ignored in both.

    Returns
    -------
    float
        In ``[0, 100]``.
    """
    p, t = as_pair(pred, true)
    bg = check_background(background)
    ps, ts = without_background(segments(p), bg), without_background(segments(t), bg)
    if not ts:
        return 0.0 if ps else 100.0
    if not ps:
        return 0.0
    inter, union, same = overlaps(ps, ts)
    iou = np.where(same, inter / union, 0.0)
    return 100.0 * float(iou.max(axis=0).mean())
