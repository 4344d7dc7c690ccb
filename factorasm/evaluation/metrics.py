"""Segmentation metrics for frame-wise label sequences, and the paper's ``mean+/-std`` format.

Every metric compares a predicted frame-label array ``pred`` with a ground-truth array
``true``, both 1-D integer arrays of shape ``(T,)`` (lists are accepted). A *segment* is a
maximal run of equal labels, :class:`factorasm.segmental.Segment` ``(state, start, end)`` with
``end`` inclusive, the one convention of the package: it covers frames ``start, ..., end`` and
has length ``end - start + 1`` (:func:`~factorasm.evaluation.sequences.segments` checks the
labels and converts them with :func:`factorasm.segmental.labels_to_segments`).

Metrics, all in percent (``0 <= score <= 100``):

- :func:`accuracy`: frame-wise accuracy;
- :func:`edit_score`: segmental edit score and :func:`overlap_score`: segmental overlap
  score, from C. Lea, R. Vidal and G. D. Hager, "Learning convolutional action primitives for
  fine-grained action recognition", ICRA 2016, pp. 1642-1649: the paper (Jones et al.) cites
  it for the edit score (its reference ``lea-icra-2016``) and reports the overlap score beside
  it without a definition; the authors computed both with Lea's LCTM library
  (``LCTM.metrics.edit_score`` and ``LCTM.metrics.overlap_score``, whose source names this ICRA
  paper), and :func:`overlap_score` computes what ``LCTM.metrics.overlap_score`` does. The
  definitions are restated in each docstring (:mod:`factorasm.evaluation.scores`);
- :func:`f1_at_k`: segmental F1 at an IoU threshold, from C. Lea, M. D. Flynn, R. Vidal,
  A. Reiter and G. D. Hager, "Temporal convolutional networks for action segmentation and
  detection", CVPR 2017, for one video; :func:`f1_counts` its true positives, false positives
  and false negatives; :func:`pooled_f1_at_k` the F1 of those counts summed over many videos,
  the convention of MS-TCN's evaluation script (Y. Abu Farha and J. Gall, "MS-TCN:
  Multi-stage temporal convolutional network for action segmentation", CVPR 2019), which most
  action-segmentation tables since report. The two differ: the mean over videos weighs every
  video alike, the pooled score weighs every segment alike (:mod:`factorasm.evaluation.f1`);
- :func:`video_report`: all of the above for one video.

:func:`action_labels` turns a frame-wise assembly *state* labelling into a frame-wise *action*
labelling, as Jones et al., "Fine-grained activity recognition for assembly videos" (the
paper) obtain action sequences "by taking the difference of consecutive assembly segments"
(:mod:`factorasm.evaluation.sequences`). :func:`mean_std` and :func:`format_mean_std`
summarise per-video scores as in the paper's tables (``69.0+/-13.3``,
:mod:`factorasm.evaluation.summaries`).

This module is the public face of those modules: every name of ``__all__`` is importable from
here (and from :mod:`factorasm.evaluation`).

Errors on bad input are plain :class:`ValueError` (also for wrong types, so that one ``except
ValueError`` catches every bad argument); the message names the argument, what was expected and
what was received (:mod:`factorasm.evaluation.checks`).
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from factorasm.evaluation.checks import as_pair
from factorasm.evaluation.f1 import f1_at_k, f1_counts, f1_from_counts, pooled_f1_at_k
from factorasm.evaluation.scores import accuracy, edit_score, overlap_score
from factorasm.evaluation.sequences import action_labels, segment_transitions, segments
from factorasm.evaluation.summaries import format_mean_std, mean_std
from factorasm.segmental.segments import Segment

__all__ = [
    "Segment",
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
    p, t = as_pair(pred, true)
    return {
        "accuracy": accuracy(p, t),
        "edit": edit_score(p, t, background),
        "overlap": overlap_score(p, t, background),
        "f1@10": f1_at_k(p, t, 10, background),
        "f1@25": f1_at_k(p, t, 25, background),
        "f1@50": f1_at_k(p, t, 50, background),
    }
