"""Joint segmentation (``pipelines/joint_segments.py``): segment sums, one model with the
known-segment fusion, the duration choice, the fitted ``w_dur`` at the CLL's maximum, held-out
segmentation that needs the evidence, and a fold that never reads its test video's labels."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from factorasm.errors import FactorConfigError
from factorasm.pipelines.joint_segments import StreamVideo, choose_durations, fit_joint, run_joint_fold
from factorasm.pipelines.known_segments import FusionSettings
from factorasm.segmental.learning import conditional_log_likelihood
from factorasm.segmental.segments import Segment, labels_to_segments

C = 5


def _streams(count: int, seed: int, signal: float = 1.5, seen: float = 0.4) -> list[StreamVideo]:
    """Videos walking a fixed cycle of the C states (each segment 3-14 bins), with evidence ``a``
    (the true state's column raised by ``signal`` on a ``seen`` share of the bins, noise
    everywhere) and ``b`` (noise only)."""
    rng = np.random.default_rng(seed)
    videos = []
    for n in range(count):
        state, labels = int(rng.integers(C)), []
        for _ in range(int(rng.integers(4, 8))):
            labels += [state] * int(np.clip(np.round(rng.lognormal(np.log(7), 0.4)), 3, 14))
            state = (state + 1 + int(rng.random() < 0.2)) % C
        truth = np.array(labels, dtype=np.intp)
        a = rng.normal(0, 1, (len(truth), C))
        shown = rng.random(len(truth)) < seen
        a[np.flatnonzero(shown), truth[shown]] += signal
        b = rng.normal(0, 1, (len(truth), C))
        videos.append(StreamVideo(f"v{n:03d}", truth, {"a": a, "b": b}, np.arange(len(truth)) + 0.5))
    return videos


class _Actions:
    states = range(C)

    def frame_labels(self, state_labels):
        return np.asarray(state_labels, dtype=np.int64)


def test_a_streams_segments_sum_each_term_over_their_bins() -> None:
    (video,) = _streams(1, 0)
    cut = video.segments()
    runs = labels_to_segments(video.truth)
    assert list(cut.truth) == [s for s, _, _ in runs] and len(cut.truth) > 3
    for m, (_, first, last) in enumerate(runs):
        np.testing.assert_allclose(cut.features["a"][m], video.features["a"][first:last + 1].sum(axis=0))
        assert cut.times[m] == video.times[first]
    assert list(video.durations()) == [last - first + 1 for _, first, last in runs]


def test_the_joint_model_scores_a_true_segmentation_as_the_known_segment_fusion_does_plus_durations() -> None:
    training = _streams(12, 1)
    fitted = fit_joint(training, FusionSettings(("a", "b")))
    position = {c: k for k, c in enumerate(fitted.fusion.columns)}
    for video in training[:3]:
        runs = [Segment(position[s], b, e) for s, b, e in labels_to_segments(video.truth)]
        joint = fitted.crf.score(fitted.scores(video), runs)
        cut = video.segments()
        labels = np.array([position[s] for s in cut.truth])
        chain = fitted.fusion.crf
        known = (fitted.fusion.scores(cut)[np.arange(len(labels)), labels].sum()
                 + chain.w_seq * (chain.start[labels[0]] + chain.transitions.to_dense()[labels[:-1], labels[1:]].sum()
                                  + chain.end[labels[-1]]))
        durations = sum(fitted.crf.duration_log_prob[s, e - b] for s, b, e in runs)
        assert joint == pytest.approx(known + fitted.crf.w_dur * durations, rel=1e-9)
        assert abs(durations) > 1  # the duration term is there to be counted


def test_the_fitted_duration_weight_maximises_the_training_likelihood() -> None:
    training = _streams(10, 2)
    fitted = fit_joint(training, FusionSettings(("a", "b")))
    position = np.full(C, -1)
    position[fitted.fusion.columns] = np.arange(len(fitted.fusion.columns))
    scores, labels = [fitted.scores(v) for v in training], [position[v.truth] for v in training]

    def cll(w_dur: float) -> float:
        return float(conditional_log_likelihood(fitted.crf.with_weights(w_dur=w_dur), scores, labels))

    best = cll(fitted.crf.w_dur)
    assert fitted.crf.w_dur != pytest.approx(1.0, abs=1e-3)  # it moved from where it started
    for factor in (0.7, 0.9, 1.1, 1.4):
        assert best >= cll(fitted.crf.w_dur * factor) - 1e-6


def test_the_duration_family_chosen_is_the_one_the_lengths_were_drawn_from() -> None:
    rng = np.random.default_rng(3)
    lognormal = [np.maximum(1, np.round(rng.lognormal(np.log(20), 0.6, 40))).astype(np.int64) for _ in range(8)]
    counts = [1 + rng.negative_binomial(2, 0.1, 40) for _ in range(8)]
    assert choose_durations(lognormal, 400)[0] == "lognormal"
    assert choose_durations(counts, 400)[0] == "negative_binomial"


def test_held_out_videos_are_segmented_from_the_evidence_and_shuffled_evidence_fails() -> None:
    training, tests = _streams(14, 4), _streams(4, 5)
    settings = FusionSettings(("a", "b"))
    results = run_joint_fold(tests, training, settings, _Actions())
    accuracy = np.mean([r.metrics["assembly"]["accuracy"] for r in results])
    edit = np.mean([r.metrics["assembly"]["edit"] for r in results])
    rng = np.random.default_rng(6)
    shuffled = [dataclasses.replace(v, features={k: rng.permutation(x) for k, x in v.features.items()}) for v in tests]
    control = np.mean([r.metrics["assembly"]["accuracy"] for r in run_joint_fold(shuffled, training, settings, _Actions())])
    assert accuracy > 75 and edit > 70 and control < accuracy - 30
    alone = np.mean([r.metrics["assembly"]["accuracy"] for r in run_joint_fold(
        tests, training, FusionSettings(("a", "b"), sequence_model=False), _Actions())])
    assert alone < accuracy  # the cycle's transitions help where the evidence is sparse
    assert results[0].parameters["w_a"] > 5 * abs(results[0].parameters["w_b"])


def test_a_fold_never_reads_its_test_videos_labels() -> None:
    training, tests = _streams(8, 7), _streams(2, 8)
    scrambled = [dataclasses.replace(v, truth=np.roll(v.truth, 5)) for v in tests]
    settings = FusionSettings(("a",))
    first = run_joint_fold(tests, training, settings, _Actions())
    second = run_joint_fold(scrambled, training, settings, _Actions())
    assert all(np.array_equal(p.predicted, q.predicted) for p, q in zip(first, second))
    assert any(p.metrics != q.metrics for p, q in zip(first, second))  # the labels do change the scores


def test_bad_streams_are_refused() -> None:
    (video,) = _streams(1, 9)
    with pytest.raises(FactorConfigError, match="labelled bins at"):
        StreamVideo("x", video.truth, video.features, video.times[:-1])
    bad = video.features["a"].copy()
    bad[2, 1] = np.nan
    with pytest.raises(FactorConfigError, match="segment evidence must be finite"):
        StreamVideo("x", video.truth, {"a": bad}, video.times)
    with pytest.raises(FactorConfigError, match="needs training videos"):
        fit_joint([], FusionSettings(("a",)))
