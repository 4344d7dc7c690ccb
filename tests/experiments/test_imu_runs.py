"""``train-imu`` and the IMU-only row on a small blocks twin: the run's files, out-of-fold odds
(with a control that the audit catches a leak), resuming after a crash, and the command line."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest
import torch

from factorasm.cli.main import main
from factorasm.errors import FactorasmError
from factorasm.experiments.imu_assembly import imu_only_rows
from factorasm.experiments.imu_connections import ImuPlan, ImuRunError, audit_out_of_fold, train_imu
from factorasm.factors.imu.features import FeatureSpec

TINY = {"channels": [4, 4], "kernel_size": 5, "dropout": 0.0}
QUICK = {"epochs": 2, "pairs_per_epoch": 3, "validation_pairs": 4}


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    from factorasm.experiments.simulate import simulate_twin

    root = tmp_path_factory.mktemp("imu") / "twin"
    simulate_twin("duplo-blocks", root, seed=5, knobs={"videos": "4", "keyframed_videos": "2", "stored_rate_hz": "0.05"},
                  small=True, workers=1, bar=False)
    return root


@pytest.fixture(scope="module")
def run(twin, tmp_path_factory):
    out = tmp_path_factory.mktemp("imu_run") / "run"
    plan = ImuPlan(twin, folds=2, seed=3, features=FeatureSpec(rate_hz=10.0), tcn=TINY, training=QUICK)
    rows = train_imu(plan, out, plots=True)
    return plan, out, rows


def test_a_run_writes_the_paper_table_every_videos_odds_and_each_folds_classifier(run, twin) -> None:
    _, out, rows = run
    with (out / "summary.csv").open(newline="") as handle:
        table = list(csv.reader(handle))
    assert table[0] == ["name", "Accuracy", "Precision", "Recall", "F1"]
    assert [r[0] for r in table[1:]] == ["TCN (magnitudes, ours)", "speed agreement (training-free)", "TCN (paper)"]
    assert table[3][1:] == ["92.8+/-1.5", "87.1+/-3.1", "93.6+/-1.8", "90.2+/-1.6"]
    assert all("+/-" in cell for cell in table[1][1:2] + table[2][1:2])
    videos = sorted(p.name for p in twin.iterdir() if p.is_dir() and p.name.startswith("v"))
    assert sorted(p.stem for p in (out / "log_odds").glob("*.npz")) == videos
    with np.load(out / "log_odds" / f"{videos[0]}.npz") as stored:
        assert stored["log_odds"].shape == stored["truth"].shape == (28, len(stored["times"]))
    assert sorted(p.name for p in (out / "folds").iterdir()) == ["fold_0", "fold_1"]
    assert len(list((out / "plots").glob("*.png"))) == 2
    assert audit_out_of_fold(out) == {"folds": 2, "videos": 4}


def test_the_audit_catches_a_classifier_that_trained_on_its_test_video(run, tmp_path) -> None:
    import shutil

    _, out, _ = run
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    record = json.loads((copy / "folds" / "fold_0" / "metrics.json").read_text())
    path = copy / "folds" / "fold_0" / "classifier.pt"
    payload = torch.load(path, weights_only=True)
    payload["training"]["train_videos"].append(record["test"][0])  # the mutant: a leak
    torch.save(payload, path)
    with pytest.raises(ImuRunError, match=f"fold_0's classifier trained on its test video '{record['test'][0]}'"):
        audit_out_of_fold(copy)


def test_training_reads_only_the_folds_training_videos(twin, tmp_path, monkeypatch) -> None:
    """What train_classifier was handed, per fold, against the fold's test videos."""
    import factorasm.factors.imu.training as training

    handed, real = [], training.train_classifier

    def spy(train, validation, *args, **kwargs):
        handed.append({v.name for v in train} | {v.name for v in validation})
        return real(train, validation, *args, **kwargs)

    monkeypatch.setattr(training, "train_classifier", spy)
    plan = ImuPlan(twin, folds=2, seed=3, features=FeatureSpec(rate_hz=10.0), tcn=TINY, training={**QUICK, "epochs": 1})
    train_imu(plan, tmp_path / "run", plots=False)
    tests = [set(json.loads((tmp_path / "run" / "folds" / f"fold_{k}" / "metrics.json").read_text())["test"])
             for k in range(2)]
    assert len(handed) == 2 and all(not (seen & test) for seen, test in zip(handed, tests))
    assert all(seen | test == handed[0] | tests[0] for seen, test in zip(handed, tests))  # and everything else


def test_folds_on_two_worker_processes_match_the_run_in_this_process(run, tmp_path) -> None:
    from factorasm.executors import LocalExecutor

    plan, out, rows = run
    with LocalExecutor(2) as executor:
        train_imu(plan, tmp_path / "run", executor, plots=False)
    for k in range(2):
        here, there = (json.loads((folder / "folds" / f"fold_{k}" / "metrics.json").read_text())
                       for folder in (out, tmp_path / "run"))
        for key in ("test", "train", "validation"):
            assert here[key] == there[key]
        assert there["torch_threads"] == max(1, (os.cpu_count() or 1) // 2)
    for path in (out / "log_odds").glob("*.npz"):
        with np.load(path) as a, np.load(tmp_path / "run" / "log_odds" / path.name) as b:
            np.testing.assert_allclose(a["log_odds"], b["log_odds"], atol=1e-3)  # threads change only last bits


def test_a_failed_fold_is_reported_after_the_others_are_written(twin, tmp_path, monkeypatch) -> None:
    import factorasm.factors.imu.training as training

    real = training.train_classifier

    def second_fails(train, validation, *args, **kwargs):
        if second_fails.calls == 1:
            raise RuntimeError("out of memory")
        second_fails.calls += 1
        return real(train, validation, *args, **kwargs)

    second_fails.calls = 0
    monkeypatch.setattr(training, "train_classifier", second_fails)
    plan = ImuPlan(twin, folds=2, seed=3, features=FeatureSpec(rate_hz=10.0), tcn=TINY, training={**QUICK, "epochs": 1})
    with pytest.raises(ImuRunError, match=r"1 fold\(s\) failed, first fold 1: RuntimeError\('out of memory'\)"):
        train_imu(plan, tmp_path / "run", plots=False)
    assert (tmp_path / "run" / "folds" / "fold_0" / "metrics.json").exists()
    assert not (tmp_path / "run" / "folds" / "fold_1").exists()


def test_a_crashed_run_resumes_keeping_its_finished_folds(run, tmp_path) -> None:
    import shutil

    plan, out, rows = run
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    kept = (copy / "folds" / "fold_0" / "classifier.pt").read_bytes()
    (copy / "folds" / "fold_1" / "metrics.json").unlink()  # fold 1 never finished
    with pytest.raises(ImuRunError, match="already holds a train-imu run; pass --resume"):
        train_imu(plan, copy, plots=False)
    again = train_imu(plan, copy, resume=True, plots=False)
    assert (copy / "folds" / "fold_0" / "classifier.pt").read_bytes() == kept
    assert again == rows  # seeded: the redone fold is the same fold
    other = ImuPlan(plan.data, folds=2, seed=4, features=plan.features, tcn=TINY, training=QUICK)
    with pytest.raises(ImuRunError, match=r"another configuration \(differs in: seed\)"):
        train_imu(other, copy, resume=True, plots=False)


def test_the_imu_only_rows_score_every_segment_from_out_of_fold_odds(run, twin, tmp_path) -> None:
    import shutil

    _, out, _ = run
    names = sorted(p.stem for p in (out / "log_odds").glob("*.npz"))
    rows = imu_only_rows(twin, out, videos=names)
    assert [r["name"] for r in rows][-1] == "IMU only (paper)" and rows[-1]["edit"] == "40.3+/-18.1"
    for row in rows[:-1]:
        assert row["videos"] == names and len(row["per_video"]) == 4
        assert all(0.0 <= e <= 100.0 for e in row["per_video"])
    with pytest.raises(ImuRunError, match="no finished folds"):
        imu_only_rows(twin, tmp_path / "nothing", videos=names)
    shutil.copytree(twin, tmp_path / "other_twin")
    with pytest.raises(FactorasmError, match=f"holds the odds of {twin}, not of {tmp_path / 'other_twin'}"):
        imu_only_rows(tmp_path / "other_twin", out, videos=names)
    shutil.copytree(out, tmp_path / "run")
    (tmp_path / "run" / "log_odds" / f"{names[1]}.npz").unlink()
    with pytest.raises(FactorasmError, match=f"no out-of-fold connection odds for video '{names[1]}'"):
        imu_only_rows(twin, tmp_path / "run", videos=names)


def test_the_command_line_prints_the_imu_only_rows(run, twin, capsys) -> None:
    _, out, _ = run
    assert main(["imu-assembly", str(twin), "--run", str(out), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["name"] == "TCN, inner product (the paper's score)" and len(rows[0]["per_video"]) == 2  # keyframed
    assert main(["imu-assembly", str(twin), "--run", str(twin)]) == 2
    assert f"--run {twin}: not a train-imu run folder" in capsys.readouterr().err


def test_the_command_line_trains_and_prints_the_table(twin, tmp_path, capsys) -> None:
    out = tmp_path / "cli"
    code = main(["train-imu", str(twin), "--out", str(out), "--folds", "2", "--epochs", "1", "--rate-hz", "10",
                 "--inputs", "relative", "--no-plots", "--model", str(_tiny_model(tmp_path))])
    printed = capsys.readouterr().out
    assert code == 0 and "TCN (relative, ours)" in printed and "speed agreement (training-free)" in printed
    assert json.loads((out / "config.json").read_text())["features"]["inputs"] == "relative"
    assert main(["train-imu", str(twin), "--out", str(twin)]) == 2  # the output may not be the data
    assert f"--out {twin} overlaps {twin}, which this command reads" in capsys.readouterr().err


def _tiny_model(tmp_path):
    """models/duplo_blocks.toml with a tiny network in its classifier recipe."""
    from factorasm.assembly.modelfile import resolve_model_path

    text = resolve_model_path("duplo_blocks").read_text().replace("channels = [8, 8, 16, 16, 32, 32]", "channels = [4, 4]") \
        .replace("kernel_size = 25", "kernel_size = 5")
    path = tmp_path / "duplo_blocks.toml"
    path.write_text(text)
    return path


def test_bench_imu_times_an_epoch_and_a_videos_inference(twin, capsys) -> None:
    assert main(["bench", "imu", "--data", str(twin), "--repeats", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["benchmark"] == "imu" and result["videos"] == 4
    assert result["tcn"]["channels"] == [8, 8, 16, 16, 32, 32] and result["training"]["epochs"] == 15
    epoch = result["epoch_s"]
    assert epoch["train_pass"] > 0 and epoch["validation_pass"] > 0 and result["inference"]["pairs"] == 28
    assert result["five_fold_training_estimate_s"] == pytest.approx(
        5 * (15 * (epoch["train_pass"] + epoch["validation_pass"]) + epoch["one_off"]), rel=1e-2)
    batches = result["length_batches"]
    assert batches["pool"] == 8 and batches["random_over_pooled"] == pytest.approx(
        batches["random_train_pass_s"] / batches["train_pass_s"], rel=1e-2)


def test_labelled_intervals_count_a_many_row_action_once(twin) -> None:
    """The twin writes one label row per joint, so an action of several joints has several rows
    with one start and end: each action ends one interval, and a sample just after an action's
    end is in the state after it. The mutant (an interval per row, the bug this replaced) puts
    later samples in the wrong state."""
    from factorasm.assembly.labels import state_sequence
    from factorasm.data.format.dataset import load_dataset
    from factorasm.factors.imu.connections import labelled_intervals, labelled_states

    dataset = load_dataset(twin)
    multi = [v for v in dataset.videos if len({(r.start, r.end) for r in v.labels}) < len(v.labels)]
    assert multi, "the small twin should have an action of several rows"
    for video in multi:
        states, ends = labelled_intervals(video.labels, dataset.model)
        assert len(ends) == len(states) - 1 == len({(r.start, r.end) for r in video.labels})
        assert labelled_states(video.labels, dataset.model, ends + 1e-6) == states[1:]
        per_row = np.array([r.end for r in video.labels])  # the mutant's ends
        sequence = state_sequence(video.labels, dataset.model)
        wrong = [sequence[min(int(np.searchsorted(per_row, t, side="right")), len(sequence) - 1)] for t in ends + 1e-6]
        assert wrong != states[1:]


@pytest.mark.skipif(torch.cuda.is_available(), reason="the refusal is of a CUDA device this machine lacks")
def test_train_imu_refuses_a_device_it_lacks_before_writing_a_run(twin, tmp_path, capsys) -> None:
    assert main(["train-imu", str(twin), "--out", str(tmp_path / "run"), "--device", "cuda"]) == 2
    assert "device 'cuda': torch sees no CUDA device here; devices here: cpu" in capsys.readouterr().err
    assert not (tmp_path / "run" / "config.json").exists()
