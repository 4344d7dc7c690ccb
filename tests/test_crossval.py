"""Cross-validation end to end on a small twin: outputs, resume, failures, executors, report."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from factorasm.cli import main
from factorasm.data.synthetic import TwinConfig, simulate_ikea_chair
from factorasm.experiments import crossval as crossval_module
from factorasm.experiments.crossval import CrossvalError, CrossvalPlan, fold_groups, run_crossval
from factorasm.experiments.executors import make_executor
from factorasm.experiments.outputs import load_fold_results
from factorasm.experiments.protocol import FoldSettings

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "ikea_chair.toml"


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    return simulate_ikea_chair(tmp_path_factory.mktemp("twin") / "data", seed=3, config=TwinConfig(participants=2))


def plan(twin, factor="pairwise_translation", **settings) -> CrossvalPlan:
    return CrossvalPlan(MODEL, twin, factor, "loo", FoldSettings(**settings), plots=False)


def rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as stream:
        return list(csv.reader(stream))


def test_a_run_writes_the_papers_table_and_every_video(twin, tmp_path):
    with make_executor("local", 1) as executor:
        table = run_crossval(plan(twin), tmp_path / "run", executor)
    summary = rows(tmp_path / "run" / "summary.csv")
    assert summary[0] == ["name", "Accuracy", "Edit Score", "Overlap Score"]
    assert [r[0] for r in summary[1:]] == ["assembly", "action"]
    assert all("+/-" in cell for r in summary[1:] for cell in r[1:])
    per_video = rows(tmp_path / "run" / "per_video.csv")
    assert [r[0] for r in per_video[1:]] == ["p01_efficient", "p01_youtuber", "p02_efficient", "p02_youtuber"]
    records = load_fold_results(tmp_path / "run")
    accuracy = [r["metrics"]["assembly"]["accuracy"] for r in records]
    assert table["assembly"]["Accuracy"] == f"{np.mean(accuracy):.1f}+/-{np.std(accuracy):.1f}"
    for r in records:  # a fold never sees its test video: its vocabulary is the training states'
        assert r["vocabulary_size"] >= 2 and 0.0 <= r["out_of_vocabulary"] < 1.0
        assert r["parameters"]["lam"] > 0
        predictions = rows(tmp_path / "run" / "predictions" / f"{r['video']}.csv")
        assert predictions[0] == ["frame", "true_state", "predicted_state", "true_action", "predicted_action"]
        assert [int(p[2]) for p in predictions[1:]] == r["predicted"]
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["factor"] == "pairwise_translation" and set(config["versions"]) >= {"numpy", "gtsam", "torch"}


def test_a_failed_fold_keeps_the_others_and_resume_runs_only_it(twin, tmp_path, monkeypatch):
    real = crossval_module.run_fold
    calls = []

    def flaky(tests, *args):
        calls.append(tests[0].name)
        if tests[0].name == "p02_efficient":
            raise RuntimeError("injected failure")
        return real(tests, *args)

    monkeypatch.setattr(crossval_module, "run_fold", flaky)
    with make_executor("local", 1) as executor, pytest.raises(CrossvalError, match=r"1 of 4 folds failed.*fold 2 \(p02_efficient\).*injected"):
        run_crossval(plan(twin), tmp_path / "run", executor)
    assert sorted(p.name for p in (tmp_path / "run" / "folds").glob("*.json")) == ["fold_00.json", "fold_01.json", "fold_03.json"]
    monkeypatch.setattr(crossval_module, "run_fold", real)
    with make_executor("local", 1) as executor:
        with pytest.raises(CrossvalError, match="already holds a run; pass --resume"):
            run_crossval(plan(twin), tmp_path / "run", executor)
        with pytest.raises(CrossvalError, match="another configuration .*settings"):
            run_crossval(plan(twin, outlier_nats=5.0), tmp_path / "run", executor, resume=True)
        calls.clear()
        monkeypatch.setattr(crossval_module, "run_fold", lambda tests, *a: calls.append(tests[0].name) or real(tests, *a))
        run_crossval(plan(twin), tmp_path / "run", executor, resume=True)
    assert calls == ["p02_efficient"]
    assert len(load_fold_results(tmp_path / "run")) == 4


def test_executors_give_identical_results(twin, tmp_path):
    results = {}
    for name, kind, workers in (("serial", "local", 1), ("processes", "local", 2), ("dask", "dask", 2)):
        with make_executor(kind, workers) as executor:
            run_crossval(plan(twin, "pose_graph"), tmp_path / name, executor)
        results[name] = sorted(load_fold_results(tmp_path / name), key=lambda r: r["video"])
    for name in ("processes", "dask"):
        for a, b in zip(results["serial"], results[name]):
            assert a["predicted"] == b["predicted"] and a["metrics"] == b["metrics"]
            assert a["parameters"] == pytest.approx(b["parameters"], rel=1e-9)


def test_k_folds_and_bad_fold_counts():
    videos = [f"v{k}" for k in range(5)]
    assert fold_groups(videos, "2") == [["v0", "v2", "v4"], ["v1", "v3"]]
    assert fold_groups(videos, "loo") == [[v] for v in videos]
    with pytest.raises(CrossvalError, match="need 2 <= k <= 5"):
        fold_groups(videos, "9")
    with pytest.raises(CrossvalError, match="'loo' or a number"):
        fold_groups(videos, "all")


def test_the_command_runs_reports_and_refuses_bad_input(twin, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["crossval", str(MODEL), "--data", str(twin), "--out", str(out), "--workers", "1", "--folds", "2"]) == 0
    printed = capsys.readouterr().out
    assert "pose_graph on" in printed and "| assembly |" in printed and (out / "plots" / "confusion.png").exists()
    assert (out / "plots" / "p01_efficient.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["report", str(out)]) == 0
    assert "2 folds" in capsys.readouterr().out
    assert main(["crossval", str(MODEL), "--data", str(twin), "--out", str(tmp_path / "x"), "--factor", "imu"]) == 2
    assert "declares no factor 'imu'; it declares: pose_graph, pairwise_translation" in capsys.readouterr().err
    bad_model = tmp_path / "bad.toml"
    bad_model.write_text(MODEL.read_text().replace("[factors.pairwise_translation]", "[factors.pairwise_translation]\nlamda = 3"))
    assert main(["crossval", str(bad_model), "--data", str(twin), "--out", str(tmp_path / "y")]) == 2
    assert "factors.pairwise_translation.lamda" in capsys.readouterr().err
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "dataset.json").write_text("{\"format\": \"factorasm-dataset/1\"")
    assert main(["crossval", str(MODEL), "--data", str(broken), "--out", str(tmp_path / "z")]) == 2
    assert "dataset.json" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "holds no summary.csv" in capsys.readouterr().err


def test_the_crossval_benchmark_times_each_executor_side_by_side():
    from factorasm.experiments.bench import bench_crossval

    result = bench_crossval(MODEL, seed=2, factor="pairwise_translation", executors=(("local", 1), ("local", 2)),
                            knobs={"participants": "1"})
    assert result["local_1_workers_s"] > 0 and result["local_2_workers_s"] > 0
    assert result["identical_across_executors"] is True
    assert set(result["local_1_workers_summary"]) == {"assembly", "action"}


def test_decode_trains_on_the_other_videos_and_prints_the_segments(twin, tmp_path, capsys):
    out = tmp_path / "p01.csv"
    assert main(["decode", str(MODEL), "--data", str(twin), "--video", "p01_efficient", "--out", str(out),
                 "--factor", "pairwise_translation"]) == 0
    printed = capsys.readouterr().out
    assert "trained on the other videos" in printed and "assembly: accuracy" in printed and "<- " in printed
    lines = out.read_text().splitlines()
    assert lines[0] == "time,true_state,predicted_state" and len(lines) > 50
    assert main(["decode", str(MODEL), "--data", str(twin), "--video", "p07_x"]) == 2
    assert "no video 'p07_x'" in capsys.readouterr().err


def test_the_open_vocabulary_can_predict_states_no_training_video_shows(tmp_path):
    data = simulate_ikea_chair(tmp_path / "data", seed=5, config=TwinConfig(participants=1, swap_rate=0.5))
    with make_executor("local", 1) as executor:
        run_crossval(plan(data, vocabulary="open"), tmp_path / "open", executor)
        run_crossval(plan(data, vocabulary="closed"), tmp_path / "closed", executor)
    open_records, closed_records = load_fold_results(tmp_path / "open"), load_fold_results(tmp_path / "closed")
    candidates = json.loads((tmp_path / "open" / "candidates.json").read_text())["states"]
    assert len(candidates) > 1000 and all(r["vocabulary_size"] == len(candidates) for r in open_records)
    assert all(r["out_of_vocabulary"] == 0.0 for r in open_records)
    assert any(r["out_of_vocabulary"] > 0.0 for r in closed_records)  # swapped steps: states the other video lacks
    for r in closed_records:  # the closed vocabulary never predicts a state its training lacks
        training = next(o for o in closed_records if o["video"] != r["video"])["truth"]
        assert set(r["predicted"]) <= set(training)
