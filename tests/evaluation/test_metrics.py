"""Segmentation metrics: hand-worked cases for every metric, edge cases, input errors, properties.

Segments are factorasm.segmental's ``Segment(state, start, end)`` with ``end`` inclusive (the
package's one convention); ``[a, b)`` in comments is the half-open interval of frames a..b-1;
IoU = |intersection| / |union| in frames.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from factorasm.evaluation.metrics import (
    accuracy,
    action_labels,
    edit_score,
    f1_at_k,
    f1_counts,
    f1_from_counts,
    format_mean_std,
    mean_std,
    overlap_score,
    pooled_f1_at_k,
    segment_transitions,
    segments,
    video_report,
)
from factorasm.segmental import labels_to_segments

approx = pytest.approx

# --------------------------------------------------------------------------------------------
# segments and transitions


def test_segments_run_lengths() -> None:
    assert segments([0, 0, 1, 1, 1, 2]) == [(0, 0, 1), (1, 2, 4), (2, 5, 5)]
    # a label may come back after another one: a new segment each time
    assert segments(np.array([3, 3, 4, 3])) == [(3, 0, 1), (4, 2, 2), (3, 3, 3)]
    assert segments([7]) == [(7, 0, 0)]
    assert segments([]) == []
    assert segments([-1, -1, 5]) == [(-1, 0, 1), (5, 2, 2)]
    assert segments([0, 0, 1, 1, 1, 2]) == labels_to_segments([0, 0, 1, 1, 1, 2])  # segmental's own


def test_segments_are_python_ints_and_accept_integral_floats() -> None:
    segs = segments(np.array([2.0, 2.0, 9.0]))
    assert segs == [(2, 0, 1), (9, 2, 2)]
    assert all(type(x) is int for seg in segs for x in seg)
    assert segments(np.array([1, 1, 0], dtype=np.uint8)) == [(1, 0, 1), (0, 2, 2)]


def test_segment_transitions() -> None:
    # segments (5,0,1) (7,2,4) (9,5,5): transitions 5->7 over frames 2..4 and 7->9 over frame 5
    assert segment_transitions([5, 5, 7, 7, 7, 9]) == [(5, 7, 2, 4), (7, 9, 5, 5)]
    assert segment_transitions([4, 4, 4]) == []
    assert segment_transitions([]) == []


# --------------------------------------------------------------------------------------------
# action labels from state labels


def test_action_labels_from_consecutive_states() -> None:
    calls: list[tuple[int | None, int]] = []

    def action_of(prev: int | None, state: int) -> int:
        calls.append((prev, state))
        return -1 if prev is None else 10 * prev + state

    # state segments 5 [0,2), 7 [2,5), 9 [5,6): actions -1, 57, 79 on those frames
    out = action_labels([5, 5, 7, 7, 7, 9], action_of)
    assert out.dtype == np.int64
    assert out.tolist() == [-1, -1, 57, 57, 57, 79]
    assert calls == [(None, 5), (5, 7), (7, 9)]  # once per segment, in order


def test_action_labels_as_state_differences() -> None:
    # states are sets of connected parts; an action is the part added (its index), 0 = none
    states = {0: frozenset(), 1: frozenset({"a"}), 2: frozenset({"a", "b"})}
    part_index = {"a": 1, "b": 2}

    def added(prev: int | None, state: int) -> int:
        before = states[prev] if prev is not None else frozenset()
        (part,) = states[state] - before or {None}
        return part_index.get(part, 0)

    # state 0 [0,2) -> nothing added; state 1 [2,3) -> a; state 2 [3,6) -> b
    assert action_labels([0, 0, 1, 2, 2, 2], added).tolist() == [0, 0, 1, 2, 2, 2]
    # the first segment is built from the empty assembly: state 1 first -> 'a' = 1
    assert action_labels([1, 1, 2], added).tolist() == [1, 1, 2]


def test_action_labels_empty_and_errors() -> None:
    def never(prev: int | None, state: int) -> int:
        raise AssertionError("must not be called")

    out = action_labels([], never)
    assert out.shape == (0,) and out.dtype == np.int64
    with pytest.raises(ValueError, match="action_of"):
        action_labels([1, 2], lambda a, b: 0.5)
    with pytest.raises(ValueError, match="action_of"):
        action_labels([1, 2], lambda a, b: None)
    with pytest.raises(ValueError, match="action_of"):
        action_labels([1, 2], 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="state_labels"):
        action_labels([1.5, 2], lambda a, b: 0)


# --------------------------------------------------------------------------------------------
# the worked example of the brief: true = [0,0,0,1,1,2], pred = [0,0,1,1,1,2]

TRUE_A = [0, 0, 0, 1, 1, 2]  # segments (0,0,2) (1,3,4) (2,5,5)
PRED_A = [0, 0, 1, 1, 1, 2]  # segments (0,0,1) (1,2,4) (2,5,5)


def test_accuracy_worked_example() -> None:
    # frames agree except frame 2: 5 / 6
    assert accuracy(PRED_A, TRUE_A) == approx(5 / 6 * 100)
    assert accuracy([1, 2, 3, 4], [1, 0, 0, 4]) == approx(50.0)
    assert accuracy([1, 1], [2, 2]) == 0.0
    assert accuracy([1, 1], [1, 1]) == 100.0


def test_edit_same_segment_sequence() -> None:
    # both label sequences are (0, 1, 2): Levenshtein 0
    assert edit_score(PRED_A, TRUE_A) == 100.0


def test_edit_reordered_prediction() -> None:
    # true (0, 1, 2), pred (0, 2, 1): two substitutions, and no single edit suffices
    # -> 100 * (1 - 2/3)
    assert edit_score([0, 0, 2, 2, 1, 1], [0, 0, 1, 1, 2, 2]) == approx(100 / 3)
    # pred (1, 2, 0): delete the trailing 0, insert a leading 0 -> also 2 of 3
    assert edit_score([1, 2, 0], [0, 1, 2]) == approx(100 / 3)


def test_edit_normalised_by_longer_sequence() -> None:
    # true (0, 1, 2) over 6 frames; pred (0, 1, 3, 1, 2): delete 3 and one 1 -> distance 2,
    # max length 5 -> 100 * (1 - 2/5) = 60
    assert edit_score([0, 1, 3, 1, 2, 2], [0, 0, 1, 1, 2, 2]) == approx(60.0)
    # the lengths of the frame arrays may differ: only segment sequences count
    assert edit_score([0, 1, 2], [0, 0, 0, 1, 2, 2, 2]) == 100.0


def test_edit_background_removed() -> None:
    true = [0, 1, 1, 0, 2, 2, 0]  # segments 0 1 0 2 0
    pred = [1, 1, 0, 0, 2, 0, 0]  # segments 1 0 2 0
    # background 0: both become (1, 2)
    assert edit_score(pred, true, background=0) == 100.0
    # without it: (1,0,2,0) vs (0,1,0,2,0): insert the leading 0 -> 1 of 5 -> 80
    assert edit_score(pred, true) == approx(80.0)


def test_edit_background_neighbours_not_merged() -> None:
    # pred [1,0,1] with background 0 -> (1, 1); true (1): distance 1, max 2 -> 50
    assert edit_score([1, 0, 1], [1, 1, 1], background=0) == approx(50.0)


def test_overlap_partial_iou() -> None:
    # true 0 [0,3) vs pred 0 [0,2): 2/3; true 1 [3,5) vs pred 1 [2,5): 2/3; true 2: 1
    # mean (2/3 + 2/3 + 1) / 3 = 7/9
    assert overlap_score(PRED_A, TRUE_A) == approx(700 / 9)


def test_overlap_label_must_match_and_pred_may_be_reused() -> None:
    # true 1 [0,2) vs pred 1 [0,4): 2/4; true 2 [2,4): no predicted 2 -> 0; mean 1/4
    assert overlap_score([1, 1, 1, 1], [1, 1, 2, 2]) == approx(25.0)
    # true 1 [0,2) and 1 [3,5) (background 0 between), pred 1 [0,5): each 2/5 -> 40
    assert overlap_score([1, 1, 1, 1, 1], [1, 1, 0, 1, 1], background=0) == approx(40.0)


def test_f1_worked_example_thresholds() -> None:
    # IoUs of pred segments with their true segment: 2/3, 2/3, 1 (all distinct true ones)
    # k=50: 3 TP -> 100.  k=75: only the last passes: TP 1, FP 2, FN 2 -> P = R = 1/3 -> 33.3
    assert f1_at_k(PRED_A, TRUE_A, 50) == approx(100.0)
    assert f1_at_k(PRED_A, TRUE_A, 75) == approx(100 / 3)


# three true segments over 30 frames; pred hits them with IoU 0.2, 0.4 and 0.6, background 0
TRUE_B = [1] * 10 + [2] * 10 + [3] * 10
PRED_B = [1] * 2 + [0] * 8 + [2] * 4 + [0] * 6 + [3] * 6 + [0] * 4


def test_f1_thresholds_10_25_50_differ() -> None:
    # k=10: 0.2, 0.4, 0.6 all pass -> TP 3, FP 0, FN 0 -> 100
    assert f1_at_k(PRED_B, TRUE_B, 10, background=0) == approx(100.0)
    # k=25: 0.2 fails -> TP 2, FP 1, FN 1 -> P = R = 2/3 -> 66.7
    assert f1_at_k(PRED_B, TRUE_B, 25, background=0) == approx(200 / 3)
    # k=50: only 0.6 passes -> TP 1, FP 2, FN 2 -> P = R = 1/3 -> 33.3
    assert f1_at_k(PRED_B, TRUE_B, 50, background=0) == approx(100 / 3)


def test_f1_background_segments_count_when_not_excluded() -> None:
    # background=None: pred also has three 0-segments with no true 0 -> FP 3
    # k=10: TP 3, FP 3, FN 0 -> P = 1/2, R = 1 -> F1 = 2/3
    assert f1_at_k(PRED_B, TRUE_B, 10) == approx(200 / 3)


def test_overlap_and_accuracy_of_threshold_example() -> None:
    # overlap (0.2 + 0.4 + 0.6) / 3 = 0.4; accuracy (2 + 4 + 6) / 30 = 0.4
    assert overlap_score(PRED_B, TRUE_B, background=0) == approx(40.0)
    assert accuracy(PRED_B, TRUE_B) == approx(40.0)


def test_f1_duplicate_prediction_is_false_positive() -> None:
    true = [1] * 6 + [2] * 4  # (1,0,6) (2,6,10)
    pred = [1, 1, 1, 2, 1, 1, 1, 2, 2, 2]  # (1,0,3) (2,3,4) (1,4,7) (2,7,10)
    # (1,0,3) vs (1,0,6): 3/6 -> TP (true 1 matched)
    # (2,3,4) vs (2,6,10): 0 -> FP
    # (1,4,7) vs (1,0,6): 2/7 >= 0.25 but true 1 is taken -> FP (the duplicate)
    # (2,7,10) vs (2,6,10): 3/4 -> TP
    # TP 2, FP 2, FN 0 -> P = 1/2, R = 1 -> F1 = 2/3
    assert f1_at_k(pred, true, 25) == approx(200 / 3)
    assert f1_at_k(pred, true, 50) == approx(200 / 3)
    # k=80: only nothing passes 0.8 -> TP 0 -> 0
    assert f1_at_k(pred, true, 80) == 0.0


def test_f1_greedy_uses_best_true_segment_even_if_matched() -> None:
    # true 1: A [0,10), B [12,20); pred 1: p1 [0,7), p2 [8,13) (0 = background elsewhere)
    true = [1] * 10 + [0, 0] + [1] * 8
    pred = [1] * 7 + [0] + [1] * 5 + [0] * 7
    # p1 vs A: 7/10 -> TP (A matched). p2 vs A: 2/13 ~ 0.154, vs B: 1/12 ~ 0.083.
    # p2's best is A, already matched -> FP, although B would pass k=5. FN = B.
    # TP 1, FP 1, FN 1 -> F1 = 1/2
    assert f1_at_k(pred, true, 5, background=0) == approx(50.0)


def test_f1_threshold_is_inclusive_and_exact() -> None:
    # IoU exactly 1/10, 1/4, 1/2 at k = 10, 25, 50: a true positive each (P = R = 1)
    ten = [1] + [0] * 9
    assert f1_at_k(ten, [1] * 10, 10, background=0) == 100.0
    assert f1_at_k(ten, [1] * 10, 10.5, background=0) == 0.0
    assert f1_at_k([1, 0, 0, 0], [1, 1, 1, 1], 25, background=0) == 100.0
    assert f1_at_k([1, 1, 0, 0], [1, 1, 1, 1], 50, background=0) == 100.0
    assert f1_at_k([1, 1, 0, 0], [1, 1, 1, 1], 50.01, background=0) == 0.0
    assert f1_at_k([1, 1, 1, 1], [1, 1, 1, 1], 100) == 100.0


# --------------------------------------------------------------------------------------------
# F1 pooled over videos (MS-TCN's convention: TP, FP, FN summed, then F1)


def test_f1_counts_of_the_worked_examples() -> None:
    # PRED_A: IoUs 2/3, 2/3, 1 -> k=50: TP 3; k=75: TP 1, FP 2, FN 2
    assert f1_counts(PRED_A, TRUE_A, 50) == (3, 0, 0)
    assert f1_counts(PRED_A, TRUE_A, 75) == (1, 2, 2)
    # PRED_B (background 0): IoUs 0.2, 0.4, 0.6 -> k=25: TP 2, FP 1, FN 1
    assert f1_counts(PRED_B, TRUE_B, 25, background=0) == (2, 1, 1)
    # without background removal, pred's three 0-segments are FPs as well
    assert f1_counts(PRED_B, TRUE_B, 10) == (3, 3, 0)
    assert f1_counts([], [], 50) == (0, 0, 0)


def test_f1_from_counts_by_hand() -> None:
    # P = 2/3, R = 2/5 -> F1 = 2 (4/15) / (16/15) = 1/2 = 2 TP / (2 TP + FP + FN) = 4 / 8
    assert f1_from_counts(2, 1, 3) == approx(50.0)
    assert f1_from_counts(0, 0, 0) == 100.0  # no segments on either side
    assert f1_from_counts(0, 4, 0) == 0.0 and f1_from_counts(0, 0, 4) == 0.0
    for bad in ((-1, 0, 0), (1.5, 0, 0), (True, 0, 0)):
        with pytest.raises(ValueError, match="non-negative integer count"):
            f1_from_counts(*bad)


def test_pooled_f1_differs_from_the_mean_over_videos_by_hand() -> None:
    # video 1 = PRED_A/TRUE_A at k=75: TP 1, FP 2, FN 2, F1 1/3.
    # video 2: one true segment, predicted exactly: TP 1, FP 0, FN 0, F1 1.
    # video 3: PRED_B/TRUE_B without background at k=75: IoUs 0.2, 0.4, 0.6 all fail and the
    #   three 0-segments have no true 0 -> TP 0, FP 6, FN 3, F1 0.
    preds = [PRED_A, [4, 4, 4], PRED_B]
    trues = [TRUE_A, [4, 4, 4], TRUE_B]
    assert [f1_counts(p, t, 75) for p, t in zip(preds, trues)] == [(1, 2, 2), (1, 0, 0), (0, 6, 3)]
    # pooled: TP 2, FP 8, FN 5 -> P = 2/10, R = 2/7 -> F1 = 2 TP / (2 TP + FP + FN) = 4/17
    assert pooled_f1_at_k(preds, trues, 75) == approx(400 / 17)
    # the per-video mean is (1/3 + 1 + 0) / 3 = 4/9: a different number
    assert np.mean([f1_at_k(p, t, 75) for p, t in zip(preds, trues)]) == approx(400 / 9)
    # one video: pooled == per video
    assert pooled_f1_at_k([PRED_B], [TRUE_B], 25, background=0) == f1_at_k(PRED_B, TRUE_B, 25, background=0)
    # a video with no segments at all adds nothing
    assert pooled_f1_at_k(preds + [[0, 0]], trues + [[0, 0]], 75, background=0) == pooled_f1_at_k(
        preds + [[]], trues + [[]], 75, background=0)


def test_pooled_f1_refuses_mismatched_or_empty_inputs() -> None:
    with pytest.raises(ValueError, match="one prediction per truth"):
        pooled_f1_at_k([[1, 1]], [[1, 1], [2, 2]], 50)
    with pytest.raises(ValueError, match="at least one video"):
        pooled_f1_at_k([], [], 50)
    with pytest.raises(ValueError, match="video 1: pred: expected the same number of frames"):
        pooled_f1_at_k([[1], [1, 2]], [[1], [1]], 50)
    with pytest.raises(ValueError, match="sequences"):
        pooled_f1_at_k(np.array([[1, 1]]), [[1, 1]], 50)


# --------------------------------------------------------------------------------------------
# edge cases


def test_single_segment() -> None:
    assert video_report([3, 3, 3, 3], [3, 3, 3, 3]) == {
        "accuracy": 100.0,
        "edit": 100.0,
        "overlap": 100.0,
        "f1@10": 100.0,
        "f1@25": 100.0,
        "f1@50": 100.0,
    }
    pred, true = [3, 3, 5, 5], [3, 3, 3, 3]
    assert accuracy(pred, true) == 50.0
    # (3, 5) vs (3): distance 1, max 2
    assert edit_score(pred, true) == 50.0
    # true 3 [0,4) vs pred 3 [0,2): 2/4
    assert overlap_score(pred, true) == 50.0
    # pred 3: IoU 1/2 -> TP at k=50; pred 5: no true 5 -> FP. TP 1, FP 1, FN 0 -> F1 2/3
    assert f1_at_k(pred, true, 50) == approx(200 / 3)
    # k=75: both FP, true 3 FN -> 0
    assert f1_at_k(pred, true, 75) == 0.0


def test_background_only_in_both() -> None:
    report = video_report([0, 0, 0], [0, 0, 0], background=0)
    # no segments left anywhere: every segmental score is 100; accuracy counts all frames
    assert report == {
        "accuracy": 100.0,
        "edit": 100.0,
        "overlap": 100.0,
        "f1@10": 100.0,
        "f1@25": 100.0,
        "f1@50": 100.0,
    }


def test_prediction_all_background() -> None:
    pred, true = [0, 0, 0, 0], [0, 1, 1, 0]
    report = video_report(pred, true, background=0)
    assert report["accuracy"] == 50.0
    # pred has no segments after removal, true has one: edit 0, overlap 0, F1 0 (TP 0)
    assert report["edit"] == 0.0
    assert report["overlap"] == 0.0
    assert report["f1@10"] == report["f1@25"] == report["f1@50"] == 0.0


def test_truth_all_background_prediction_not() -> None:
    pred, true = [0, 2, 2, 0], [0, 0, 0, 0]
    assert edit_score(pred, true, background=0) == 0.0
    assert overlap_score(pred, true, background=0) == 0.0  # no true segments, one predicted
    assert f1_at_k(pred, true, 10, background=0) == 0.0  # all FP


def test_empty_arrays() -> None:
    assert edit_score([], []) == 100.0
    assert edit_score([], [1]) == 0.0
    assert overlap_score([], []) == 100.0
    assert f1_at_k([], [], 50) == 100.0
    with pytest.raises(ValueError, match="true"):
        accuracy([], [])
    with pytest.raises(ValueError):
        video_report([], [])


def test_video_report_matches_individual_metrics() -> None:
    report = video_report(PRED_B, TRUE_B, background=0)
    assert list(report) == ["accuracy", "edit", "overlap", "f1@10", "f1@25", "f1@50"]
    assert report["accuracy"] == approx(40.0)
    assert report["edit"] == 100.0  # (1, 2, 3) both
    assert report["overlap"] == approx(40.0)
    assert report["f1@10"] == approx(100.0)
    assert report["f1@25"] == approx(200 / 3)
    assert report["f1@50"] == approx(100 / 3)
    assert all(type(v) is float for v in report.values())


# --------------------------------------------------------------------------------------------
# input errors


@pytest.mark.parametrize("metric", [accuracy, overlap_score, lambda p, t: f1_at_k(p, t, 50), video_report])
def test_length_mismatch(metric) -> None:
    with pytest.raises(ValueError, match=r"pred.*same number of frames.*\(3\).*got 2"):
        metric([1, 1], [1, 1, 1])


@pytest.mark.parametrize(
    "bad, fragment",
    [
        ([0, 1.5], "non-integer"),
        ([0.0, float("nan")], "nan"),
        ([0, float("inf")], "inf"),
        ([[0, 1], [1, 0]], r"shape \(2, 2\)"),
        (5, r"shape \(\)"),
        (["a", "b"], "dtype"),
        ("ab", "string"),
        ([True, False], "bool"),
        ([1, None], "dtype object"),
    ],
)
def test_bad_labels_name_the_argument(bad, fragment) -> None:
    with pytest.raises(ValueError, match=rf"^pred: expected a 1-D .*{fragment}"):
        accuracy(bad, [0, 0])
    with pytest.raises(ValueError, match=rf"^true: expected a 1-D .*{fragment}"):
        edit_score([0, 0], bad)
    with pytest.raises(ValueError, match=rf"^labels: .*{fragment}"):
        segments(bad)


def test_non_integer_label_message_names_frame() -> None:
    with pytest.raises(ValueError, match=r"pred: .*non-integer 2\.5 at frame 2"):
        f1_at_k([0, 1, 2.5], [0, 1, 2], 50)


@pytest.mark.parametrize("k", [0, -5, 100.5, 101, float("nan"), float("inf"), True, "50", None])
def test_bad_k(k) -> None:
    with pytest.raises(ValueError, match=r"^k: expected .*0 < k <= 100"):
        f1_at_k([1], [1], k)


@pytest.mark.parametrize("background", [0.5, 0.0, "0", True])
def test_bad_background(background) -> None:
    with pytest.raises(ValueError, match="^background: expected None or an integer"):
        edit_score([1], [1], background=background)
    with pytest.raises(ValueError, match="^background"):
        overlap_score([1], [1], background=background)


def test_numpy_integer_background_and_k_are_accepted() -> None:
    assert f1_at_k(PRED_B, TRUE_B, np.int64(25), background=np.int32(0)) == approx(200 / 3)


# --------------------------------------------------------------------------------------------
# mean and std


def test_mean_std_population() -> None:
    mean, std = mean_std([1, 2, 3, 4])
    # deviations -1.5 -0.5 0.5 1.5: mean square (2.25 + 0.25 + 0.25 + 2.25) / 4 = 1.25
    assert mean == approx(2.5)
    assert std == approx(math.sqrt(1.25))  # ddof=1 would give sqrt(5/3)
    assert mean_std([7.0]) == (7.0, 0.0)


def test_format_mean_std_table_style() -> None:
    # mean (55.7 + 82.3) / 2 = 69.0; population std |82.3 - 55.7| / 2 = 13.3
    assert format_mean_std([55.7, 82.3]) == "69.0+/-13.3"
    assert format_mean_std([55.7, 82.3], digits=2) == "69.00+/-13.30"
    assert format_mean_std([1, 2, 3, 4], digits=0) == "2+/-1"
    assert format_mean_std(np.array([50.0, 50.0])) == "50.0+/-0.0"


@pytest.mark.parametrize("values", [[], [1.0, float("nan")], [[1.0, 2.0]], ["x"]])
def test_mean_std_errors(values) -> None:
    with pytest.raises(ValueError, match="^values: expected"):
        mean_std(values)


@pytest.mark.parametrize("digits", [-1, 1.5, True])
def test_format_digits_error(digits) -> None:
    with pytest.raises(ValueError, match="^digits"):
        format_mean_std([1.0], digits=digits)


# --------------------------------------------------------------------------------------------
# properties

labels = st.lists(st.integers(0, 3), min_size=1, max_size=25)


@st.composite
def label_pairs(draw: st.DrawFn) -> tuple[list[int], list[int]]:
    a = draw(labels)
    b = draw(st.lists(st.integers(0, 3), min_size=len(a), max_size=len(a)))
    return a, b


backgrounds = st.sampled_from([None, 0])


@given(labels, backgrounds)
def test_identical_inputs_score_100(x: list[int], background: int | None) -> None:
    assert all(v == 100.0 for v in video_report(x, x, background).values())
    assert f1_at_k(x, x, 100, background) == 100.0


@given(label_pairs(), backgrounds)
def test_scores_in_range_and_symmetries(pair: tuple[list[int], list[int]], background: int | None) -> None:
    a, b = pair
    report = video_report(a, b, background)
    assert all(0.0 <= v <= 100.0 for v in report.values())
    assert accuracy(a, b) == accuracy(b, a)
    assert edit_score(a, b, background) == approx(edit_score(b, a, background))
    # a stricter threshold can only lose matches (TP non-increasing; TP+FP, TP+FN fixed)
    assert report["f1@10"] >= report["f1@25"] >= report["f1@50"]


@given(labels, labels, backgrounds)
def test_edit_score_different_lengths_in_range(a: list[int], b: list[int], background: int | None) -> None:
    score = edit_score(a, b, background)
    assert 0.0 <= score <= 100.0
    assert score == approx(edit_score(b, a, background))


# --------------------------------------------------------------------------------------------
# where the metrics live


def test_every_metric_is_importable_from_the_package_and_the_old_path() -> None:
    import importlib
    import warnings

    import factorasm.evaluation as evaluation
    from factorasm.evaluation import metrics

    assert {"accuracy", "edit_score", "overlap_score", "f1_at_k", "pooled_f1_at_k", "video_report",
            "format_mean_std", "action_labels"} <= set(metrics.__all__)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        old = importlib.import_module("factorasm.experiments.metrics")
        for name in metrics.__all__:
            assert getattr(evaluation, name) is getattr(metrics, name) is getattr(old, name)
