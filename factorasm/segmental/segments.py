"""Segments (maximal runs of one state) and frame labels, both ways.

The package's one segment convention: ``Segment(state, start, end)`` covers frames ``start,
..., end`` (``end`` inclusive), so it lasts ``end - start + 1`` frames and the next segment of
a labelling starts at ``end + 1``. The CRF's decoders and posteriors return such segments, the
fitting of durations reads them, and the metrics of :mod:`factorasm.evaluation` convert labels
with :func:`labels_to_segments` (tested against explicit frame sets).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import SegmentalInputError


class Segment(NamedTuple):
    """A segment of frames ``start..end`` (inclusive: ``end - start + 1`` frames) in ``state``."""

    state: int
    start: int
    end: int


def segments_to_labels(segments: Sequence[Segment]) -> NDArray[np.intp]:
    """(T,) frame labels of contiguous segments covering 0..T-1."""
    labels = np.empty(segments[-1].end + 1, dtype=np.intp)
    for state, first, last in segments:
        labels[first:last + 1] = state
    return labels


def labels_to_segments(labels: ArrayLike) -> list[Segment]:
    """Maximal runs of a (T,) integer label array, in frame order: the first starts at 0, the
    last ends at ``T - 1`` (inclusive ends, module docstring)."""
    array = np.asarray(labels)
    if array.ndim != 1 or array.size == 0:
        raise SegmentalInputError(f"labels must be a non-empty 1-D array, got shape {array.shape}")
    cuts = np.flatnonzero(np.diff(array)) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts - 1, [array.size - 1]])
    return [Segment(int(array[a]), int(a), int(b)) for a, b in zip(starts, ends)]
