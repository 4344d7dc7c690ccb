"""Cross-validation end to end on a small twin: outputs, resume, failures, executors, report,
and leak-proof folds (a test video's labels never change its predictions)."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, StateVocabulary, load_model
from factorasm.assembly.labels import LabelRow, actions_from_labels, write_labels
from factorasm.data.format.dataset import MarkerTable, load_dataset, write_dataset
from factorasm.twins import TwinConfig, simulate_ikea_chair
from factorasm.experiments import crossval as crossval_module
from factorasm.pipelines.corpus import candidate_states, frame_states
from factorasm.experiments.crossval import (
    CrossvalError,
    CrossvalPlan,
    decode_video,
    fold_groups,
    prepare_corpus,
    run_crossval,
)
from factorasm.executors import Executor, make_executor
from factorasm.evaluation.metrics import pooled_f1_at_k
from factorasm.errors import FactorasmError
from factorasm.evaluation.report import report
from factorasm.experiments.crossval_runs import crossval
from factorasm.experiments.fit import decode_held_out
from factorasm.experiments.outputs import load_fold_results
from factorasm.experiments.predictions import state_name
from factorasm.experiments.run_folders import OutputFolderError
from factorasm.pipelines.files import PipelineError
from factorasm.pipelines.protocol import FoldResult, FoldSettings, run_fold
from factorasm.factors.base import factors_from_model

ROOT = Path(__file__).resolve().parents[2]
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
    assert summary[0][:4] == ["name", "Accuracy", "Edit Score", "Overlap Score"]
    assert summary[0][4:] == [f"F1@{k} (mean over videos)" for k in (10, 25, 50)] + [
        f"F1@{k} (pooled over videos)" for k in (10, 25, 50)]
    assert [r[0] for r in summary[1:]] == ["assembly", "action"]
    assert all("+/-" in cell for r in summary[1:] for cell in r[1:7])
    per_video = rows(tmp_path / "run" / "per_video.csv")
    assert [r[0] for r in per_video[1:]] == ["p01_efficient", "p01_youtuber", "p02_efficient", "p02_youtuber"]
    records = load_fold_results(tmp_path / "run")
    dataset = load_dataset(twin)
    videos = {v.name: v for v in dataset.videos}
    accuracy = [r["metrics"]["assembly"]["accuracy"] for r in records]
    assert table["assembly"]["Accuracy"] == f"{np.mean(accuracy):.1f}+/-{np.std(accuracy):.1f}"
    f1 = [r["metrics"]["assembly"]["f1@25"] for r in records]
    assert table["assembly"]["F1@25 (mean over videos)"] == f"{np.mean(f1):.1f}+/-{np.std(f1):.1f}"
    pooled = pooled_f1_at_k([r["predicted"] for r in records], [r["truth"] for r in records], 25)
    assert summary[1][summary[0].index("F1@25 (pooled over videos)")] == f"{pooled:.1f}"
    for r in records:  # a fold's closed vocabulary is exactly the states its training videos show
        training = {s for o in records if o["video"] != r["video"] for s in o["truth"]}
        assert r["vocabulary_size"] == len(training) >= 2
        assert set(r["predicted"]) <= training
        assert r["out_of_vocabulary"] == pytest.approx(np.mean([s not in training for s in r["truth"]]))
        assert r["parameters"]["lam"] > 0
        frames = rows(tmp_path / "run" / "predictions" / r["video"] / "frames.csv")
        assert frames[0] == ["time", "state", "name", "action", "true_state", "true_name", "true_action"]
        assert [int(p[1]) for p in frames[1:]] == r["predicted"] and [int(p[4]) for p in frames[1:]] == r["truth"]
        assert [float(p[0]) for p in frames[1:]] == r["times"] and r["times"][0] >= 0.0
        labelled = frame_states(dataset, videos[r["video"]], np.asarray(r["times"]))  # the labels' own variants
        assert [p[5] for p in frames[1:]] == [state_name(s) for s in labelled]
    states = rows(tmp_path / "run" / "predictions" / "states.csv")
    assert states[0] == ["state", "name", "num_joints", "num_components", "joints"]
    assert len({s[1] for s in states[1:]}) == len(states) - 1  # names are unique
    tables = list((tmp_path / "run").rglob("*.csv"))  # summary, per_video, states, actions, frames, labels
    assert len(tables) > 8 and not [t for t in tables if b"\r" in t.read_bytes()]  # \n line ends only
    assert len(states) - 1 == len(json.loads((tmp_path / "run" / "candidates.json").read_text())["states"])
    assert rows(tmp_path / "run" / "predictions" / "actions.csv")[0] == ["action", "kind", "added", "removed"]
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
        with pytest.raises(CrossvalError, match="already holds a run; pass --resume to finish it, --overwrite to "
                                                "replace it, or choose another --out"):
            run_crossval(plan(twin), tmp_path / "run", executor)
        with pytest.raises(CrossvalError, match="another configuration .*settings"):
            run_crossval(plan(twin, outlier_nats=5.0), tmp_path / "run", executor, resume=True)
        candidates = tmp_path / "run" / "candidates.json"  # folds of a run that indexed other candidates
        written = candidates.read_text()
        earlier = json.loads(written)
        candidates.write_text(json.dumps({**earlier, "states": earlier["states"][::-1]}))
        with pytest.raises(CrossvalError, match="other candidate states"):
            run_crossval(plan(twin), tmp_path / "run", executor, resume=True)
        candidates.write_text(written)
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


def test_folds_dealt_by_a_seed_cover_every_video_once_and_refuse_loo():
    videos = [f"v{k}" for k in range(12)]
    groups = fold_groups(videos, "3", seed=5)
    assert sorted(v for g in groups for v in g) == sorted(videos) and [len(g) for g in groups] == [4, 4, 4]
    assert all(g == sorted(g, key=videos.index) for g in groups)  # each fold in the dataset's order
    assert groups == fold_groups(videos, "3", seed=5) != fold_groups(videos, "3", seed=6)
    assert groups != fold_groups(videos, "3")
    with pytest.raises(CrossvalError, match="--fold-seed draws k folds"):
        fold_groups(videos, "loo", seed=5)


def test_crossval_runs_reports_claims_its_folder_and_refuses_bad_input(twin, tmp_path):
    out = tmp_path / "run"
    messages = []
    settings = FoldSettings(w_obs_grid=(5.0, 10.0))  # far too heavy: each fold picks the grid's lower edge
    runs = crossval(MODEL, twin, out, folds="2", settings=settings, progress=messages.append)
    printed = runs.text()
    assert runs.out == out and runs.seeds is None and runs.cells == {"pose_graph": {0: out}}
    assert "pose_graph on" in printed and "| assembly |" in printed and (out / "plots" / "confusion.png").exists()
    assert "pooled over videos" in printed and "MS-TCN" in printed and "2 folds" in report(out)
    assert (out / "plots" / "p01_efficient.png").read_bytes()[:4] == b"\x89PNG"
    edge = [m for m in messages if m.startswith("warning:")]  # counted per fold, not per video (4 videos, 2 folds)
    assert edge == ["warning: w_obs chose the lower edge (5) of its grid in 2 of 2 folds; its grid runs from 5 to "
                    "10: the best value may lie beyond it; widen the grid (w_obs_grid, --w-obs-grid)"]
    with pytest.raises(OutputFolderError, match="pass --overwrite to replace it, --resume to finish the run there"):
        crossval(MODEL, twin, out, folds="2", settings=settings)
    again = crossval(MODEL, twin, out, folds="2", settings=settings, resume=True)  # every fold done: nothing runs
    assert again.text() == printed
    with pytest.raises(CrossvalError, match="declares no factor 'imu'; it declares: pose_graph, pairwise_translation"):
        crossval(MODEL, twin, tmp_path / "x", factor="imu")
    bad_model = tmp_path / "bad.toml"
    bad_model.write_text(MODEL.read_text().replace("[factors.pairwise_translation]", "[factors.pairwise_translation]\nlamda = 3"))
    with pytest.raises(FactorasmError, match=r"factors\.pairwise_translation\.lamda"):
        crossval(bad_model, twin, tmp_path / "y")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "dataset.json").write_text("{\"format\": \"factorasm-dataset/1\"")
    with pytest.raises(FactorasmError, match="dataset.json"):
        crossval(MODEL, broken, tmp_path / "z")
    with pytest.raises(FactorasmError, match="holds no summary.csv"):
        report(tmp_path)
    assert not any((tmp_path / name).exists() for name in ("x", "z"))  # refused before anything was written


def test_the_crossval_benchmark_times_each_executor_side_by_side():
    from benchmarks.crossval import bench_crossval

    result = bench_crossval(MODEL, seed=2, factor="pairwise_translation", executors=(("local", 1), ("local", 2)),
                            knobs={"participants": "1"})
    assert result["local_1_workers_s"] > 0 and result["local_2_workers_s"] > 0
    assert result["identical_across_executors"] is True
    assert set(result["local_1_workers_summary"]) == {"assembly", "action"}


def test_decode_trains_on_the_other_videos_and_lists_the_segments(twin, tmp_path):
    out = tmp_path / "p01"
    decoded = decode_held_out(MODEL, "p01_efficient", twin, factor="pairwise_translation", out=out)
    printed = "\n".join(decoded.lines())
    assert "fitted on the 3 other labelled videos" in printed and "assembly: accuracy" in printed and "<- " in printed
    assert decoded.pipeline.trained_on == ("p01_youtuber", "p02_efficient", "p02_youtuber")
    lines = (out / "p01_efficient" / "frames.csv").read_text().splitlines()
    assert lines[0] == "time,state,name,action,true_state,true_name,true_action" and len(lines) == len(decoded.times) + 1
    assert float(lines[1].split(",")[0]) == 0.0
    frames = rows(out / "p01_efficient" / "frames.csv")[1:]
    assert [int(f[1]) for f in frames] == decoded.predicted.tolist()
    assert decoded.metrics["assembly"]["accuracy"] == pytest.approx(100 * np.mean([f[1] == f[4] for f in frames]))
    with pytest.raises(OutputFolderError, match="pass --overwrite to replace it, or choose another --out$"):
        decode_held_out(MODEL, "p01_efficient", twin, out=out)
    with pytest.raises(PipelineError, match="no video 'p07_x'"):
        decode_held_out(MODEL, "p07_x", twin)


# ------------------------------------------------------------------------ leak-proof folds
# A fold may read its test videos' factor terms, never their labels: replacing a test video's
# labels.csv (by another video's, shifted in time, or with its actions in reverse order) must
# leave its predicted states, the fitted parameters and w_obs bit-identical.

TEST_VIDEO = "p01_efficient"


def relabelled(source: Path, out: Path, video: str, labels: Sequence[LabelRow]) -> Path:
    """A byte-for-byte copy of the dataset at ``source`` whose ``video`` has ``labels``."""
    shutil.copytree(source, out)
    write_labels(out / video / "labels.csv", labels)
    return out


def shifted(labels: Sequence[LabelRow], seconds: float) -> list[LabelRow]:
    """Every row ``seconds`` later."""
    return [dataclasses.replace(row, start=row.start + seconds, end=row.end + seconds) for row in labels]


def reversed_actions(labels: Sequence[LabelRow]) -> list[LabelRow]:
    """The same intervals, the actions (rows sharing an interval) in reverse order: another
    valid build through other intermediate states."""
    groups: list[list[LabelRow]] = []
    for row in labels:
        if groups and (groups[-1][0].start, groups[-1][0].end) == (row.start, row.end):
            groups[-1].append(row)
        else:
            groups.append([row])
    return [dataclasses.replace(row, start=first[0].start, end=first[0].end)
            for first, group in zip(groups, groups[::-1]) for row in group]


def predicted_states(result: FoldResult, candidates: StateVocabulary) -> list[frozenset]:
    """The labelled joints of each frame's predicted candidate (candidates store label-free
    representatives, so equal states give equal joint sets)."""
    return [candidates[int(i)].joints for i in result.predicted]


def true_states(result: FoldResult, candidates: StateVocabulary) -> list[frozenset]:
    return [candidates[int(i)].joints for i in result.truth]


def assert_same_predictions(first: FoldResult, first_candidates: StateVocabulary,
                            second: FoldResult, second_candidates: StateVocabulary, what: str) -> None:
    """Bit-identical predicted states and ``w_obs``, and fitted factor parameters equal to
    1e-12 relative, where the truths differ. (A test video can add states to the corpus's
    candidates; the pose graph then scores every video's components in larger batches, and
    batched matrix products may round the last bit differently. Nothing of the labels reaches
    the fit: the fold's columns, labels and inlier frames are the same.)"""
    assert true_states(first, first_candidates) != true_states(second, second_candidates), f"{what}: same truth"
    assert predicted_states(first, first_candidates) == predicted_states(second, second_candidates), what
    assert first.w_obs == second.w_obs, what
    assert first.parameters.keys() == second.parameters.keys(), what
    for name, value in first.parameters.items():
        assert second.parameters[name] == pytest.approx(value, rel=1e-12, abs=1e-15), what
    assert first.vocabulary_size == second.vocabulary_size, what


@pytest.mark.parametrize("factor", ["pairwise_translation", "pose_graph"])
def test_a_test_videos_labels_never_change_its_closed_vocabulary_predictions(twin, tmp_path, factor):
    labels = {v.name: v.labels for v in load_dataset(twin).videos}
    variants = {"another video's labels": labels["p02_youtuber"], "shifted 2.5 s": shifted(labels[TEST_VIDEO], 2.5),
                "actions reversed": reversed_actions(labels[TEST_VIDEO])}
    reference, _, candidates = decode_video(plan(twin, factor), TEST_VIDEO)
    for k, (name, rows) in enumerate(variants.items()):
        changed, _, changed_candidates = decode_video(plan(relabelled(twin, tmp_path / f"v{k}", TEST_VIDEO, rows), factor),
                                                      TEST_VIDEO)
        assert_same_predictions(reference, candidates, changed, changed_candidates, name)


def cut_after(source: Path, out: Path, video: str, actions: int) -> Path:
    """The dataset at ``source`` with ``video`` ending between its ``actions``-th labelled
    action and the next: its later detections and label rows dropped, so it never shows the
    states after that action."""
    dataset = load_dataset(source)
    videos: dict[str, tuple[Mapping[str, MarkerTable], Sequence[LabelRow]]] = {}
    for v in dataset.videos:
        tables, labels = v.markers, v.labels
        if v.name == video:
            steps = actions_from_labels(v.labels, dataset.model)
            cut = (steps[actions - 1].end + steps[actions].start) / 2
            tables = {camera: MarkerTable(t.timestamp[t.timestamp <= cut], t.marker[t.timestamp <= cut],
                                          t.values[t.timestamp <= cut]) for camera, t in tables.items()}
            labels = [row for row in labels if row.end <= cut]
        videos[v.name] = (tables, labels)
    return write_dataset(out, dataset.name, dataset.model_path, dataset.frame_rate_hz, dataset.cameras,
                         dataset.bundles, videos)


def video_states(root: Path, name: str) -> list[AssemblyState]:
    """The true state of every frame of one video."""
    dataset = load_dataset(root)
    video = next(v for v in dataset.videos if v.name == name)
    return frame_states(dataset, video, dataset.part_observations(video)[0])


@pytest.fixture(scope="module")
def half_built(tmp_path_factory):
    """Two videos; the training one stops after 4 of its actions while the test one builds the
    whole chair, so the test video shows states no training video does."""
    folder = tmp_path_factory.mktemp("half_built")
    data = simulate_ikea_chair(folder / "twin", seed=4, config=TwinConfig(participants=1))
    return cut_after(data, folder / "data", "p01_youtuber", 4)


def open_folds(root: Path) -> tuple[StateVocabulary, dict[str, FoldResult]]:
    """The open-vocabulary fold of :data:`TEST_VIDEO` with the pairwise feature (whose scores
    tie often: it masks unseen parts for every hypothesis), decoded by the semi-Markov model and
    by framewise argmax (where every tie shows), on one prepared corpus."""
    run = plan(root, vocabulary="open")
    corpus = prepare_corpus(run, Executor())
    tests = [v for v in corpus.videos if v.name == TEST_VIDEO]
    training = [v for v in corpus.videos if v.name != TEST_VIDEO]
    factor = factors_from_model(load_model(MODEL))[run.factor_name]
    return corpus.candidates, {
        decoding: run_fold(tests, training, factor, corpus.candidates,
                           dataclasses.replace(run.settings, sequence_model=decoding == "semi-Markov"), corpus.allowed)[0]
        for decoding in ("semi-Markov", "framewise")}


def test_the_open_vocabulary_predicts_states_no_training_video_shows_and_ignores_test_labels(half_built, tmp_path):
    training = StateVocabulary(load_dataset(half_built).model, video_states(half_built, "p01_youtuber"))
    closed, _, closed_candidates = decode_video(plan(half_built, vocabulary="closed"), TEST_VIDEO)
    candidates, opened = open_folds(half_built)
    assert closed.out_of_vocabulary > 0.2 and opened["semi-Markov"].out_of_vocabulary == 0.0
    assert opened["semi-Markov"].vocabulary_size == len(candidates) > 1000
    assert all(closed_candidates[int(i)] in training for i in closed.predicted)  # the closed vocabulary cannot
    unseen = [candidates[int(i)] for i in opened["semi-Markov"].predicted if candidates[int(i)] not in training]
    assert len(unseen) >= 5, "the open vocabulary never predicts a state its training lacks"
    furthest = max(len(state.joints) for state in training)  # beyond the furthest training state
    assert max(len(state.joints) for state in unseen) > furthest
    # The open fold ignores its test labels: the same candidates (order and representatives)
    # and the same predictions. Before the fix candidates put the states attested in every
    # video first, and framewise argmax (where ties show) changed on about a third of the
    # frames when the test video's actions were reversed.
    labels = next(v.labels for v in load_dataset(half_built).videos if v.name == TEST_VIDEO)
    changed_candidates, changed = open_folds(relabelled(half_built, tmp_path / "reversed", TEST_VIDEO,
                                                        reversed_actions(labels)))
    assert [s.joints for s in changed_candidates] == [s.joints for s in candidates]
    for decoding in opened:
        assert_same_predictions(opened[decoding], candidates, changed[decoding], changed_candidates, decoding)


def test_closed_candidates_are_label_free_in_order_and_representatives(twin, tmp_path):
    """Closed candidates are the attested classes in canonical form and order: the same states
    labelled otherwise (the two identical beams swapped in every video) give the same candidates."""
    dataset = load_dataset(twin)
    reference = candidate_states(dataset, "closed")
    swap = {"front_beam": "back_beam", "back_beam": "front_beam"}
    swapped = tmp_path / "swapped"
    shutil.copytree(twin, swapped)
    for video in dataset.videos:
        write_labels(swapped / video.name / "labels.csv", [
            dataclasses.replace(row, object=swap.get(row.object, row.object), target=swap.get(row.target, row.target))
            for row in video.labels])
    assert [s.joints for s in candidate_states(load_dataset(swapped), "closed")] == [s.joints for s in reference]
    assert [len(s.joints) for s in reference] == sorted(len(s.joints) for s in reference)
    assert all(StateVocabulary.canonical(dataset.model, [s])[0].joints == s.joints for s in reference)


def test_canonical_form_is_one_member_of_the_class_whatever_member_it_starts_from(chair):
    from factorasm.assembly.symmetry import state_variants
    from factorasm.assembly.vocabulary import canonical_form, reachable_states, state_order_key

    for state in list(reachable_states(chair, max_states=300))[::15]:
        variants = state_variants(state)
        forms = {canonical_form(v).joints for v in variants}
        assert len(forms) == 1
        (form,) = forms
        assert AssemblyState(chair, form).equivalent(state)
        assert state_order_key(AssemblyState(chair, form)) == min(map(state_order_key, variants))
