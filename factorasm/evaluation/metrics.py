"""Segmentation metrics for frame-wise label sequences, and the paper's ``mean+/-std`` format.

Every metric compares a predicted frame-label array ``pred`` with a ground-truth array
``true``, both 1-D integer arrays of shape ``(T,)`` (lists are accepted). A *segment* is a
maximal run of equal labels, written ``(label, start, end)`` with ``end`` exclusive, so it
covers frames ``start, ..., end - 1`` and has length ``end - start``.

Metrics, all in percent (``0 <= score <= 100``):

- :func:`accuracy`: frame-wise accuracy;
- :func:`edit_score`: segmental edit score and :func:`overlap_score`: segmental overlap
  score, from C. Lea, R. Vidal and G. D. Hager, "Learning convolutional action primitives for
  fine-grained action recognition", ICRA 2016, pp. 1642-1649: the paper (Jones et al.) cites
  it for the edit score (its reference ``lea-icra-2016``) and reports the overlap score beside
  it without a definition; the authors computed both with Lea's LCTM library
  (``LCTM.metrics.edit_score`` and ``LCTM.metrics.overlap_score``, whose source names this ICRA
  paper), and :func:`overlap_score` computes what ``LCTM.metrics.overlap_score`` does. The
  definitions are restated in each docstring;
- :func:`f1_at_k`: segmental F1 at an IoU threshold, from C. Lea, M. D. Flynn, R. Vidal,
  A. Reiter and G. D. Hager, "Temporal convolutional networks for action segmentation and
  detection", CVPR 2017, for one video; :func:`f1_counts` its true positives, false positives
  and false negatives; :func:`pooled_f1_at_k` the F1 of those counts summed over many videos,
  the convention of MS-TCN's evaluation script (Y. Abu Farha and J. Gall, "MS-TCN:
  Multi-stage temporal convolutional network for action segmentation", CVPR 2019), which most
  action-segmentation tables since report. The two differ: the mean over videos weighs every
  video alike, the pooled score weighs every segment alike;
- :func:`video_report`: all of the above for one video.

:func:`action_labels` turns a frame-wise assembly *state* labelling into a frame-wise *action*
labelling, as Jones et al., "Fine-grained activity recognition for assembly videos" (the
paper) obtain action sequences "by taking the difference of consecutive assembly segments".
:func:`mean_std` and :func:`format_mean_std` summarise per-video scores as in the paper's
tables (``69.0+/-13.3``).

Errors on bad input are plain :class:`ValueError` (also for wrong types, so that one ``except
ValueError`` catches every bad argument); the message names the argument, what was expected and
what was received.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Callable, Sequence
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "accuracy",
    "action_labels",
    "edit_score",
    "f1_at_k",
    "f1_counts",
    "f1_from_counts",
    "format_mean_std",
    "mean_std",
    "overlap_score",
    "pooled_f1_at_k",
    "segment_transitions",
    "segments",
    "video_report",
]

Segment = tuple[int, int, int]
"""``(label, start, end_exclusive)``."""

_INT64_MAX = np.iinfo(np.int64).max
_INT64_MIN = np.iinfo(np.int64).min


# --------------------------------------------------------------------------------------------
# validation


def _as_labels(labels: ArrayLike, name: str) -> NDArray[np.int64]:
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


def _as_pair(pred: ArrayLike, true: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Validate ``pred`` and ``true`` as label arrays of one length ``T``."""
    p, t = _as_labels(pred, "pred"), _as_labels(true, "true")
    if p.shape != t.shape:
        raise ValueError(f"pred: expected the same number of frames as true ({t.size}), got {p.size} frames")
    return p, t


def _check_background(background: int | None) -> int | None:
    """``None`` or an integer label (``bool`` is rejected)."""
    if background is None:
        return None
    if isinstance(background, (bool, np.bool_)) or not isinstance(background, numbers.Integral):
        raise ValueError(f"background: expected None or an integer label, got {background!r}")  # noqa: TRY004
    return int(background)


def _check_k(k: float) -> int | float:
    """``k`` is a real percentage with ``0 < k <= 100``."""
    if isinstance(k, (bool, np.bool_)) or not isinstance(k, numbers.Real):
        raise ValueError(f"k: expected an IoU threshold in percent, 0 < k <= 100, got {k!r}")  # noqa: TRY004
    value: int | float = int(k) if isinstance(k, numbers.Integral) else float(k)
    if not (math.isfinite(value) and 0 < value <= 100):
        raise ValueError(f"k: expected an IoU threshold in percent, 0 < k <= 100, got {k!r}")
    return value


# --------------------------------------------------------------------------------------------
# segments


def segments(labels: ArrayLike) -> list[Segment]:
    """Run-length segments of a frame-label array.

    Parameters
    ----------
    labels : array_like of int, shape (T,)
        Frame labels ``y_0, ..., y_{T-1}``.

    Returns
    -------
    list of (int, int, int)
        The maximal runs ``(label, start, end)`` in frame order, ``end`` exclusive: consecutive
        segments satisfy ``end_m == start_{m+1}``, neighbours have different labels, the first
        starts at 0 and the last ends at ``T``. Empty for ``T == 0``. Entries are Python ints.

    Raises
    ------
    ValueError
        If ``labels`` is not a 1-D array of integers (see the module docstring).

    Examples
    --------
    >>> segments([0, 0, 1, 1, 1, 2])
    [(0, 0, 2), (1, 2, 5), (2, 5, 6)]
    """
    arr = _as_labels(labels, "labels")
    if arr.size == 0:
        return []
    starts = np.concatenate(([0], np.flatnonzero(arr[1:] != arr[:-1]) + 1))
    ends = np.concatenate((starts[1:], [arr.size]))
    return [(int(arr[s]), int(s), int(e)) for s, e in zip(starts, ends)]


def _without(segs: list[Segment], background: int | None) -> list[Segment]:
    """Drop segments labelled ``background`` (neighbours left behind are *not* merged)."""
    if background is None:
        return segs
    return [seg for seg in segs if seg[0] != background]


def segment_transitions(labels: ArrayLike) -> list[tuple[int, int, int, int]]:
    """Transitions between consecutive segments of a frame-label array.

    For consecutive segments ``(a, s_{m-1}, e_{m-1})`` and ``(b, s_m, e_m)`` of
    :func:`segments` (so ``e_{m-1} == s_m`` and ``a != b``) the transition is
    ``(a, b, s_m, e_m)``: previous label, new label, and the frames ``[s_m, e_m)`` of the new
    segment (``s_m`` is the boundary frame, the first frame labelled ``b``).

    Parameters
    ----------
    labels : array_like of int, shape (T,)

    Returns
    -------
    list of (int, int, int, int)
        One entry per segment after the first, in frame order (``M - 1`` entries for ``M``
        segments; empty when there are fewer than two segments).

    Examples
    --------
    >>> segment_transitions([5, 5, 7, 7, 7, 9])
    [(5, 7, 2, 5), (7, 9, 5, 6)]
    """
    segs = segments(labels)
    return [(a, b, s, e) for (a, _, _), (b, s, e) in itertools.pairwise(segs)]


def action_labels(state_labels: ArrayLike, action_of: Callable[[int | None, int], int]) -> NDArray[np.int64]:
    """Frame-wise action labels derived from frame-wise assembly-state labels.

    The paper (Jones et al., "Fine-grained activity recognition for assembly videos") derives
    action sequences "by taking the difference of consecutive assembly segments". Exactly: let
    the state labelling have segments ``(s_0, t_0, t_1), (s_1, t_1, t_2), ..., (s_{M-1},
    t_{M-1}, T)`` (see :func:`segments`). Then every frame of segment ``m >= 1`` gets the
    action label ``action_of(s_{m-1}, s_m)`` and every frame of the first segment gets
    ``action_of(None, s_0)`` (no previous state; the callable decides what that means, e.g. the
    action that builds ``s_0`` from the empty assembly, or a "no action" label).

    ``action_of`` is called once per segment, in frame order, with Python ints (or ``None``).
    Neighbouring segments may receive the same action label; they are not merged here.

    Parameters
    ----------
    state_labels : array_like of int, shape (T,)
        Frame-wise state indices.
    action_of : callable (int or None, int) -> int
        ``action_of(previous_state, state)``: the action label of the step into ``state``.

    Returns
    -------
    numpy.ndarray of int64, shape (T,)
        Frame-wise action labels (empty for ``T == 0``; ``action_of`` is then never called).

    Raises
    ------
    ValueError
        If ``state_labels`` is not a 1-D integer array, ``action_of`` is not callable, or it
        returns something other than an integer.

    Examples
    --------
    >>> action_labels([5, 5, 7], lambda a, b: -1 if a is None else 10 * a + b).tolist()
    [-1, -1, 57]
    """
    if not callable(action_of):
        raise ValueError(  # noqa: TRY004
            f"action_of: expected a callable (previous_state, state) -> int, got {action_of!r}"
        )
    segs = segments(_as_labels(state_labels, "state_labels"))
    total = segs[-1][2] if segs else 0
    out = np.empty(total, dtype=np.int64)
    previous: int | None = None
    for state, start, end in segs:
        action = action_of(previous, state)
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, numbers.Integral):
            raise ValueError(  # noqa: TRY004
                f"action_of: expected an integer action label, got {action!r} "
                f"for the step ({previous!r} -> {state}) at frame {start}"
            )
        out[start:end] = int(action)
        previous = state
    return out


# --------------------------------------------------------------------------------------------
# metrics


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
    p, t = _as_pair(pred, true)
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
    :func:`segments`), after removing segments labelled ``background``::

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
    bg = _check_background(background)
    p = [seg[0] for seg in _without(segments(_as_labels(pred, "pred")), bg)]
    t = [seg[0] for seg in _without(segments(_as_labels(true, "true")), bg)]
    if not p and not t:
        return 100.0
    if not p or not t:
        return 0.0
    return 100.0 * (1.0 - _levenshtein(p, t) / max(len(p), len(t)))


def _overlaps(
    pred_segs: list[Segment], true_segs: list[Segment]
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Intersections, unions (frames) and same-label mask, each of shape ``(P, G)``."""
    p = np.array(pred_segs, dtype=np.int64).reshape(-1, 3)
    t = np.array(true_segs, dtype=np.int64).reshape(-1, 3)
    ps, pe = p[:, 1:2], p[:, 2:3]
    ts, te = t[None, :, 1], t[None, :, 2]
    inter = np.clip(np.minimum(pe, te) - np.maximum(ps, ts), 0, None)
    union = (pe - ps) + (te - ts) - inter
    same = p[:, 0:1] == t[None, :, 0]
    return inter, union, same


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
    p, t = _as_pair(pred, true)
    bg = _check_background(background)
    ps, ts = _without(segments(p), bg), _without(segments(t), bg)
    if not ts:
        return 0.0 if ps else 100.0
    if not ps:
        return 0.0
    inter, union, same = _overlaps(ps, ts)
    iou = np.where(same, inter / union, 0.0)
    return 100.0 * float(iou.max(axis=0).mean())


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
    p, t = _as_pair(pred, true)
    kk = _check_k(k)
    bg = _check_background(background)
    ps, ts = _without(segments(p), bg), _without(segments(t), bg)
    tp = 0
    if ps and ts:
        inter, union, same = _overlaps(ps, ts)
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


def video_report(pred: ArrayLike, true: ArrayLike, background: int | None = None) -> dict[str, float]:
    """All metrics of one video.

    Parameters
    ----------
    pred, true : array_like of int, shape (T,)
        ``T >= 1``, same length.
    background : int, optional
        Passed to the segmental metrics; :func:`accuracy` counts every frame.

    Returns
    -------
    dict of str to float
        Keys ``'accuracy'``, ``'edit'``, ``'overlap'``, ``'f1@10'``, ``'f1@25'``, ``'f1@50'``,
        each in ``[0, 100]``.
    """
    p, t = _as_pair(pred, true)
    return {
        "accuracy": accuracy(p, t),
        "edit": edit_score(p, t, background),
        "overlap": overlap_score(p, t, background),
        "f1@10": f1_at_k(p, t, 10, background),
        "f1@25": f1_at_k(p, t, 25, background),
        "f1@50": f1_at_k(p, t, 50, background),
    }


# --------------------------------------------------------------------------------------------
# summaries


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
