"""A pipeline and a segmenter saved by main before the layout changed (tests/data/saved_before_move,
written at 4ee75db) still load, and predict exactly what that main predicted."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from factorasm.data.format.dataset import load_dataset
from factorasm.data.readers.scores import read_scores
from factorasm.pipelines.pipeline import load, predict
from factorasm.pipelines.segmenter import load_segmenter

SAVED = Path(__file__).resolve().parents[1] / "data" / "saved_before_move"


def test_a_pipeline_saved_before_the_move_loads_and_predicts_as_it_did():
    pipeline = load(SAVED / "pipeline")
    dataset = load_dataset(SAVED / "dataset")
    times, predicted = predict(pipeline, dataset, dataset.videos[0])
    expected = np.load(SAVED / "pipeline_expected.npz")
    np.testing.assert_array_equal(times, expected["times"])
    np.testing.assert_array_equal(predicted, expected["predicted"])
    assert len(set(predicted.tolist())) > 1  # a real decode, not a constant


def test_a_segmenter_saved_before_the_move_loads_and_predicts_as_it_did():
    segmenter = load_segmenter(SAVED / "segmenter")
    scored = {v.name: v for v in read_scores(SAVED / "scores", "log", background="background").videos}
    expected = np.load(SAVED / "segmenter_expected.npz")
    assert sorted(expected.files) == ["v04", "v05"]
    for name in expected.files:
        np.testing.assert_array_equal(segmenter.predict(scored[name].log_scores), expected[name])
