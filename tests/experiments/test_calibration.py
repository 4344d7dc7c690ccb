"""Calibrating the twin: the choice rule, disjoint seeds, resumable runs, and the defaults."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from factorasm.twins import TwinConfig
from factorasm.twins.cache import simulator_digest
from factorasm.twins.chair.config import config_dict
from factorasm.experiments.calibration import (
    CALIBRATION_SEEDS,
    DEFAULT_GRID,
    PAPER_ASSEMBLY,
    REPORTED_SEEDS,
    CalibrationError,
    calibrate,
    choose,
    grid_points,
    point_loss,
)
from factorasm.executors import make_executor
from factorasm.experiments.crossval import CrossvalError
from factorasm.experiments.run_folders import OutputFolderError

ROOT = Path(__file__).resolve().parents[2]
RECORDED = ROOT / "benchmarks" / "results" / "calibration_ikea_chair"


def test_the_point_nearest_the_paper_in_its_own_spread_is_chosen_over_seeds():
    paper = {m: mean for m, (mean, _) in PAPER_ASSEMBLY.items()}
    assert point_loss(paper) == 0.0
    assert point_loss({**paper, "edit": paper["edit"] + 9.0}) == pytest.approx(1.0)
    rows = [
        {"knob": "1", "seed": "100", "accuracy": "69", "edit": "94", "overlap": "80"},   # overlap 2 std off
        {"knob": "1", "seed": "101", "accuracy": "69", "edit": "94", "overlap": "80"},
        {"knob": "2", "seed": "100", "accuracy": "49", "edit": "94", "overlap": "51.8"},  # 1.5 std off on one seed
        {"knob": "2", "seed": "101", "accuracy": "89", "edit": "94", "overlap": "51.8"},  # ... and on the other
    ]
    chosen = choose(rows, ["knob"])
    assert chosen["knobs"] == {"knob": 2.0} and chosen["seeds"] == [100, 101] and chosen["loss"] == 0.0
    with pytest.raises(CalibrationError, match="no finished runs"):
        choose([], ["knob"])


def test_calibration_refuses_the_seeds_the_tables_report(tmp_path):
    assert not set(CALIBRATION_SEEDS) & set(REPORTED_SEEDS)
    with make_executor("local", 1) as executor, pytest.raises(CalibrationError, match=r"seeds \[3\] are seeds the tables report"):
        calibrate(ROOT / "models" / "ikea_chair.toml", tmp_path, executor, seeds=(3, 100))
    with make_executor("local", 1) as executor:
        with pytest.raises(CalibrationError, match="unknown twin knob 'dropuot' in the grid"):
            calibrate("ikea_chair", tmp_path, executor, {"dropuot": (0.1, 0.2)})
        with pytest.raises(CrossvalError, match="declares no factor 'imu'; it declares: pose_graph"):
            calibrate("ikea_chair", tmp_path, executor, factor="imu")
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_a_small_calibration_writes_every_run_and_resumes_without_rerunning(tmp_path):
    grid = {"mate_fraction": (0.5, 0.9)}
    messages = []
    with make_executor("local", 1) as executor:
        chosen = calibrate(ROOT / "models" / "ikea_chair.toml", tmp_path / "cal", executor, grid, seeds=(100,),
                           base=TwinConfig(participants=1), cache=tmp_path / "cache", progress=messages.append)
        lines = (tmp_path / "cal" / "grid.csv").read_text().splitlines()
        assert lines[0] == "mate_fraction,seed,accuracy,edit,overlap" and len(lines) == 3
        assert json.loads((tmp_path / "cal" / "chosen.json").read_text())["knobs"] == chosen["knobs"]
        runs = len([m for m in messages if m.startswith("grid point")])
        with pytest.raises(OutputFolderError, match="pass --overwrite to replace it, --resume to finish"):
            calibrate("ikea_chair", tmp_path / "cal", executor, grid, seeds=(100,), base=TwinConfig(participants=1))
        again = calibrate("ikea_chair", tmp_path / "cal", executor, grid, seeds=(100,), base=TwinConfig(participants=1),
                          cache=tmp_path / "cache", progress=messages.append, resume=True)
    assert runs == 2 and len([m for m in messages if m.startswith("grid point")]) == 2 and again == chosen
    with make_executor("local", 1) as executor, pytest.raises(CalibrationError, match="differs in: base"):
        calibrate(ROOT / "models" / "ikea_chair.toml", tmp_path / "cal", executor, grid, seeds=(100,),
                  base=TwinConfig(participants=1, marker_noise_px=2.0), cache=tmp_path / "cache", resume=True)


def test_the_twins_defaults_are_the_recorded_calibrations_choice():
    """``benchmarks/results/calibration_ikea_chair/`` holds the output of ``factorasm
    calibrate ikea-chair`` (every grid run and the choice); the defaults must be that choice."""
    defaults = TwinConfig()
    rounds = (RECORDED / "round1", RECORDED / "round2", RECORDED / "round3", RECORDED)  # oldest first; the last is the current twin's
    choices = [json.loads((folder / "chosen.json").read_text()) for folder in rounds]
    for k, (folder, chosen) in enumerate(zip(rounds, choices)):
        with (folder / "grid.csv").open(newline="") as handle:
            rows = list(csv.DictReader(handle))
        assert choose(rows, list(chosen["knobs"]))["knobs"] == chosen["knobs"]  # the rule picks it
        assert set(chosen["seeds"]) == set(CALIBRATION_SEEDS)
        later = {n for c in choices[k + 1:] for n in c["knobs"]}  # knobs a later round chose again
        assert {n: getattr(defaults, n) for n in chosen["knobs"] if n not in later} == \
            {n: v for n, v in chosen["knobs"].items() if n not in later}
    recorded = json.loads((RECORDED / "config.json").read_text())
    assert recorded["simulator"] == simulator_digest(), (
        "the twin's source changed since the recorded calibration: rerun `factorasm calibrate ikea-chair "
        "--out NEW` (a fresh folder), move the old files of benchmarks/results/calibration_ikea_chair to a "
        "roundN/ folder there and NEW's files in")
    assert recorded["base"] == config_dict(defaults)
    assert len(rows) == len(CALIBRATION_SEEDS) * len(grid_points(DEFAULT_GRID))
    assert {n: getattr(defaults, n) for n in DEFAULT_GRID} == chosen["knobs"]
