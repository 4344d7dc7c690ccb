"""The command line: the main job runs, errors are one line and exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from factorasm.cli import main
from tests.conftest import ROOT


def test_demo_runs_the_algebra_tour(capsys):
    assert main(["demo", str(ROOT / "models" / "ikea_chair.toml")]) == 0
    out = capsys.readouterr().out
    assert out.count("== label") == 8 and "!=" not in out
    assert "equivalent up to symmetry (True)" in out
    assert "reachable from the empty state, up to symmetry: 1779 states" in out


def test_states_json_is_bounded(capsys):
    assert main(["states", str(ROOT / "models" / "duplo.toml"), "--max-states", "5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["states"] == 5 and result["by_joint_count"]["0"] == 1


def test_bench_symmetry_prints_one_json_object(capsys):
    assert main(["bench", "symmetry", "--model", str(ROOT / "models" / "ikea_chair.toml"),
                 "--max-states", "40", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["states"] == 40 and result["relabelled_lookups_found"] == 40
    assert result["keys_per_s"] > 0


def test_labels_replay_and_bad_label_file(tmp_path, capsys):
    good = tmp_path / "labels.csv"
    good.write_text("start,end,action,object,target,contacts\n1,2,connect,left_side,front_beam,hole_1-hole_1\n")
    assert main(["labels", str(ROOT / "models" / "ikea_chair.toml"), str(good)]) == 0
    assert "1 actions" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("start,end,action,object,target,contacts\n1,2,connect,left_side,front_beam,hole_1-hole_1\n"
                   "3,4,disconnect,left_side,back_beam,hole_2-hole_1\n")
    assert main(["labels", str(ROOT / "models" / "ikea_chair.toml"), str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("factorasm: error:") and "line 3" in err and len(err.strip().splitlines()) == 1


def test_missing_model_file_is_a_one_line_error(tmp_path, capsys):
    assert main(["states", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_console_entry_point_is_installed():
    result = subprocess.run([sys.executable, "-m", "factorasm.cli", "--help"], capture_output=True, text=True, check=False)
    assert result.returncode == 0 and "demo" in result.stdout and "bench" in result.stdout


def test_bench_decode_prints_times_and_memory(capsys):
    assert main(["bench", "decode", "--frames", "48", "--states", "6", "--max-duration", "5",
                 "--successors", "2", "--batch", "4", "--peer-sizes", "6", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for case in ("dense", "sparse", "sparse_durations"):
        for method in ("decode", "log_partition"):
            assert result[f"{case}_{method}_s"] >= 0 and result[f"{case}_{method}_peak_mb"] >= 0
    assert result["batch_frames_each"] == 12 and result["batch_max_abs_difference"] < 1e-9
    if result["peer"] == "torch-struct":
        assert result["peer_largest_completed_T"] == 6 and result["speedup_log_partition"] > 0
    assert main(["bench", "decode", "--frames", "20", "--states", "3", "--max-duration", "4",
                 "--successors", "1", "--peer-sizes", "", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["peer"] == "not run (no sizes)"


def test_score_and_identify_benchmarks_measure_side_by_side():
    from factorasm.experiments.bench import bench_score
    from factorasm.experiments.identify import identification_report

    result = bench_score(seed=1, naive_frames=2, gtsam_frames=2, sizes=((4, 5, 6),), parallel_gtsam_frames=4)
    rates = result["N4_S5_T6_scores_per_s"]
    assert set(rates) == {"naive_gtsam", "cached_gtsam", "fast"} and min(rates.values()) > 0
    assert result["N4_S5_T6_fast_vs_naive_relative_difference_true_states_max"] < 1e-3
    assert result["parallel_fast_2_workers_max_abs_difference"] < 1e-8  # summation order only
    report = identification_report(ROOT / "models" / "ikea_chair.toml", seed=2, frames=12,
                                   missing_rates=(0.0,), max_actions=2)
    assert report["states"] == 1 + 10 + 61
    outcome = report["missing_0pct_pose_graph"]
    assert outcome["unique_best"] + outcome["tied"] + outcome["beaten"] == pytest.approx(1.0)
    assert outcome["beaten"] == 0.0
