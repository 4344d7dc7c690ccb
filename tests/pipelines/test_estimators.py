"""The estimators' one shape (fit -> frozen object -> .predict / .save; one load for every kind),
the grid-edge check both estimators and cross-validation share, and preparing a corpus's videos."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from factorasm import pipelines
from factorasm.data.format.dataset import load_dataset
from factorasm.data.readers.scores import read_scores
from factorasm.executors import Executor
from factorasm.factors.base import factors_from_model
from factorasm.pipelines.corpus import cached_dataset, candidate_states, prepare_videos
from factorasm.pipelines.files import KINDS, PipelineError, UnknownKindError
from factorasm.pipelines.grid import grid_edge_warning
from factorasm.pipelines.loading import LOADERS
from factorasm.pipelines.pipeline import predict, save
from factorasm.pipelines.segmenter import W_FRAME_GRID, SegmenterSettings, save_segmenter

SAVED = Path(__file__).resolve().parents[1] / "data" / "saved_before_move"
GRID = (0.002, 0.01, 0.1, 1.0)


# ----------------------------------------------------------------------------------- grid edges
def test_the_grid_edge_warning_counts_folds_and_names_each_edge():
    assert grid_edge_warning([0.002, 0.002, 0.002], GRID, "w_obs") == (
        "w_obs chose the lower edge (0.002) of its grid in 3 of 3 folds; its grid runs from 0.002 to 1: "
        "the best value may lie beyond it; widen the grid (w_obs_grid, --w-obs-grid)")
    both = grid_edge_warning([0.002, 0.1, 1.0, 0.002], GRID, "w_obs")
    assert both.startswith("w_obs chose the lower edge (0.002) of its grid in 2 and the upper edge (1) in 1 of 4 folds;")
    one = grid_edge_warning([1.0], W_FRAME_GRID, "w_frame")
    assert one is None  # 1 is not in the segmenter's grid: no edge chosen
    one = grid_edge_warning([max(W_FRAME_GRID)], W_FRAME_GRID, "w_frame")
    assert "in 1 of 1 fold;" in one and one.endswith("(w_frame_grid, --w-frame-grid)")


def test_the_grid_edge_warning_is_silent_inside_the_grid_and_for_a_single_value():
    assert grid_edge_warning([0.01, 0.1, 0.01], GRID, "w_obs") is None  # the control: interior choices
    assert grid_edge_warning([0.5], (0.5,), "w_obs") is None  # nothing was chosen
    assert grid_edge_warning([], GRID, "w_obs") is None
    assert grid_edge_warning([0.1], reversed(GRID), "w_obs") is None  # the grid's order does not matter
    assert grid_edge_warning([1.0], tuple(reversed(GRID)), "w_obs") is not None


# ----------------------------------------------------------------------------------- one shape
def test_each_kind_is_frozen_with_predict_and_save_and_the_old_functions_are_the_methods(tmp_path):
    pipeline = pipelines.load(SAVED / "pipeline")
    segmenter = pipelines.load(SAVED / "segmenter")
    for fitted in (pipeline, segmenter):
        assert callable(fitted.predict) and callable(fitted.save)
        with pytest.raises(dataclasses.FrozenInstanceError):
            fitted.trained_on = ()
    dataset = load_dataset(SAVED / "dataset")
    video = dataset.videos[0]
    by_method = pipelines.load(pipeline.save(tmp_path / "method"))
    by_function = pipelines.load(save(pipeline, tmp_path / "function"))
    assert (tmp_path / "method" / "pipeline.json").read_text() == (tmp_path / "function" / "pipeline.json").read_text()
    np.testing.assert_array_equal(predict(by_function, dataset, video)[1], by_method.predict(dataset, video)[1])
    np.testing.assert_array_equal(by_method.predict(dataset, video)[1], pipeline.predict(dataset, video)[1])
    scores = read_scores(SAVED / "scores", "log", background="background").videos[4].log_scores
    again = pipelines.load(segmenter.save(tmp_path / "segmenter"))
    save_segmenter(segmenter, tmp_path / "segmenter-function")
    assert (tmp_path / "segmenter" / "pipeline.json").read_text() == (
        tmp_path / "segmenter-function" / "pipeline.json").read_text()
    np.testing.assert_array_equal(again.predict(scores), segmenter.predict(scores))
    with pytest.raises(PipelineError, match="already exists"):
        segmenter.save(tmp_path / "segmenter")
    assert segmenter.save(tmp_path / "segmenter", overwrite=True) == tmp_path / "segmenter"


def test_the_one_loader_knows_every_kind_and_names_the_file_and_kinds_of_another(tmp_path):
    assert set(LOADERS) == set(KINDS) == {"assembly", "segmenter"}
    folder = tmp_path / "p"
    shutil.copytree(SAVED / "segmenter", folder)
    document = json.loads((folder / "pipeline.json").read_text())
    (folder / "pipeline.json").write_text(json.dumps({**document, "kind": "classifier"}))
    with pytest.raises(UnknownKindError, match=r"p/pipeline.json: kind 'classifier' is not one this factorasm reads; "
                                               r"it reads: assembly \(factorasm fit .*\), segmenter \(factorasm segment"):
        pipelines.load(folder)
    with pytest.raises(UnknownKindError, match="kind 'classifier'"):  # the kind's own loader says the same
        pipelines.pipeline.load(folder)
    with pytest.raises(PipelineError, match=r"no such file \(is .* a folder written by factorasm fit or factorasm segment"):
        pipelines.load(tmp_path / "nowhere")


def test_a_file_without_kind_is_an_assembly_pipeline(tmp_path):
    """Version 1 files had no ``kind``; the loader reads them as assembly pipelines."""
    folder = tmp_path / "v1"
    shutil.copytree(SAVED / "pipeline", folder)
    document = json.loads((folder / "pipeline.json").read_text())
    (folder / "pipeline.json").write_text(json.dumps({**{k: v for k, v in document.items() if k != "kind"},
                                                      "format_version": 1}))
    assert isinstance(pipelines.load(folder), pipelines.Pipeline)
    (folder / "pipeline.json").write_text(json.dumps({**document, "kind": "segmenter"}))  # the control
    with pytest.raises(PipelineError, match="unreadable segmenter pipeline|missing field"):
        pipelines.load(folder)


@pytest.mark.parametrize("kind, field", [("pipeline", "states"), ("segmenter", "labels")])
def test_a_missing_or_mistyped_field_names_the_file(tmp_path, kind, field):
    folder = tmp_path / kind
    shutil.copytree(SAVED / kind, folder)
    document = json.loads((folder / "pipeline.json").read_text())
    (folder / "pipeline.json").write_text(json.dumps({k: v for k, v in document.items() if k != field}))
    with pytest.raises(PipelineError, match=rf"{kind}/pipeline.json: missing field '{field}'"):
        pipelines.load(folder)
    (folder / "pipeline.json").write_text(json.dumps({**document, "trained_on": 7}))
    with pytest.raises(PipelineError, match=rf"{kind}/pipeline.json: unreadable (assembly|segmenter) pipeline "
                                            r"\(TypeError"):
        pipelines.load(folder)


def test_the_segmenter_setting_is_the_per_frame_grid():
    assert SegmenterSettings().w_frame_grid == W_FRAME_GRID == pipelines.W_FRAME_GRID
    assert pipelines.FoldSettings().w_obs_grid == pipelines.W_OBS_GRID
    assert SegmenterSettings(w_frame_grid=(0.4, 0.1)).w_frame_grid == (0.1, 0.4)  # sorted
    with pytest.raises(TypeError):
        SegmenterSettings(w_obs_grid=(0.1,))  # one name: the segment-level w_obs is FoldSettings'
    with pytest.raises(ValueError, match="w_frame_grid = .*finite per-frame weights > 0"):
        SegmenterSettings(w_frame_grid=(0.1, -1.0))


def test_settings_saved_under_the_old_grid_name_read_back():
    """A segment run recorded before the rename (its config.json) names the grid ``w_obs_grid``."""
    config = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "segment_ikea_asm" / "stgcn-5fold-grid"
    saved = json.loads((config / "config.json").read_text())["settings"]
    settings = SegmenterSettings.from_saved(saved)
    assert settings.w_frame_grid == tuple(sorted(saved["w_obs_grid"])) and settings.downsample == saved["downsample"]
    assert SegmenterSettings.from_saved(dataclasses.asdict(settings)) == settings  # today's names too
    with pytest.raises(TypeError):
        SegmenterSettings(**saved)  # the control: the old name is not a setting any more


# ----------------------------------------------------------------------------------- the corpus
def test_preparing_videos_names_a_video_that_cannot_be_prepared(tmp_path):
    data = tmp_path / "data"
    shutil.copytree(SAVED / "dataset", data)
    dataset = load_dataset(data)
    factor = factors_from_model(dataset.model)["pairwise_translation"]
    candidates = candidate_states(dataset, "closed")
    (video,) = prepare_videos(dataset, factor, candidates, Executor())  # the control: it prepares
    assert video.name == "p01_youtuber" and len(video.times) == len(video.truth) > 0
    unlabelled = tmp_path / "unlabelled"  # another folder: workers cache a dataset by its manifest
    shutil.copytree(data, unlabelled)
    (unlabelled / "p01_youtuber" / "labels.csv").unlink()
    with pytest.raises(pipelines.PreparationError, match=r"preparing video p01_youtuber failed: .*labels.csv"):
        prepare_videos(load_dataset(unlabelled), factor, candidates, Executor())


def test_a_cached_dataset_is_read_again_when_its_manifest_changes(tmp_path):
    data = tmp_path / "data"
    shutil.copytree(SAVED / "dataset", data)
    first = cached_dataset(data)
    assert cached_dataset(str(data)) is first  # one load per process
    manifest = data / "dataset.json"
    stamp = manifest.stat().st_mtime_ns
    os.utime(manifest, ns=(stamp + 10**9, stamp + 10**9))
    assert cached_dataset(data) is not first
