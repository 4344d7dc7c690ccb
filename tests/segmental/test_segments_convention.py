"""One segment convention: the metrics convert labels to segments with segmental's conversion.

``factorasm.segmental.labels_to_segments`` gives ``Segment(state, start, end)`` with ``end``
inclusive; the metrics (``factorasm.evaluation``) read segments through
``factorasm.evaluation.sequences.segments``, which must give the same segments, and measure
overlaps in frames on them. Both are checked against runs found by ``itertools.groupby`` and
IoUs of explicit frame sets; an off-by-one conversion (an exclusive end) is caught.
"""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from factorasm.evaluation import sequences
from factorasm.evaluation.metrics import overlap_score, segments
from factorasm.segmental import Segment, labels_to_segments, segments_to_labels

labels = st.lists(st.integers(0, 3), min_size=1, max_size=30)


def _runs(values: list[int]) -> list[tuple[int, frozenset[int]]]:
    """Maximal runs as (label, set of frames), found without either library conversion."""
    runs, frame = [], 0
    for label, group in itertools.groupby(values):
        length = len(list(group))
        runs.append((label, frozenset(range(frame, frame + length))))
        frame += length
    return runs


def _overlap_by_frame_sets(pred: list[int], true: list[int]) -> float:
    """``overlap_score`` (no background) from explicit frame sets: the mean over true runs of the
    best IoU with a predicted run of the same label."""
    best = [max((Fraction(len(p & g), len(p | g)) for label_p, p in _runs(pred) if label_p == label_g),
                default=Fraction(0)) for label_g, g in _runs(true)]
    return float(100 * sum(best) / len(best))


def disagreement(pred: list[int], true: list[int]) -> str | None:
    """Where the metrics' segments or overlaps differ from segmental's and from frame sets, or ``None``."""
    for values in (pred, true):
        reference = [Segment(label, min(frames), max(frames)) for label, frames in _runs(values)]
        if labels_to_segments(values) != reference:
            return f"labels_to_segments({values}) = {labels_to_segments(values)}, runs {reference}"
        if segments(values) != reference:
            return f"the metrics' segments({values}) = {segments(values)}, segmental's {reference}"
    expected = _overlap_by_frame_sets(pred, true)
    if overlap_score(pred, true) != pytest.approx(expected, rel=1e-12):
        return f"overlap_score({pred}, {true}) = {overlap_score(pred, true)}, by frame sets {expected}"
    return None


@given(st.data())
def test_metrics_segments_are_segmental_segments(data: st.DataObject) -> None:
    pred = data.draw(labels)
    true = data.draw(st.lists(st.integers(0, 3), min_size=len(pred), max_size=len(pred)))
    assert disagreement(pred, true) is None
    assert segments_to_labels(segments(pred)).tolist() == pred  # the inverse reads the same convention


def test_a_segment_is_start_to_end_inclusive() -> None:
    assert segments([4, 4, 4, 2]) == [Segment(4, 0, 2), Segment(2, 3, 3)]
    assert all(type(s) is Segment for s in segments(np.array([1, 1, 0])))


def test_an_off_by_one_conversion_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    """Control: the metrics fed end-exclusive segments (the old evaluation convention) disagree."""
    pred, true = [0, 0, 1, 1, 1], [0, 1, 1, 1, 1]
    assert disagreement(pred, true) is None
    overlap = overlap_score(pred, true)

    def exclusive_end(values: object) -> list[Segment]:
        return [Segment(s.state, s.start, s.end + 1) for s in labels_to_segments(values)]

    monkeypatch.setattr(sequences, "labels_to_segments", exclusive_end)
    found = disagreement(pred, true)
    assert found is not None and "the metrics' segments" in found
    assert overlap_score(pred, true) != overlap  # the IoUs move with it
