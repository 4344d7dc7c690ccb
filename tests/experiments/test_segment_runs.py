"""``segment`` as functions: reading either layout, the cross-validation's table and folder,
fitting and saving, applying a saved segmenter into its default folder."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from factorasm.data.readers.scores import write_scores
from factorasm.errors import FactorasmError
from factorasm.experiments.run_folders import OutputFolderError
from factorasm.experiments.segment_runs import (
    apply_saved_segmenter,
    fit_and_save_segmenter,
    read_scored_dataset,
    run_name,
    segment_crossval,
)
from tests.experiments.test_segment import FAST, simulated_dataset

METHODS = ("argmax", "semi-markov")


@pytest.fixture(scope="module")
def scores(tmp_path_factory) -> Path:
    return write_scores(simulated_dataset(6), tmp_path_factory.mktemp("scores") / "mine")


def test_either_layout_is_read_and_what_is_missing_is_named(scores, tmp_path):
    dataset = read_scored_dataset(scores, scores="log", background="background")
    assert len(dataset.videos) == 6 and dataset.labels[dataset.background] == "background"
    assert run_name(dataset) == "mine"
    with pytest.raises(FactorasmError, match="say what the score files hold: --scores log"):
        read_scored_dataset(scores)
    (tmp_path / "gt_segments.csv.gz").write_bytes(b"")
    with pytest.raises(FactorasmError, match="is an IKEA ASM export: pass --classifier, one of none"):
        read_scored_dataset(tmp_path)
    with pytest.raises(FactorasmError, match="unknown score layout 'csv'; choose one of scores, ikea-asm"):
        read_scored_dataset(scores, "csv")


def test_the_cross_validation_lists_its_table_and_only_what_it_wrote(scores, tmp_path):
    dataset = read_scored_dataset(scores, scores="log", background="background")
    run = segment_crossval(dataset, tmp_path / "cv", FAST, 2, METHODS, plots=False)
    lines = run.lines()
    assert lines[0].split() == ["method", "videos", "accuracy", "edit", "F1@10", "F1@25", "F1@50", "ECE_raw", "ECE"]
    assert [line.split()[0] for line in lines[2:4]] == list(METHODS) and lines[2].split()[1] == "6"
    assert float(lines[3].split()[2]) == pytest.approx(run.rows[1]["accuracy"], abs=0.05)
    assert lines[-1] == f"results in {tmp_path / 'cv'} (summary.csv, per_video.csv, marginals/, predictions/)"
    assert not (tmp_path / "cv" / "plots").exists()
    with pytest.raises(OutputFolderError, match="pass --overwrite to replace it, --resume to finish the run there"):
        segment_crossval(dataset, tmp_path / "cv", FAST, 2, METHODS)
    again = segment_crossval(dataset, tmp_path / "cv", FAST, 2, METHODS, resume=True, plots=True)
    assert again.rows == run.rows and again.lines()[-1].endswith("(summary.csv, per_video.csv, marginals/, plots/, predictions/)")
    assert (tmp_path / "cv" / "plots" / "v00.png").is_file()
    with pytest.raises(FactorasmError, match="unknown methods"):
        segment_crossval(dataset, tmp_path / "cv", FAST, 2, ("argmax", "crf"), overwrite=True)
    assert (tmp_path / "cv" / "summary.csv").is_file()  # refused before the folder was replaced


def test_a_segmenter_is_fitted_on_the_labelled_videos_saved_and_applied_into_its_default_folder(
        scores, tmp_path, monkeypatch):
    data = Path(shutil.copytree(scores, tmp_path / "data"))
    (data / "groundTruth" / "v04.txt").unlink()
    dataset = read_scored_dataset(data, scores="log", background="background")
    messages = []
    segmenter = fit_and_save_segmenter(dataset, tmp_path / "seg", FAST, progress=messages.append)
    assert "left out 1 unlabelled video" in messages and len(segmenter.trained_on) == 5
    with pytest.raises(OutputFolderError, match="pass --overwrite to replace it, or choose another --save$"):
        fit_and_save_segmenter(dataset, tmp_path / "seg", FAST)
    fit_and_save_segmenter(dataset, tmp_path / "seg", FAST, overwrite=True)
    monkeypatch.chdir(tmp_path)
    applied = apply_saved_segmenter(tmp_path / "seg", read_scored_dataset(data, scores="log"))
    assert applied.out == Path("runs/segment/seg-data")
    assert len((applied.out / "predictions" / "semi-markov" / "v04.txt").read_text().split()) == 240
    assert [row["videos"] for row in applied.rows] == [5]
    assert applied.lines()[-1] == "results in runs/segment/seg-data (apply.json, marginals/, summary.csv, per_video.csv, predictions/)"
    with pytest.raises(OutputFolderError, match="or choose another --out$"):
        apply_saved_segmenter(tmp_path / "seg", read_scored_dataset(data, scores="log"))
