"""The command line: the main job runs, errors are one line and exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import factorasm
from factorasm.assembly.modelfile import builtin_model_names
from factorasm.cli import main
from factorasm.pipelines.protocol import W_OBS_GRID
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
    assert "1 action, 2 distinct states" in capsys.readouterr().out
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


def test_bench_decode_prints_times_memory_the_standard_and_the_reference_dp(capsys):
    assert main(["bench", "decode", "--frames", "48", "--states", "6", "--max-duration", "5", "--successors", "2",
                 "--batch", "4", "--repeats", "2", "--reference-sizes", "20x3x4", "--peer-sizes", "6", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for case in ("dense", "sparse", "sparse_durations"):
        for method in ("decode", "log_partition"):
            figures = result["library"][case]
            assert 0 < figures[f"{method}_s"]["best"] <= figures[f"{method}_s"]["median"]
            assert figures[f"{method}_peak_mb"] >= 0
        standard = result["standard"][case]
        assert standard["log_partition_abs_difference"] < 1e-9 and standard["viterbi_score_abs_difference"] < 1e-9
        assert standard["same_segmentation"] is True
        assert standard["standard_over_ours_decode"] == pytest.approx(
            standard["decode_s"]["best"] / result["library"][case]["decode_s"]["best"], rel=1e-2)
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
    from factorasm.cli import bench

    monkeypatch.setattr(bench, "benchmarks_root", lambda: tmp_path)  # an install without benchmarks/
    assert main(["bench", "decode", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("factorasm: error:") and "benchmarks" in err and "pip install -e ." in err
    assert main(["bench", "decode", "--repeats", "0"]) == 2


def test_version_prints_the_packages_version(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out == f"factorasm {factorasm.__version__}\n"


def help_of(command: str, capsys) -> str:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    return " ".join(capsys.readouterr().out.split())  # argparse's line breaks undone


def test_help_lists_every_shipped_model_and_shows_defaults_as_they_are_typed(capsys):
    shipped = builtin_model_names()
    assert "duplo_blocks" in shipped
    for command in ("crossval", "decode", "fit", "demo", "check"):
        assert ", ".join(shipped) in help_of(command, capsys), command
    crossval = help_of("crossval", capsys)
    assert f"(default {','.join(f'{w:g}' for w in W_OBS_GRID)})" in crossval and "default 0.002,0.005,0.01," in crossval
    assert "W_OBS_GRID" not in crossval and "(0." not in crossval and "default 30;" in crossval
    segment = help_of("segment", capsys)
    ladder = "default argmax,hmm,hmm-blocks,semi-markov-uniform,semi-markov"  # argparse may wrap after a hyphen
    assert "(default 0.025,0.05,0.1,0.2,0.4)" in segment and ladder in segment.replace("- ", "-")
    assert "--w-obs-grid" not in segment  # segment's weights are per frame: --w-frame-grid
    calibrate = help_of("calibrate", capsys)
    assert "(default 100,101)" in calibrate and "mate_fraction=0.7,0.8 hand_occlusion=0.25,0.5" in calibrate
    assert "(default 1000x30x30,300x100x100;" in help_of("bench", capsys)


def test_shipped_model_names_work_from_any_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["states", "duplo_blocks", "--max-states", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["model"] == "duplo_blocks"
    saved = ROOT / "tests" / "data" / "saved_before_move" / "dataset"
    assert main(["check", str(saved), "--model", "ikea_chair"]) == 0  # the manifest names its model by name too
    assert capsys.readouterr().out.endswith("valid\n")
    assert main(["labels", "ikea_chair", str(saved / "p01_youtuber" / "labels.csv")]) == 0
    assert main(["states", "no_such_model"]) == 2
    assert "shipped: " + ", ".join(builtin_model_names()) in capsys.readouterr().err


PLUGIN = ("import sys\nfrom dataclasses import dataclass\nfrom typing import ClassVar\nimport numpy as np\n"
          "from factorasm.factors import Factor, register_factor\n\nprint('plugin loaded', file=sys.stderr)\n\n"
          "@register_factor\n@dataclass\nclass Flat(Factor):\n    name: ClassVar[str] = 'flat_from_cwd'\n\n"
          "    def score(self, observations, states):\n        return np.zeros((observations.num_frames, len(states)))\n")


def test_a_plugin_module_in_the_current_folder_is_found_as_under_python_m(tmp_path, monkeypatch):
    """``python -m factorasm`` puts the current folder on sys.path, the ``factorasm`` script does
    not: the command puts it there for both (the control: the plugin loader alone does not find it)."""
    from factorasm.cli.main import load_plugins
    from factorasm.errors import FactorConfigError
    from factorasm.factors import FACTORS
    from factorasm.factors.plugins import load_plugin

    (tmp_path / "cwd_factor_plugin.py").write_text(PLUGIN)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])  # as under the script
    try:
        with pytest.raises(FactorConfigError, match="no such file or module"):
            load_plugin("cwd_factor_plugin")
        load_plugins(["cwd_factor_plugin"])
        assert "flat_from_cwd" in FACTORS and sys.path[0] == str(tmp_path)
    finally:
        FACTORS.pop("flat_from_cwd", None)
        sys.modules.pop("cwd_factor_plugin", None)


def test_the_console_script_loads_a_plugin_from_the_current_folder(tmp_path):
    script = Path(sys.executable).parent / "factorasm"
    if not script.exists():
        pytest.skip("no factorasm console script beside this interpreter")
    (tmp_path / "cwd_factor_plugin.py").write_text(PLUGIN)
    done = subprocess.run([str(script), "apply", "no_pipeline", "--data", "no_data", "--plugin", "cwd_factor_plugin"],
                          capture_output=True, text=True, cwd=tmp_path, check=False)
    assert done.returncode == 2 and "plugin loaded" in done.stderr, done.stderr
    assert "no_pipeline" in done.stderr and "no such file or module" not in done.stderr, done.stderr


def test_stats_on_a_dataset_of_another_model_passes_the_librarys_error_through(capsys):
    assert main(["stats", str(ROOT / "tests" / "data" / "saved_before_move" / "dataset")]) == 2
    error = capsys.readouterr().err
    assert error.startswith("factorasm: error: ") and len(error.strip().splitlines()) == 1
    assert "model 'ikea_chair'" in error and "blocks datasets" in error


def test_segment_prints_its_table_to_stdout_and_lists_only_what_it_wrote(tmp_path, capsys):
    scores = ROOT / "tests" / "data" / "saved_before_move" / "scores"
    common = ["segment", str(scores), "--scores", "log", "--background", "background", "--downsample", "3",
              "--w-frame-grid", "0.3,1", "--learn-videos", "4", "--workers", "1"]
    assert main([*common, "--folds", "2", "--methods", "argmax,semi-markov", "--no-plots", "--out", str(tmp_path / "cv")]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0].split() == ["method", "videos", "accuracy", "edit", "F1@10", "F1@25", "F1@50", "ECE_raw", "ECE"]
    assert [line.split()[0] for line in lines[2:4]] == ["argmax", "semi-markov"]
    assert lines[-1] == f"results in {tmp_path / 'cv'} (summary.csv, per_video.csv, marginals/, predictions/)"
    assert "folds of" in captured.err and "results in" not in captured.err  # progress on stderr, results on stdout
    assert main([*common, "--save", str(tmp_path / "seg")]) == 0
    assert capsys.readouterr().out == f"segmenter fitted on 6 videos, saved to {tmp_path / 'seg'}\n"
