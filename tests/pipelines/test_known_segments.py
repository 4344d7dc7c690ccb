"""Known-segment fusion (``pipelines/known_segments.py``): the counts against ``fit_crf``, the
weights recovered from labels drawn from the model, ties to the most frequent training state,
consecutive segments, and a fold that never reads its test video's labels."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from factorasm.errors import FactorConfigError
from factorasm.pipelines.known_segments import (FusionSettings, SegmentCounts, SegmentVideo, fit_fusion, fold_columns,
                                                run_known_fold)
from factorasm.segmental import SemiMarkovCRF, fit_crf
from factorasm.segmental.posterior import Posterior

V = 4


def _videos(count: int, seed: int, w: tuple[float, float], w_seq: float, transitions: np.ndarray,
            length: int = 8) -> list[SegmentVideo]:
    """Videos whose segment labels are drawn from the chain over evidence ``a`` (informative) and
    ``b`` (noise), each scored ``w_a a + w_b b``, with ``w_seq`` times the given moves."""
    rng = np.random.default_rng(seed)
    priors = np.log(np.full(V, 1.0 / V))
    crf = SemiMarkovCRF(transitions, priors, priors, max_duration=1, w_seq=w_seq)
    videos = []
    for n in range(count):
        a, b = rng.normal(0, 1, (length, V)), rng.normal(0, 1, (length, V))
        (path,) = Posterior(crf, w[0] * a + w[1] * b).sample(1, rng)
        truth = np.array([segment.state for segment in path], dtype=np.intp)
        videos.append(SegmentVideo(f"v{n:03d}", truth, {"a": a, "b": b}, np.arange(length, dtype=float)))
    return videos


def _moves(rng: np.random.Generator) -> np.ndarray:
    moves = rng.gamma(0.5, size=(V, V))
    np.fill_diagonal(moves, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(moves / moves.sum(axis=1, keepdims=True))


def test_the_counts_give_fit_crfs_smoothed_transitions_and_priors() -> None:
    rng = np.random.default_rng(1)
    labels = [rng.permutation(6)[:k] for k in (3, 5, 6, 2)]
    total = sum((SegmentCounts.of(y, 6) for y in labels[1:]), SegmentCounts.of(labels[0], 6))
    for smoothing in (0.01, 0.5):
        crf = fit_crf(labels, 6, max_duration=1, transition_smoothing=smoothing, durations=None,
                      start="counted", end="counted")
        transitions, start, end = total.log_probs(smoothing)
        np.testing.assert_allclose(transitions, crf.transitions.to_dense(), atol=1e-12)
        np.testing.assert_allclose(start, crf.start, atol=1e-12)
        np.testing.assert_allclose(end, crf.end, atol=1e-12)
    assert not np.allclose(total.log_probs(0.01)[0][np.isfinite(crf.transitions.to_dense())],
                           crf.transitions.to_dense()[np.isfinite(crf.transitions.to_dense())])  # control: 0.5 != 0.01


def test_the_fit_recovers_the_evidence_weights_the_labels_were_drawn_with_and_turns_the_sequence_on() -> None:
    moves = _moves(np.random.default_rng(2))
    videos = _videos(300, seed=3, w=(2.0, 0.0), w_seq=1.0, transitions=moves)
    chain = fit_fusion(videos, FusionSettings(("a", "b"), True))
    assert chain.weights["a"] == pytest.approx(2.0, rel=0.15)
    assert abs(chain.weights["b"]) < 0.15 * chain.weights["a"]  # noise gets (almost) no weight
    # counted transitions are not the CRF's own (the labels' moves also follow the evidence), so
    # w_seq need not come back as 1; it must come back clearly on
    assert chain.crf.w_seq > 0.6
    # labels drawn segment by segment (repeats allowed): the independent fit recovers the weight
    rng = np.random.default_rng(4)
    flat = []
    for n in range(300):
        a, b = rng.normal(0, 1, (8, V)), rng.normal(0, 1, (8, V))
        p = np.exp(2.0 * a) / np.exp(2.0 * a).sum(axis=1, keepdims=True)
        truth = np.array([rng.choice(V, p=row) for row in p], dtype=np.intp)
        flat.append(SegmentVideo(f"f{n}", truth, {"a": a, "b": b}, np.zeros(8)))
    alone = fit_fusion(flat, FusionSettings(("a", "b"), False))
    assert alone.weights["a"] == pytest.approx(2.0, rel=0.1) and alone.weights["b"] < 0.2 and alone.crf is None


@pytest.mark.parametrize("w_seq, least_gain, most_gain", [(1.0, 6.0, 100.0), (1e-6, -100.0, 5.0)])
def test_the_sequence_model_gains_on_held_out_videos_only_where_the_labels_follow_the_moves(w_seq, least_gain,
                                                                                           most_gain) -> None:
    moves = _moves(np.random.default_rng(2))
    training = _videos(300, seed=3, w=(1.0, 0.0), w_seq=w_seq, transitions=moves)
    held_out = _videos(200, seed=8, w=(1.0, 0.0), w_seq=w_seq, transitions=moves)
    accuracy = {}
    for sequence_model in (True, False):
        fitted = fit_fusion(training, FusionSettings(("a", "b"), sequence_model))
        accuracy[sequence_model] = 100 * np.mean(np.concatenate([fitted.decode(v) == v.truth for v in held_out]))
    assert least_gain < accuracy[True] - accuracy[False] < most_gain, accuracy


def test_ties_go_to_the_most_frequent_training_state_and_consecutive_segments_differ_with_the_sequence() -> None:
    videos = [SegmentVideo(f"v{n}", np.array(y, dtype=np.intp), {"a": np.zeros((len(y), V))}, np.arange(len(y), dtype=float))
              for n, y in enumerate([[0, 2, 3], [2, 3], [2, 1]])]
    assert fold_columns(videos).tolist() == [2, 3, 0, 1]  # 2 three times, 3 twice, then by index
    test = SegmentVideo("t", np.array([1, 0, 1], dtype=np.intp), {"a": np.zeros((3, V))}, np.zeros(3))
    alone = fit_fusion(videos, FusionSettings(("a",), False))
    assert alone.decode(test).tolist() == [2, 2, 2]  # flat evidence: the most frequent state
    chained = fit_fusion(videos, FusionSettings(("a",), True)).decode(test)
    assert all(a != b for a, b in zip(chained[:-1], chained[1:]))


def test_a_fold_never_reads_its_test_videos_labels() -> None:
    moves = _moves(np.random.default_rng(5))
    videos = _videos(12, seed=6, w=(1.0, 0.5), w_seq=1.0, transitions=moves)

    class Actions:
        states = range(V)

        def frame_labels(self, labels):
            return np.asarray(labels)

    test, training = videos[0], videos[1:]
    relabelled = dataclasses.replace(test, truth=(test.truth + 1) % V)
    for sequence_model in (False, True):
        settings = FusionSettings(("a", "b"), sequence_model)
        (first,) = run_known_fold([test], training, settings, Actions())
        (second,) = run_known_fold([relabelled], training, settings, Actions())
        assert first.predicted.tolist() == second.predicted.tolist()
        assert first.parameters == second.parameters


def test_bad_settings_and_evidence_are_refused() -> None:
    with pytest.raises(FactorConfigError, match="signed term 'c'"):
        FusionSettings(("a",), signed=("c",))
    with pytest.raises(FactorConfigError, match="smoothing_grid"):
        FusionSettings(("a",), smoothing_grid=(0.0,))
    with pytest.raises(FactorConfigError, match="must be finite"):
        SegmentVideo("v", np.array([0, 1]), {"a": np.array([[0.0, np.nan], [0.0, 0.0]])}, np.zeros(2))
    with pytest.raises(FactorConfigError, match="one row per segment"):
        SegmentVideo("v", np.array([0, 1]), {"a": np.zeros((3, 2))}, np.zeros(2))
    video = SegmentVideo("v", np.array([0, 1]), {"a": np.zeros((2, 2))}, np.zeros(2))
    with pytest.raises(FactorConfigError, match="no term 'b'"):
        fit_fusion([video], FusionSettings(("b",)))
