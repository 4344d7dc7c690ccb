"""Segments of frame-label arrays as the metrics see them, their overlaps, and action labels.

A *segment* is a maximal run of equal labels, :class:`factorasm.segmental.Segment` ``(state,
start, end)`` with ``end`` **inclusive**, as everywhere in the package
(:func:`factorasm.segmental.labels_to_segments` converts): it covers frames ``start, ...,
end``, has length ``end - start + 1``, and consecutive segments satisfy ``end_m + 1 ==
start_{m+1}``. The metrics read a segment's label as ``segment.state``.
"""

from __future__ import annotations

import itertools
import numbers
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.evaluation.checks import as_labels
from factorasm.segmental.segments import Segment, labels_to_segments


def segments(labels: ArrayLike) -> list[Segment]:
    """Run-length segments of a frame-label array, checked as the metrics check labels.

    Parameters
    ----------
    labels : array_like of int, shape (T,)
        Frame labels ``y_0, ..., y_{T-1}`` (integral floats accepted, see
        :func:`~factorasm.evaluation.checks.as_labels`).

    Returns
    -------
    list of Segment
        :func:`factorasm.segmental.labels_to_segments` of the labels: the maximal runs
        ``Segment(state, start, end)`` in frame order, ``end`` inclusive; the first starts at 0
        and the last ends at ``T - 1``. Empty for ``T == 0``. Entries are Python ints.

    Raises
    ------
    ValueError
        If ``labels`` is not a 1-D array of integers.

    Examples
    --------
    >>> [tuple(s) for s in segments([0, 0, 1, 1, 1, 2])]
    [(0, 0, 1), (1, 2, 4), (2, 5, 5)]
    """
    arr = as_labels(labels, "labels")
    return labels_to_segments(arr) if arr.size else []


def without_background(segs: list[Segment], background: int | None) -> list[Segment]:
    """Drop segments labelled ``background`` (neighbours left behind are *not* merged)."""
    if background is None:
        return segs
    return [seg for seg in segs if seg.state != background]


def overlaps(pred_segs: list[Segment], true_segs: list[Segment]
             ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """``(P, G)`` arrays of the frames each predicted and true segment share (``|p ∩ g| =
    max(0, min(end_p, end_g) - max(start_p, start_g) + 1)``), the frames they cover together
    (``|p ∪ g| = |p| + |g| - |p ∩ g|``) and whether their labels are equal."""
    p = np.array(pred_segs, dtype=np.int64).reshape(-1, 3)
    t = np.array(true_segs, dtype=np.int64).reshape(-1, 3)
    ps, pe = p[:, 1:2], p[:, 2:3]
    ts, te = t[None, :, 1], t[None, :, 2]
    inter = np.clip(np.minimum(pe, te) - np.maximum(ps, ts) + 1, 0, None)
    union = (pe - ps + 1) + (te - ts + 1) - inter
    same = p[:, 0:1] == t[None, :, 0]
    return inter, union, same


def segment_transitions(labels: ArrayLike) -> list[tuple[int, int, int, int]]:
    """Transitions between consecutive segments of a frame-label array.

    For consecutive segments ``(a, s_{m-1}, e_{m-1})`` and ``(b, s_m, e_m)`` of
    :func:`segments` (so ``e_{m-1} + 1 == s_m`` and ``a != b``) the transition is
    ``(a, b, s_m, e_m)``: previous label, new label, and the frames ``s_m..e_m`` (inclusive) of
    the new segment (``s_m`` is the boundary frame, the first frame labelled ``b``).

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
    [(5, 7, 2, 4), (7, 9, 5, 5)]
    """
    return [(a.state, b.state, b.start, b.end) for a, b in itertools.pairwise(segments(labels))]


def action_labels(state_labels: ArrayLike, action_of: Callable[[int | None, int], int]) -> NDArray[np.int64]:
    """Frame-wise action labels derived from frame-wise assembly-state labels.

    The paper (Jones et al., "Fine-grained activity recognition for assembly videos") derives
    action sequences "by taking the difference of consecutive assembly segments". Exactly: let
    the state labelling have segments ``(s_0, t_0, t_1 - 1), (s_1, t_1, t_2 - 1), ..., (s_{M-1},
    t_{M-1}, T - 1)`` (see :func:`segments`). Then every frame of segment ``m >= 1`` gets the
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
    segs = segments(as_labels(state_labels, "state_labels"))
    out = np.empty(segs[-1].end + 1 if segs else 0, dtype=np.int64)
    previous: int | None = None
    for state, start, end in segs:
        action = action_of(previous, state)
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, numbers.Integral):
            raise ValueError(  # noqa: TRY004
                f"action_of: expected an integer action label, got {action!r} "
                f"for the step ({previous!r} -> {state}) at frame {start}"
            )
        out[start:end + 1] = int(action)
        previous = state
    return out
