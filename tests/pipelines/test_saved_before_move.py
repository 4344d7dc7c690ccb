"""A pipeline and a segmenter saved by main before the layout changed (tests/data/saved_before_move,
written at 4ee75db) still load, by their own loaders and by the one ``factorasm.pipelines.load``,
and predict what that main predicted: the segmenter exactly; the pipeline exactly but at exact
ties, which scores rounded before decoding (``floor_scores``, so that ties break alike on
every machine) break by the decoder's rule, where that main broke them by the last bits of
its floats: there the two segmentations score the same."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from factorasm.data.format.dataset import load_dataset
from factorasm import pipelines
from factorasm.data.readers.scores import read_scores
from factorasm.pipelines.pipeline import Pipeline, load, predict
from factorasm.pipelines.protocol import floor_scores
from factorasm.pipelines.segmenter import load_segmenter
from factorasm.segmental.segments import labels_to_segments

SAVED = Path(__file__).resolve().parents[1] / "data" / "saved_before_move"


def assert_predicts_as_saved(pipeline: Pipeline, times: np.ndarray, predicted: np.ndarray) -> None:
    """The saved frames and states, but for frames where the saved segmentation and today's
    score alike (to 1e-6 nats) under the pipeline's model: a tie broken otherwise."""
    expected = np.load(SAVED / "pipeline_expected.npz")
    np.testing.assert_array_equal(times, expected["times"])
    assert len(set(predicted.tolist())) > 1  # a real decode, not a constant
    if (predicted == expected["predicted"]).all():
        return
    assert (predicted != expected["predicted"]).mean() < 0.03
    dataset = load_dataset(SAVED / "dataset")
    _, observations = dataset.part_observations(dataset.videos[0])
    terms = pipeline.factor.linear_terms(observations, list(pipeline.states))
    scores = floor_scores(terms.scores(pipeline.fold.values), pipeline.fold.outlier_nats)
    crf = pipeline.fold.crf
    assert crf.score(scores, labels_to_segments(predicted)) == \
        pytest.approx(crf.score(scores, labels_to_segments(expected["predicted"])), abs=1e-6)


def test_a_pipeline_saved_before_the_move_loads_and_predicts_as_it_did():
    pipeline = load(SAVED / "pipeline")
    dataset = load_dataset(SAVED / "dataset")
    assert_predicts_as_saved(pipeline, *predict(pipeline, dataset, dataset.videos[0]))


def test_a_segmenter_saved_before_the_move_loads_and_predicts_as_it_did():
    segmenter = load_segmenter(SAVED / "segmenter")
    scored = {v.name: v for v in read_scores(SAVED / "scores", "log", background="background").videos}
    expected = np.load(SAVED / "segmenter_expected.npz")
    assert sorted(expected.files) == ["v04", "v05"]
    for name in expected.files:
        np.testing.assert_array_equal(segmenter.predict(scored[name].log_scores), expected[name])


def test_the_one_loader_returns_each_saved_kind_and_it_predicts_as_it_did():
    pipeline = pipelines.load(SAVED / "pipeline")
    segmenter = pipelines.load(SAVED / "segmenter")
    assert isinstance(pipeline, pipelines.Pipeline) and isinstance(segmenter, pipelines.Segmenter)
    dataset = load_dataset(SAVED / "dataset")
    assert_predicts_as_saved(pipeline, *pipeline.predict(dataset, dataset.videos[0]))
    scored = {v.name: v for v in read_scores(SAVED / "scores", "log", background="background").videos}
    expected = np.load(SAVED / "segmenter_expected.npz")
    for name in expected.files:
        np.testing.assert_array_equal(segmenter.predict(scored[name].log_scores), expected[name])


def test_a_segmenter_saved_with_the_old_weight_names_reads_under_the_new_ones(tmp_path):
    """The fixture names the per-frame grid ``w_obs_grid`` and the chosen weight ``w_obs_per_frame``;
    loaded, they are ``w_frame_grid`` and ``w_frame``, and saving again writes the new names only."""
    document = json.loads((SAVED / "segmenter" / "pipeline.json").read_text())
    assert "w_obs_grid" in document["settings"] and "w_obs_per_frame" in document["fitted"]  # the old names
    segmenter = load_segmenter(SAVED / "segmenter")
    assert segmenter.settings.w_frame_grid == tuple(document["settings"]["w_obs_grid"])
    assert segmenter.fitted["w_frame"] == document["fitted"]["w_obs_per_frame"]
    assert segmenter.fitted["w_frame_objective"] == document["fitted"]["w_obs_objective"]
    assert segmenter.crf.w_obs == segmenter.fitted["w_frame"] * segmenter.settings.downsample
    text = (segmenter.save(tmp_path / "again") / "pipeline.json").read_text()
    assert "w_obs_grid" not in text and "w_obs_per_frame" not in text and '"w_frame_grid"' in text
    assert pipelines.load(tmp_path / "again").settings == segmenter.settings


def test_refitting_the_saved_segmenter_on_its_training_videos_gives_it_again():
    """Today's fit_segmenter on the videos the fixture was fitted on, with its settings, fits what
    that main fitted: the refactor changed no number (same weights, bias to 1e-10, predictions)."""
    saved = load_segmenter(SAVED / "segmenter")
    data = read_scores(SAVED / "scores", "log", background="background")
    training = [v for v in data.videos if v.name in saved.trained_on]
    assert [v.name for v in training] == list(saved.trained_on) == ["v00", "v01", "v02", "v03"]
    refitted = pipelines.fit_segmenter(training, data.labels, data.background, saved.settings)
    assert refitted.duration_family == saved.duration_family and refitted.fitted["w_frame"] == saved.fitted["w_frame"]
    assert refitted.crf.w_obs == saved.crf.w_obs
    np.testing.assert_allclose(refitted.bias, saved.bias, rtol=0, atol=1e-10)
    np.testing.assert_allclose(refitted.crf.w_dur, saved.crf.w_dur, rtol=0, atol=1e-10)
    expected = np.load(SAVED / "segmenter_expected.npz")
    for video in data.videos:
        if video.name in expected.files:
            np.testing.assert_array_equal(refitted.predict(video.log_scores), expected[video.name])
