"""``crossval`` as a function: default folders, runs over twin seeds, and what it refuses."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from factorasm.errors import FactorasmError
from factorasm.evaluation.seeds import per_video_metrics, seed_summary
from factorasm.experiments import crossval_runs
from factorasm.experiments.crossval_runs import cell_name, crossval, default_out
from factorasm.pipelines.protocol import FoldSettings

ROOT = Path(__file__).resolve().parents[2]
SAVED_DATASET = ROOT / "tests" / "data" / "saved_before_move" / "dataset"


def test_the_default_folder_names_the_data_and_the_configuration():
    settings = FoldSettings(vocabulary="open", sequence_model=False)
    assert cell_name("pose_graph", settings) == "pose_graph-open-framewise"
    assert cell_name("pose_graph", FoldSettings()) == "pose_graph-closed-segmental"
    assert cell_name("pose_graph", settings, ablation=True) == "ablation"
    assert default_out(None, 3, "c") == Path("runs/crossval/twin_seed3/c")
    assert default_out(None, (0, 1, 2), "c") == Path("runs/crossval/twin_seed0-1-2/c")
    assert default_out(SAVED_DATASET, 0, "c") == Path("runs/crossval/dataset/c")


def test_seeds_and_knobs_belong_to_the_twin_and_are_refused_with_data(tmp_path):
    with pytest.raises(FactorasmError, match="--seeds draws synthetic twins; it cannot apply to --data"):
        crossval("ikea_chair", SAVED_DATASET, tmp_path / "a", seeds=(1, 2))
    with pytest.raises(FactorasmError, match="--knob sets the synthetic twin's difficulty"):
        crossval("ikea_chair", SAVED_DATASET, tmp_path / "b", knobs={"dropout": "0.1"})
    with pytest.raises(FactorasmError, match="unknown twin knob 'dropuot'"):
        crossval("ikea_chair", out=tmp_path / "c", knobs={"dropuot": "0.1"})
    assert not any(tmp_path.iterdir())


def test_a_run_on_calibration_seeds_says_its_figures_are_not_held_out(tmp_path, monkeypatch):
    twins, runs = [], []
    monkeypatch.setattr(crossval_runs, "cached_twin", lambda seed, config, cache, progress: twins.append(seed) or SAVED_DATASET)
    monkeypatch.setattr(crossval_runs, "run_crossval", lambda plan, out, *args: runs.append((plan, out)))
    messages = []
    done = crossval("ikea_chair", out=tmp_path / "run", seeds=100, knobs={"participants": "1"}, progress=messages.append)
    assert twins == [100] and [out for _, out in runs] == [tmp_path / "run"] and done.seeds is None
    assert runs[0][0].factor_name == "pose_graph" and runs[0][0].data == SAVED_DATASET.resolve()
    assert any("seeds [100] are the twin's calibration seeds; figures on them are not held out" in m for m in messages)
    messages.clear()
    crossval("ikea_chair", out=tmp_path / "other", seeds=7, progress=messages.append)
    assert not any("calibration seeds" in m for m in messages)


def test_crossval_over_seeds_reports_spread_over_videos_and_over_seeds(tmp_path):
    out = tmp_path / "runs"
    runs = crossval("ikea_chair", out=out, factor="pairwise_translation", seeds=(1, 2), knobs={"participants": "1"},
                    plots=False, cache=tmp_path / "cache")
    assert runs.text().startswith("over seeds 1, 2: mean+/-std over videos (+/-std over seeds)")
    folders = {seed: out / f"seed_{seed}" for seed in (1, 2)}
    assert runs.cells == {"pairwise_translation": folders}
    videos = {seed: per_video_metrics(run)["assembly_accuracy"] for seed, run in folders.items()}
    summary = seed_summary(folders)["assembly_accuracy"]
    pooled = np.concatenate(list(videos.values()))
    assert summary["mean"] == pytest.approx(pooled.mean()) and summary["std_videos"] == pytest.approx(pooled.std())
    assert summary["std_seeds"] == pytest.approx(np.std([v.mean() for v in videos.values()], ddof=1))
    with (out / "seeds.csv").open() as handle:
        rows = list(csv.reader(handle))
    assert rows == runs.seed_rows
    assert rows[1][:2] == ["pairwise_translation", "2"] and rows[1][2].startswith(f"{pooled.mean():.1f}+/-")
