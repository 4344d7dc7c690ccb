"""``factorasm crossval`` on a blocks model (``experiments/blocks_crossval.py``, ``blocks_runs.py``):
the run folder and the paper's two tables on a small twin, resume, the refusals, the relative
improvement as the paper computes it, and states told apart by colour."""

from __future__ import annotations

import csv
import json
import os
import shutil

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, Joint, StateVocabulary, load_model
from factorasm.assembly.modelfile import resolve_model_path
from factorasm.errors import FactorasmError
from factorasm.executors import Executor
from factorasm.data.format.dataset import load_dataset
from factorasm.evaluation.report import report
from factorasm.experiments.blocks_crossval import JOINT_HEADER, PAPER_ABLATION, ablation_rows
from factorasm.experiments.blocks_inputs import BIN_S, BlocksInputError
from factorasm.experiments.image_assembly import ImageRunError, keyframed_vocabulary
from factorasm.experiments.blocks_states import PhysicalActions, PhysicalStates
from factorasm.experiments.crossval_runs import crossval
from factorasm.factors.imu.features import FeatureSpec
from tests.conftest import ROOT

BLOCKS_MODEL = load_model("duplo_blocks")


def _read(path) -> list[list[str]]:
    with open(path, newline="") as handle:
        return list(csv.reader(handle))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A three-video keyframed twin, a tiny train-imu run and an image run over it, and a copy of
    the blocks model file without the pose-graph factor (a user's edited model file)."""
    from factorasm.experiments.image_assembly import ImagePlan, score_images, score_stream_images
    from factorasm.experiments.imu_connections import ImuPlan, train_imu
    from factorasm.experiments.simulate import simulate_twin
    from factorasm.factors.image.scenes import ImageScoreSettings

    root = tmp_path_factory.mktemp("blocks_crossval")
    simulate_twin("duplo-blocks", root / "twin", seed=5, small=True, workers=1, bar=False,
                  knobs={"videos": "3", "keyframed_videos": "3", "stored_rate_hz": "0.05"})
    train_imu(ImuPlan(root / "twin", folds=3, seed=3, features=FeatureSpec(rate_hz=10.0),
                      tcn={"channels": [4, 4], "kernel_size": 5, "dropout": 0.0},
                      training={"epochs": 2, "pairs_per_epoch": 3, "validation_pairs": 4}), root / "imu", plots=False)
    score_images(ImagePlan(str(root / "twin"), ImageScoreSettings(refine_share=0.9)), root / "image")
    score_stream_images(ImagePlan(str(root / "twin"), ImageScoreSettings(refine_share=0.9)), root / "image", resume=True)
    text = resolve_model_path("duplo_blocks").read_text()
    model = root / "blocks_two_factors.toml"
    model.write_text(text[:text.index("[factors.pose_graph]")])
    return root, model


def _run(inputs, out, **options):
    root, model = inputs
    runs = {"imu_run": root / "imu", "image_run": root / "image", **options}
    return crossval(model, root / "twin", out, **runs)


def test_the_run_writes_the_papers_two_tables_from_its_cells(inputs, tmp_path) -> None:
    runs = _run(inputs, tmp_path / "run")
    out = runs.out
    summary = _read(out / "summary.csv")
    assert summary[0] == ["name", "Edit Score (assembly)", "Edit Score (action)"]
    assert [row[0] for row in summary[1:]] == ["VIDEO", "VIDEO + IMU"]
    ablation = _read(out / "ablation.csv")
    assert [row[0] for row in ablation[1:5]] == list(PAPER_ABLATION)
    assert {row[0] for row in ablation[5:]} == {"IMU + SEQ", "VIDEO + SEQ"}
    means = {}
    for row in ablation[1:]:
        per_video = _read(out / "cells" / row[0].lower().replace(" + ", "+").replace(" ", "_") / "per_video.csv")
        edits = [float(r[5]) for r in per_video[1:]]
        assert len(edits) == 3 and row[1].startswith(f"{np.mean(edits):.1f}+/-")  # the cell's mean over videos
        means[row[0]] = np.mean(edits)
    video_imu = (100 - means["VIDEO"]) / (100 - means["VIDEO + IMU"]) - 1
    assert float(ablation[3][2]) == pytest.approx(100 * video_imu, abs=0.2) and ablation[3][3] == "VIDEO"
    assert summary[2][1] == ablation[4][1]  # VIDEO + IMU in the results table is the fused cell with the sequence
    config = json.loads((out / "config.json").read_text())
    assert config["segments"] == "known" and len(config["folds"]) == 3 and set(config["inputs"]) == {
        "imu_connection", "template_registration"}
    text = runs.text()
    assert "results" in text and "ablation" in text and "77.5" in text  # with the paper's figures
    assert sorted(p.name for p in (out / "plots").glob("*.png")) == ["confused.png", "v000.png", "v001.png", "v002.png"]
    predictions = _read(out / "cells" / "video+imu+seq" / "predictions.csv")
    assert predictions[0][:5] == ["video", "segment", "keyframe_s", "true_state", "predicted_state"]
    assert len(predictions) - 1 == sum(int(r[2]) for r in _read(out / "cells" / "video+imu+seq" / "per_video.csv")[1:])


def test_without_runs_the_command_makes_the_evidence_into_the_run_folder(inputs, tmp_path) -> None:
    root, model = inputs
    tiny = tmp_path / "tiny_recipe.toml"
    tiny.write_text(model.read_text().replace("channels = [8, 8, 16, 16, 32, 32]", "channels = [4, 4]")
                    .replace("kernel_size = 25", "kernel_size = 5").replace("epochs = 15", "epochs = 2"))
    out = crossval(tiny, root / "twin", tmp_path / "run").out
    assert (out / "inputs" / "imu" / "summary.csv").is_file()
    assert len(list((out / "inputs" / "image" / "image_scores").glob("*.npz"))) == 3
    config = json.loads((out / "config.json").read_text())
    assert config["inputs"]["imu_connection"]["run"] == str((out / "inputs" / "imu").resolve())
    assert [row[0] for row in _read(out / "summary.csv")[1:]] == ["VIDEO", "VIDEO + IMU"]


def test_joint_segmentation_decodes_the_full_streams_into_its_own_table(inputs, tmp_path) -> None:
    root, _ = inputs
    out = _run(inputs, tmp_path / "run", segments="joint").out
    summary = _read(out / "summary.csv")
    assert summary[0] == JOINT_HEADER
    assert [row[0] for row in summary[1:]] == ["IMU", "VIDEO", "VIDEO + IMU", "IMU + SEQ", "VIDEO + SEQ",
                                               "VIDEO + IMU + SEQ"]
    assert not (out / "ablation.csv").exists()
    config = json.loads((out / "config.json").read_text())
    assert config["segments"] == "joint" and config["bin_s"] == BIN_S
    dataset = load_dataset(root / "twin")
    predictions = _read(out / "cells" / "video+imu+seq" / "predictions.csv")
    assert predictions[0][:5] == ["video", "bin", "time_s", "true_state", "predicted_state"]
    for video in dataset.videos:
        rows = [r for r in predictions[1:] if r[0] == video.name]
        stream = np.load(root / "image" / "stream_scores" / f"{video.name}.npz")
        odds = np.load(root / "imu" / "log_odds" / f"{video.name}.npz")
        last = max(stream["timestamps"].max(), odds["times"].max())
        assert len(rows) == int(last // BIN_S) + 1  # every bin to the end of the streams
        assert float(rows[-1][2]) == pytest.approx((len(rows) - 0.5) * BIN_S)
    accuracy = [np.mean([r[3] == r[4] for r in predictions[1:] if r[0] == v.name]) for v in dataset.videos]
    assert summary[-1][1].startswith(f"{100 * np.mean(accuracy):.1f}+/-")  # the table is the predictions'
    assert "joint segmentation on a 1 s grid" in report(out)
    messages: list[str] = []  # the shipped model declares the pose graph too, which scores keyframes only
    full = crossval("duplo_blocks", root / "twin", tmp_path / "full", imu_run=root / "imu", image_run=root / "image",
                    segments="joint", progress=messages.append).out
    assert any("joint segmentation leaves out pose_graph" in m for m in messages)
    assert set(json.loads((full / "config.json").read_text())["factors"]) == {"imu_connection", "template_registration"}
    assert (full / "summary.csv").read_text() == (out / "summary.csv").read_text()
    without = tmp_path / "no_stream"
    shutil.copytree(root / "image", without, ignore=shutil.ignore_patterns("stream_scores"))
    with pytest.raises(BlocksInputError, match=r"no stream image scores .*image-assembly --stream"):
        _run(inputs, tmp_path / "b", segments="joint", image_run=without)


def test_the_stream_is_every_stored_frame_but_the_keyframes_and_needs_no_keyframes(inputs, tmp_path) -> None:
    root, _ = inputs
    dataset = load_dataset(root / "twin")
    for video in dataset.videos:
        stored = np.load(root / "image" / "stream_scores" / f"{video.name}.npz")
        marked = {k.timestamp for k in video.keyframes}
        assert marked <= set(video.rgbd.timestamps.tolist())  # control: the keyframes are stored frames
        assert stored["timestamps"].tolist() == [t for t in video.rgbd.timestamps.tolist() if t not in marked]
    bare = tmp_path / "bare"
    shutil.copytree(root / "twin", bare)
    for keyframes in bare.glob("*/keyframes.csv"):
        keyframes.unlink()
    unmarked = load_dataset(bare)
    assert [v.name for v in keyframed_vocabulary(unmarked, stream=True)[0]] == [v.name for v in dataset.videos]
    with pytest.raises(ImageRunError, match="no video has keyframes"):
        keyframed_vocabulary(unmarked)


def test_the_bench_times_the_uncached_run_and_checks_its_evidence_against_the_cache(inputs, tmp_path) -> None:
    from benchmarks.blocks_crossval import _same_evidence, bench_blocks_crossval
    from factorasm.experiments.blocks_runs import make_input

    root, model = inputs
    default = tmp_path / "default_image"  # the settings the uncached run uses
    make_input("image", load_model(model), root / "twin", default, Executor(), False, lambda message: None)
    result = bench_blocks_crossval(model, root / "twin", root / "imu", default, executors=(("local", 1),), full=True,
                                   cached=False)
    assert result["uncached_evidence_equals_cached"] is True and result["folds"] == 3
    assert result["uncached_local_1_workers_s"] >= result["uncached_local_1_workers_folds_s"] > 0
    assert not any(key.startswith("cached_") for key in result) and "identical_across_executors" not in result
    changed = tmp_path / "changed"  # control: one score off in a copy of the cache
    shutil.copytree(default, changed)
    path = sorted((changed / "image_scores").glob("*.npz"))[0]
    with np.load(path) as stored:
        arrays = {k: stored[k] for k in stored.files}
    arrays["scores"][0, 0] += 1.0
    np.savez(path, **arrays)
    assert _same_evidence(default, changed) is False and _same_evidence(default, default) is True
    for folder, timing in ((tmp_path / "a", 1.0), (tmp_path / "b", 2.0)):  # NaN equals NaN; timings are not evidence
        (folder / "pose_graph" / "detections").mkdir(parents=True)
        np.savez(folder / "pose_graph" / "detections" / "v.npz", covariance=np.array([np.nan, 1.0]),
                 pose_graph_s=np.array([timing]), observed=np.array([True, False]))
    assert _same_evidence(tmp_path / "a", tmp_path / "b") is True
    with pytest.raises(ValueError, match="nothing to time"):
        bench_blocks_crossval(model, root / "twin", root / "imu", default, cached=False)


def test_resume_runs_only_the_missing_folds_and_gives_the_same_tables(inputs, tmp_path) -> None:
    out = _run(inputs, tmp_path / "run").out
    summary, ablation = (out / "summary.csv").read_text(), (out / "ablation.csv").read_text()
    folds = sorted((out / "cells").glob("*/folds/fold_*.json"))
    kept = {p: os.stat(p).st_mtime_ns for p in folds[1:]}
    folds[0].unlink()
    _run(inputs, tmp_path / "run", resume=True)
    assert folds[0].exists() and all(os.stat(p).st_mtime_ns == t for p, t in kept.items())
    assert (out / "summary.csv").read_text() == summary and (out / "ablation.csv").read_text() == ablation
    with pytest.raises(FactorasmError, match="--resume"):
        _run(inputs, tmp_path / "run")


def test_bad_inputs_are_refused_with_what_to_do(inputs, tmp_path) -> None:
    root, model = inputs
    bare = tmp_path / "bare"
    shutil.copytree(root / "twin", bare)
    for keyframes in bare.glob("*/keyframes.csv"):
        keyframes.unlink()
    with pytest.raises(BlocksInputError, match="no video has keyframes.*--segments known"):
        crossval(model, bare, tmp_path / "a", imu_run=root / "imu", image_run=root / "image")
    manifest = json.loads((root / "twin" / "dataset.json").read_text())
    manifest.pop("imu")
    no_imu = tmp_path / "no_imu"
    shutil.copytree(root / "twin", no_imu)
    (no_imu / "dataset.json").write_text(json.dumps(manifest))
    for table in no_imu.glob("*/imu_*.csv"):
        table.unlink()
    with pytest.raises(BlocksInputError, match=r"\[factors.imu_connection\], whose data stream .* lacks: IMU"):
        crossval(model, no_imu, tmp_path / "b", imu_run=root / "imu", image_run=root / "image")
    copy = tmp_path / "copy"
    shutil.copytree(root / "twin", copy)
    with pytest.raises(BlocksInputError, match="a run of .*twin, not of .*copy"):
        crossval(model, copy, tmp_path / "c", imu_run=root / "imu", image_run=root / "image")
    with pytest.raises(FactorasmError, match="--ablation applies to the chair"):
        _run(inputs, tmp_path / "d", ablation=True)
    with pytest.raises(FactorasmError, match="known segments are the blocks experiment's protocol"):
        crossval("ikea_chair", root / "twin", tmp_path / "e", segments="known")


def test_the_relative_improvement_is_the_papers() -> None:
    means = {name: float(value.split("+/-")[0]) for name, value in PAPER_ABLATION.items()}
    rows = ablation_rows({name: (PAPER_ABLATION[name], "", mean) for name, mean in means.items()})
    assert [row[2] for row in rows[1:]] == ["", "5.7", "25.0", "100.9"]  # the paper prints 5.66, 25.0, 101
    assert [row[3] for row in rows[1:]] == ["", "IMU", "VIDEO", "VIDEO + IMU"]


def test_states_are_told_apart_by_colour_and_steps_by_the_bricks_they_join() -> None:
    def on_red(top: str, shift: int) -> AssemblyState:
        row = [1, 2, 3, 4]
        pairs = [(1, row[shift]), (2, row[shift + 1]), (3, row[shift] + 4), (4, row[shift + 1] + 4)]
        return AssemblyState.from_joints(BLOCKS_MODEL, [Joint(top, f"anti_stud_{a}", "red_2x4", f"stud_{b}")
                                                        for a, b in pairs])

    left, centre, right, green = on_red("blue_2x2", 0), on_red("blue_2x2", 1), on_red("blue_2x2", 2), on_red("green_2x2", 0)
    assert len(StateVocabulary(BLOCKS_MODEL, [left, centre, green])) == 2  # the model's symmetry merges the colours
    states = PhysicalStates(BLOCKS_MODEL, [left, centre, right, green])
    assert len(states) == 3 and states.index(left) == states.index(right) != states.index(green)
    assert [s.joints for s in PhysicalStates(BLOCKS_MODEL, [green, centre, left])] == [s.joints for s in states]
    actions = PhysicalActions(states)
    empty_to = {name: actions(None, states.index(s)) for name, s in (("left", left), ("right", right), ("green", green))}
    assert empty_to["left"] == empty_to["right"] != empty_to["green"]
    assert actions.describe(empty_to["green"]) == "+green_2x2-red_2x4"


class _DiesOnce:
    """A fold task that ends its worker process abruptly the first time it meets the fold of
    ``victim`` (a marker file records that it has), then runs as the run's own task; every
    worker that runs one notes its pid in ``marker.pids``."""

    def __init__(self, function, marker: str, victim: str) -> None:
        self.function, self.marker, self.victim = function, marker, victim

    def __call__(self, *arguments):
        with open(self.marker + ".pids", "a") as pids:
            pids.write(f"{os.getpid()}\n")
        if list(arguments[2]) == [self.victim] and not os.path.exists(self.marker):
            open(self.marker, "w").close()
            os._exit(9)
        return self.function(*arguments)


def _killing(base):
    """An executor class whose tasks run under :class:`_DiesOnce`."""

    class Killing(base):
        def __init__(self, workers: int, marker: str, victim: str) -> None:
            super().__init__(workers)
            self.marker, self.victim = marker, victim

        def run(self, function, tasks):
            return super().run(_DiesOnce(function, self.marker, self.victim), tasks)

    return Killing


def _files(out) -> dict[str, str]:
    return {name: (out / name).read_text() for name in ("summary.csv", "ablation.csv")}


def test_a_killed_local_worker_stops_the_run_clearly_and_resume_finishes_it_as_if_undisturbed(inputs, tmp_path) -> None:
    import psutil

    from factorasm.executors import LocalExecutor, WorkerDied

    undisturbed = _run(inputs, tmp_path / "undisturbed").out
    executor = _killing(LocalExecutor)(2, str(tmp_path / "killed"), "v001")
    with executor, pytest.raises(WorkerDied, match="a worker process died.*resumed run does the rest"):
        _run(inputs, tmp_path / "run", executor=executor)
    pids = {int(line) for line in (tmp_path / "killed.pids").read_text().split()}
    assert (tmp_path / "killed").exists() and pids and os.getpid() not in pids
    assert not [pid for pid in pids if psutil.pid_exists(pid) and
                psutil.Process(pid).status() != psutil.STATUS_ZOMBIE]  # no worker outlives the run
    finished = sorted((tmp_path / "run" / "cells").glob("*/folds/*.json"))
    assert len(finished) < len(sorted((undisturbed / "cells").glob("*/folds/*.json")))
    _run(inputs, tmp_path / "run", resume=True)
    assert _files(tmp_path / "run") == _files(undisturbed)


def test_a_lost_dask_worker_is_retried_and_the_run_ends_as_if_undisturbed(inputs, tmp_path, monkeypatch) -> None:
    pytest.importorskip("distributed")
    from factorasm.executors import DaskExecutor

    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    undisturbed = _run(inputs, tmp_path / "undisturbed").out
    with _killing(DaskExecutor)(2, str(tmp_path / "killed"), "v001") as executor:
        _run(inputs, tmp_path / "run", executor=executor)
    assert (tmp_path / "killed").exists()  # the worker did die once
    assert _files(tmp_path / "run") == _files(undisturbed)
