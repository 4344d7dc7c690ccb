"""``apply`` as a function: a saved pipeline on datasets, default folders named after both, the folder rule."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from factorasm.errors import FactorasmError
from factorasm.experiments.apply import apply_saved_pipeline, default_apply_out
from factorasm.experiments.run_folders import OutputFolderError

SAVED = Path(__file__).resolve().parents[1] / "data" / "saved_before_move"


def copy_dataset(to: Path) -> Path:
    return Path(shutil.copytree(SAVED / "dataset", to))


def test_the_default_folder_is_named_after_the_pipeline_and_the_dataset_so_two_datasets_never_collide(
        tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default folder is relative to the current one; the model a shipped name
    first, second = copy_dataset(tmp_path / "monday"), copy_dataset(tmp_path / "tuesday")
    assert default_apply_out(SAVED / "pipeline", first) == Path("runs/apply/pipeline-monday")
    done = [apply_saved_pipeline(SAVED / "pipeline", data) for data in (first, second)]
    assert [d.out for d in done] == [Path("runs/apply/pipeline-monday"), Path("runs/apply/pipeline-tuesday")]
    assert all((d.out / "p01_youtuber" / "frames.csv").is_file() and (d.out / "metrics.csv").is_file() for d in done)
    lines = done[0].lines()
    assert lines[0] == "p01_youtuber:" and lines[1].startswith("assembly: accuracy ")
    assert lines[-1] == "wrote runs/apply/pipeline-monday (1 labelled of 1 video scored)"


def test_apply_claims_its_folder_fresh_or_overwritten(tmp_path):
    data = copy_dataset(tmp_path / "data")
    out = tmp_path / "out"
    apply_saved_pipeline(SAVED / "pipeline", data, out)
    with pytest.raises(OutputFolderError, match="pass --overwrite to replace it, or choose another --out$"):
        apply_saved_pipeline(SAVED / "pipeline", data, out)
    (out / "stale.txt").write_text("from the earlier run")
    apply_saved_pipeline(SAVED / "pipeline", data, out, overwrite=True)
    assert not (out / "stale.txt").exists() and (out / "states.csv").is_file()


def test_a_dataset_of_another_model_is_refused_naming_the_pipelines_model(tmp_path):
    data = copy_dataset(tmp_path / "data")
    manifest = json.loads((data / "dataset.json").read_text())
    (data / "dataset.json").write_text(json.dumps({**manifest, "model": "duplo"}))
    with pytest.raises(FactorasmError, match="another assembly") as refused:
        apply_saved_pipeline(SAVED / "pipeline", data, tmp_path / "out")
    message = str(refused.value)
    assert "duplo" in message and str(SAVED / "pipeline" / "pipeline.json") in message, message
    assert not (tmp_path / "out").exists()
