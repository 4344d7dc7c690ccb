"""The command line: the main job runs, errors are one line and exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys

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


def test_bench_decode_prints_times_memory_and_the_reference_dp(capsys):
    assert main(["bench", "decode", "--frames", "48", "--states", "6", "--max-duration", "5", "--successors", "2",
                 "--batch", "4", "--repeats", "2", "--reference-sizes", "20x3x4", "--peer-sizes", "6", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for case in ("dense", "sparse", "sparse_durations"):
        for method in ("decode", "log_partition"):
            figures = result["library"][case]
            assert 0 < figures[f"{method}_s"]["best"] <= figures[f"{method}_s"]["median"]
            assert figures[f"{method}_peak_mb"] >= 0
    assert result["batch"]["frames_each"] == 12 and result["batch"]["max_abs_difference"] < 1e-9
    sizes = [(r["T"], r["S"], r["D"]) for r in result["reference"]]
    assert sizes[:2] == [(20, 3, 4)] * 2 and [r["durations"] for r in result["reference"][:2]] == ["uniform", "table"]
    for record in result["reference"]:
        assert record["log_partition_abs_difference"] < 1e-9 and record["viterbi_score_abs_difference"] < 1e-9
        assert record["same_segmentation"] is True and record["reference_over_ours_log_partition"] > 0
    if result["peer"]["peer"] == "torch-struct":
        (peer,) = result["peer"]["completed"]
        assert peer["T"] == 6 and (6, 10, 30) in sizes and peer["torch_struct_over_reference_log_partition"] > 0
        assert peer["log_partition_abs_difference_vs_ours"] < 1e-9
    assert main(["bench", "decode", "--frames", "20", "--states", "3", "--max-duration", "4", "--successors", "1",
                 "--repeats", "1", "--reference-sizes", "", "--peer-sizes", "", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["peer"] == {"peer": "not run (no sizes)"} and result["reference"] == []


def test_bench_needs_the_source_checkout(tmp_path, monkeypatch, capsys):
    from factorasm import cli

    monkeypatch.setattr(cli, "_benchmarks_root", lambda: tmp_path)  # an install without benchmarks/
    assert main(["bench", "decode", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("factorasm: error:") and "benchmarks" in err and "pip install -e ." in err
    assert main(["bench", "decode", "--repeats", "0"]) == 2
