"""The thin layer: each command hands its arguments, adapted, to one library function and prints
what it returns (the functions are replaced by recorders here; their behaviour: tests/experiments,
tests/pipelines, tests/twins)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from factorasm.assembly.modelfile import resolve_model_path
from factorasm.cli import main
from factorasm.executors import LocalExecutor
from factorasm.experiments import apply, calibration, crossval_runs, dataset_reports, fit, segment_runs, simulate
from factorasm.experiments.calibration import CALIBRATION_SEEDS, DEFAULT_GRID
from factorasm.factors import FACTORS
from factorasm.pipelines.protocol import W_OBS_GRID
from factorasm.pipelines.segmenter import W_FRAME_GRID
from factorasm.twins.blocks import statistics

CHAIR = resolve_model_path("ikea_chair")


@pytest.fixture
def record(monkeypatch):
    """Replace ``module.name`` by a recorder of its arguments that returns ``result``; the calls' list."""

    def replace(module, name, result):
        calls = []
        monkeypatch.setattr(module, name, lambda *args, **kwargs: calls.append((args, kwargs)) or result)
        return calls

    return replace


def test_crossval_adapts_seeds_knobs_folds_and_fold_settings(record, capsys, tmp_path):
    calls = record(crossval_runs, "crossval", SimpleNamespace(text=lambda: "the tables"))
    assert main(["crossval", "ikea_chair", "--seeds", "1,2", "--knob", "participants=1", "--knob", " dropout = 0.2",
                 "--folds", "3", "--framewise", "--vocabulary", "open", "--outlier-nats", "5", "--w-obs-grid", "0.1,1",
                 "--end-states", "any", "--workers", "1", "--no-plots", "--resume", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out == "the tables\n"
    (args, kwargs), = calls
    assert args == (CHAIR, None, tmp_path)
    assert kwargs["seeds"] == (1, 2) and kwargs["knobs"] == {"participants": "1", "dropout": "0.2"}
    assert kwargs["folds"] == "3" and kwargs["plots"] is False and kwargs["resume"] is True and not kwargs["overwrite"]
    settings = kwargs["settings"]
    assert (settings.vocabulary, settings.sequence_model, settings.outlier_nats, settings.w_obs_grid,
            settings.end_states) == ("open", False, 5.0, (0.1, 1.0), "any")
    calls.clear()
    assert main(["crossval", "ikea_chair", "--seed", "4", "--workers", "1"]) == 0
    (args, kwargs), = calls
    assert kwargs["seeds"] == 4 and kwargs["folds"] == "loo" and kwargs["settings"].w_obs_grid == W_OBS_GRID
    assert args == (CHAIR, None, None) and kwargs["knobs"] == {}


def test_decode_fit_and_apply_pass_their_arguments_through(record, capsys, tmp_path):
    calls = record(fit, "decode_held_out", SimpleNamespace(lines=lambda: ["decoded"]))
    assert main(["decode", "ikea_chair", "--video", "p01_efficient", "--seed", "5", "--cache", str(tmp_path),
                 "--workers", "1", "--factor", "pose_graph", "--out", str(tmp_path / "o"), "--overwrite"]) == 0
    (args, _), = calls
    assert args[:6] == (CHAIR, "p01_efficient", None, 5, tmp_path, "pose_graph") and args[8:10] == (
        tmp_path / "o", True) and capsys.readouterr().out == "decoded\n"
    calls = record(fit, "fit_and_save", "the pipeline")
    record(fit, "fit_summary", "fitted it")
    assert main(["fit", "duplo_blocks", "--data", "D", "--out", "P", "--workers", "1"]) == 0
    assert calls[0][0][:4] == (resolve_model_path("duplo_blocks"), Path("D"), Path("P"), None)
    assert capsys.readouterr().out == "fitted it\n"
    calls = record(apply, "apply_saved_pipeline", SimpleNamespace(lines=lambda: ["applied"]))
    assert main(["apply", "P", "--data", "D", "--video", "a", "--video", "b", "--open-end"]) == 0
    assert calls[0][0][:6] == (Path("P"), Path("D"), None, ["a", "b"], True, False)
    assert main(["apply", "P", "--data", "D"]) == 0 and calls[1][0][3] is None  # no --video: every video
    assert capsys.readouterr().out == "applied\napplied\n"


def test_segment_reads_its_settings_from_the_flags_and_the_librarys_defaults(record, capsys):
    dataset = object()
    record(segment_runs, "read_scored_dataset", dataset)
    calls = record(segment_runs, "segment_crossval", SimpleNamespace(lines=lambda: ["table"]))
    assert main(["segment", "S", "--scores", "log", "--folds", "3", "--methods", "argmax,hmm", "--workers", "1",
                 "--w-frame-grid", "0.5,0.25", "--downsample", "4", "--no-plots", "--fold-seed", "3"]) == 0
    (args, _), = calls
    assert args[0] is dataset and args[3:5] == (3, ("argmax", "hmm")) and args[8] is False and args[10] == 3
    assert args[2].w_frame_grid == (0.25, 0.5) and args[2].downsample == 4
    assert capsys.readouterr().out == "table\n"
    assert main(["segment", "S", "--scores", "log", "--workers", "1"]) == 0
    settings = calls[1][0][2]
    assert calls[1][0][10] == 0 and calls[1][0][11] is True and calls[1][0][12] is None
    assert main(["segment", "S", "--scores", "log", "--workers", "1", "--no-marginals", "--select", "downsample=10,25",
                 "--select", "learn_bias=true,false", "--select-folds", "2"]) == 0
    grid = calls[2][0][12]
    assert calls[2][0][11] is False and grid.inner_folds == 2
    assert dict(grid.values) == {"downsample": (10, 25), "learn_bias": (True, False)}
    assert settings.w_frame_grid == W_FRAME_GRID and settings.downsample == 10 and calls[1][0][4] == (
        "argmax", "hmm", "hmm-blocks", "semi-markov-uniform", "semi-markov")
    for extra, message in ((["--save", "A", "--pipeline", "B"], "--save fits a segmenter and --pipeline applies one"),
                           (["--save", "A", "--resume"], "--resume finishes a cross-validation run")):
        assert main(["segment", "S", "--scores", "log", *extra]) == 2
        assert message in capsys.readouterr().err


def test_segments_old_weight_flag_names_the_new_one(capsys):
    with pytest.raises(SystemExit) as refused:
        main(["segment", "S", "--scores", "log", "--w-obs-grid", "0.1,1"])
    assert refused.value.code == 2
    assert "--w-obs-grid is now --w-frame-grid" in capsys.readouterr().err


def test_simulate_and_calibrate_hand_over_their_knobs_and_grid(record, capsys, tmp_path):
    calls = record(simulate, "simulate_twin", SimpleNamespace(line=lambda: "wrote it"))
    assert main(["simulate", "duplo-blocks", "--out", "T", "--seed", "2", "--knob", "videos=8", "--small",
                 "--workers", "3", "--resume"]) == 0
    assert calls[0][0] == ("duplo-blocks", Path("T"), 2, {"videos": "8"}, True, 3, False, True)
    assert capsys.readouterr().out == "wrote it\n"
    assert main(["simulate", "ikea-chair", "--out", "T", "--knob", "dropout"]) == 2
    assert "--knob takes NAME=VALUE, got 'dropout'" in capsys.readouterr().err
    calls = record(calibration, "calibrate", {"knobs": {}})
    assert main(["calibrate", "ikea-chair", "--out", str(tmp_path), "--workers", "1", "--knob", "participants=1"]) == 0
    args, kwargs = calls[0]
    assert args[0] == CHAIR and args[1] == tmp_path and args[3] == DEFAULT_GRID and args[4] == CALIBRATION_SEEDS
    assert args[5] == "pairwise_translation" and args[6].participants == 1 and kwargs == {"overwrite": False,
                                                                                          "resume": False}
    assert main(["calibrate", "ikea-chair", "--out", str(tmp_path), "--workers", "1", "--grid", "dropout=0.1,0.2",
                 "--seeds", "7,8"]) == 0
    assert calls[1][0][3] == {"dropout": (0.1, 0.2)} and calls[1][0][4] == (7, 8)


def test_calibrate_refuses_a_grid_it_cannot_read_before_calibrating(record, capsys, tmp_path):
    calls = record(calibration, "calibrate", {"knobs": {}})
    for grid, message in (("dropout=a,b", "--grid takes NAME=V1,V2,..., got 'dropout=a,b'"),
                          ("dropout", "--grid takes NAME=V1,V2,..., got 'dropout'"),
                          ("dropout=", "--grid dropout= lists no values; give NAME=V1,V2,...")):
        assert main(["calibrate", "ikea-chair", "--out", str(tmp_path), "--grid", grid]) == 2
        error = capsys.readouterr().err
        assert error == f"factorasm: error: {message}\n", error
    assert calls == []  # refused before calibrating


def test_check_audit_stats_and_plot_print_what_the_library_returns(record, capsys):
    calls = record(dataset_reports, "dataset_summary", SimpleNamespace(lines=lambda: ["D: dataset", "valid"]))
    assert main(["check", "D"]) == 0 and main(["check", "D", "--model", "ikea_chair"]) == 0
    assert [args for args, _ in calls] == [(Path("D"), None), (Path("D"), CHAIR)]
    assert capsys.readouterr().out == "D: dataset\nvalid\n" * 2
    audit = {"connect_actions": 3, "imu_end_minus_click_s_quartiles": [0.25, 0.5, 1.0]}
    calls = record(dataset_reports, "audit_folder", audit)
    assert main(["audit", "D", "--json", "--tol-m", "0.05"]) == 0
    assert json.loads(capsys.readouterr().out) == audit and calls[0][0] == (Path("D"), 0.05, 10.0)
    assert main(["audit", "D", "--tol-deg", "5"]) == 0 and calls[1][0] == (Path("D"), 0.03, 5.0)
    assert capsys.readouterr().out == "connect_actions: 3\nimu_end_minus_click_s_quartiles: [0.25, 0.5, 1.0]\n"
    figures = {"videos": 2, "occluded_share": 0.5}
    calls = record(statistics, "blocks_statistics", figures)
    record(statistics, "format_statistics", "the figures beside the paper's")
    assert main(["stats", "D", "--json"]) == 0 and json.loads(capsys.readouterr().out) == figures
    assert main(["stats", "D"]) == 0 and capsys.readouterr().out == "the figures beside the paper's\n"
    assert [args for args, _ in calls] == [(Path("D"),)] * 2
    calls = record(dataset_reports, "plot_dataset_video", Path("written.png"))
    assert main(["plot", "D", "--video", "p01_efficient", "--out", "v.png"]) == 0
    assert calls[0][0] == (Path("D"), "p01_efficient", Path("v.png"))
    assert capsys.readouterr().out == "wrote written.png\n"


PLUGIN = ("from dataclasses import dataclass\nfrom typing import ClassVar\n"
          "from factorasm.factors import Factor, register_factor\n\n@register_factor\n@dataclass\n"
          "class Flat(Factor):\n    name: ClassVar[str] = 'flat_cli_plugin'\n")
"""A plugin whose import registers the factor ``flat_cli_plugin`` (never scored here)."""


def test_plugins_load_before_the_command_runs_and_workers_reach_its_executor(tmp_path, monkeypatch, capsys):
    """``--plugin FILE.py`` is imported before the command's function runs (so its factors are
    registered), and ``--workers 2`` gives that function a 2-process executor; a plugin that
    is not there stops the command before it runs. (Plugins at work in crossval's workers:
    tests/factors/test_factor_registry.py.)"""
    plugin = tmp_path / "cli_factor_plugin.py"
    plugin.write_text(PLUGIN)
    calls = []

    def crossval(*args, **kwargs):
        calls.append(("flat_cli_plugin" in FACTORS, kwargs["executor"]))
        return SimpleNamespace(text=lambda: "ran")

    monkeypatch.setattr(crossval_runs, "crossval", crossval)
    monkeypatch.setattr(sys, "path", list(sys.path))  # the plugin's folder is put on it
    try:
        assert main(["crossval", "ikea_chair", "--data", "D", "--factor", "flat_cli_plugin", "--plugin", str(plugin),
                     "--workers", "2"]) == 0
        ((registered, executor),) = calls
        assert registered and isinstance(executor, LocalExecutor) and executor.workers == 2
        assert capsys.readouterr().out == "ran\n"
        assert main(["crossval", "ikea_chair", "--plugin", "no_such_plugin_module"]) == 2
        assert capsys.readouterr().err == "factorasm: error: plugin 'no_such_plugin_module': no such file or module\n"
        assert len(calls) == 1
    finally:
        FACTORS.pop("flat_cli_plugin", None)
        sys.modules.pop("cli_factor_plugin", None)
