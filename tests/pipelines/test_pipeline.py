"""Fit once, apply anywhere: the README's "Your own recordings", a pipeline's file format and
what it refuses, and decoding recordings without labels."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from factorasm.assembly.labels import read_labels
from factorasm.data.format.dataset import Video, load_dataset
from factorasm.errors import DatasetFormatError, LabelFormatError
from factorasm.experiments.apply import apply_saved_pipeline
from factorasm.experiments.dataset_reports import dataset_summary
from factorasm.experiments.fit import decode_held_out, fit_and_save
from factorasm.experiments.run_folders import OutputFolderError
from factorasm.twins import TwinConfig, simulate_ikea_chair
from factorasm.pipelines.corpus import frame_states
from factorasm.experiments.crossval import CrossvalPlan, decode_video
from factorasm.pipelines.grid import GridEdgeWarning
from factorasm.pipelines.pipeline import FORMAT_VERSION, PipelineError, fit, load, save
from factorasm.pipelines.protocol import FoldSettings

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models" / "ikea_chair.toml"
HELD_OUT = "p02_efficient"
APPLY_IN_A_FRESH_PROCESS = ("import sys\nfrom factorasm.experiments.apply import apply_saved_pipeline\n"
                            "apply_saved_pipeline(*sys.argv[1:])")
"""``apply_saved_pipeline(PIPELINE, DATA, OUT)`` in a process that has fitted nothing."""


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    return simulate_ikea_chair(tmp_path_factory.mktemp("twin") / "data", seed=5, config=TwinConfig(participants=2))


def without_labels(twin: Path, out: Path, video: str) -> Path:
    """A copy of the dataset whose ``video`` has no labels.csv (the model path made absolute)."""
    shutil.copytree(twin, out)
    (out / video / "labels.csv").unlink()
    manifest = json.loads((out / "dataset.json").read_text())
    manifest["model"] = str(MODEL)
    (out / "dataset.json").write_text(json.dumps(manifest))
    return out


def frames_table(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("factor", ["pairwise_translation", "pose_graph"])
def test_fit_save_load_in_a_fresh_process_and_apply_gives_the_crossval_folds_predictions(twin, tmp_path, factor):
    """README, "Your own recordings": drop one video's labels, fit on the others and save
    (``fit_and_save``, what `fit` runs), apply (``apply_saved_pipeline``, what `apply` runs, in a
    fresh process that loads the pipeline) to the unlabelled video: its predicted states are
    those of its leave-one-out fold, and the labels.csv written for it replays to them."""
    reference, video_data, candidates = decode_video(CrossvalPlan(MODEL, twin, factor, plots=False), HELD_OUT)
    expected = [candidates[int(k)].joints for k in reference.predicted]
    data = without_labels(twin, tmp_path / "data", HELD_OUT)
    fit_and_save(MODEL, data, tmp_path / "pipeline", factor)
    done = subprocess.run([sys.executable, "-c", APPLY_IN_A_FRESH_PROCESS, str(tmp_path / "pipeline"), str(data),
                           str(tmp_path / "applied")], capture_output=True, text=True, cwd=tmp_path, check=False)
    assert done.returncode == 0, done.stderr
    pipeline = load(tmp_path / "pipeline")
    frames = frames_table(tmp_path / "applied" / HELD_OUT / "frames.csv")
    assert [float(f["time"]) for f in frames] == video_data.times.tolist()
    assert "true_state" not in frames[0]  # nothing labelled to compare with
    predicted = [pipeline.states[int(f["state"])].joints for f in frames]
    assert predicted == expected
    dataset = load_dataset(data)
    rows = read_labels(tmp_path / "applied" / HELD_OUT / "labels.csv", dataset.model)
    replay = frame_states(dataset, Video(HELD_OUT, data / HELD_OUT, {}, rows), video_data.times)
    assert [s.canonical_key() for s in replay] == [pipeline.states[int(f["state"])].canonical_key() for f in frames]
    with (tmp_path / "applied" / "metrics.csv").open() as handle:  # the labelled videos, each scored
        scored = [row["video"] for row in csv.DictReader(handle)]
    assert HELD_OUT not in scored and len(scored) == 3


def test_a_pipeline_reads_back_identically_and_refuses_what_it_cannot_trust(twin, tmp_path):
    dataset = load_dataset(twin)
    pipeline = fit(dataset, MODEL.read_text(), "pairwise_translation", FoldSettings())
    path = save(pipeline, tmp_path / "p")
    again = load(path)
    assert [s.joints for s in again.states] == [s.joints for s in pipeline.states]
    assert again.fold.values == pipeline.fold.values and again.trained_on == pipeline.trained_on
    for name in ("start", "end", "max_duration", "duration_log_prob"):
        np.testing.assert_array_equal(getattr(again.fold.crf, name), getattr(pipeline.fold.crf, name))
    np.testing.assert_array_equal(again.fold.crf.transitions.to_dense(), pipeline.fold.crf.transitions.to_dense())
    assert again.fold.crf.w_obs == pipeline.fold.crf.w_obs
    with pytest.raises(PipelineError, match="already exists"):
        save(pipeline, path)
    document = json.loads((path / "pipeline.json").read_text())
    for change, message in (({"format_version": FORMAT_VERSION + 1}, "upgrade factorasm"),
                            ({"model_text": document["model_text"] + "\n# edited\n"}, "does not match its model_sha256"),
                            ({"format": "something-else"}, "not a factorasm pipeline")):
        (path / "pipeline.json").write_text(json.dumps({**document, **change}))
        with pytest.raises(PipelineError, match=message):
            load(path)
    (path / "pipeline.json").write_text(json.dumps({k: v for k, v in document.items() if k != "states"}))
    with pytest.raises(PipelineError, match="missing field 'states'"):
        load(path)
    with pytest.raises(PipelineError, match="no such file"):
        load(tmp_path / "nowhere")


def test_fit_refuses_a_model_of_another_assembly_and_a_dataset_without_labels(twin, tmp_path):
    dataset = load_dataset(twin)
    duplo = (ROOT / "models" / "duplo.toml").read_text()
    with pytest.raises(PipelineError, match="another assembly"):
        fit(dataset, duplo, "pairwise_translation")
    data = tmp_path / "data"
    shutil.copytree(twin, data)
    for video in dataset.videos:
        (data / video.name / "labels.csv").unlink()
    with pytest.raises(PipelineError, match="no labelled video"):
        fit(load_dataset(data), MODEL.read_text(), "pairwise_translation")


def test_decode_works_without_labels_and_writes_times_as_numbers(twin, tmp_path):
    data = without_labels(twin, tmp_path / "data", HELD_OUT)
    decoded = decode_held_out(MODEL, HELD_OUT, data, factor="pairwise_translation", out=tmp_path / "decoded")
    assert decoded.metrics is None and f"{HELD_OUT} has no labels.csv: no metrics" in decoded.lines()
    frames = frames_table(tmp_path / "decoded" / HELD_OUT / "frames.csv")
    assert all(float(f["time"]) >= 0 and "np." not in f["time"] for f in frames)
    assert [float(f["time"]) for f in frames] == decoded.times.tolist()
    assert (tmp_path / "decoded" / "states.csv").exists()
    with pytest.raises(OutputFolderError, match="already exists and is not empty; pass --overwrite"):
        decode_held_out(MODEL, HELD_OUT, data, factor="pairwise_translation", out=tmp_path / "decoded")
    labelled = decode_held_out(MODEL, HELD_OUT, twin, factor="pairwise_translation")
    assert set(labelled.metrics) == {"assembly", "action"} and labelled.out is None
    assert any(line.startswith("assembly: accuracy") for line in labelled.lines())


def test_a_fitted_weight_at_the_edge_of_its_grid_is_reported_as_one_fold(twin):
    dataset = load_dataset(twin)
    with pytest.warns(GridEdgeWarning, match=r"^w_obs chose the (lower|upper) edge \((5|10)\) of its grid in 1 of 1 fold;"
                                             r".* widen the grid \(w_obs_grid, --w-obs-grid\)$"):
        pipeline = fit(dataset, MODEL.read_text(), "pairwise_translation", FoldSettings(w_obs_grid=(5.0, 10.0)))
    assert pipeline.fold.crf.w_obs in (5.0, 10.0)


def test_check_validates_a_dataset_and_summarises_it(twin, tmp_path):
    data = without_labels(twin, tmp_path / "data", HELD_OUT)
    summary = dataset_summary(data)
    assert [v.actions is None for v in summary.videos] == [v.name == HELD_OUT for v in summary.videos]
    printed = "\n".join(summary.lines())
    assert printed.endswith("valid") and f"  {HELD_OUT}: " in printed and "unlabelled" in printed
    assert "4 videos, 3 labelled" in printed
    (data / "p01_efficient" / "labels.csv").write_text("start,end,action,object,target,contacts\n1,2,connect,left_side,x,a-b\n")
    with pytest.raises(LabelFormatError, match="p01_efficient/labels.csv, line 2"):
        dataset_summary(data)


def test_installed_packages_register_factors_through_the_entry_point_group(monkeypatch, tmp_path):
    """``make_factor`` loads the ``factorasm.factors`` entry points when a name is unknown."""
    from factorasm.factors import FACTORS, make_factor, plugins

    (tmp_path / "installed_factor_pkg.py").write_text(
        "from dataclasses import dataclass\nfrom typing import ClassVar\nimport numpy as np\n"
        "from factorasm.factors import Factor, register_factor\n\n@register_factor\n@dataclass\n"
        "class Flat(Factor):\n    name: ClassVar[str] = 'flat_installed'\n\n"
        "    def score(self, observations, states):\n        return np.zeros((observations.num_frames, len(states)))\n")
    monkeypatch.syspath_prepend(str(tmp_path))

    class Point:
        def load(self):
            import installed_factor_pkg

            return installed_factor_pkg

    monkeypatch.setattr(plugins, "_loaded_entry_points", False)
    monkeypatch.setattr(plugins, "entry_points", lambda group: [Point()] if group == "factorasm.factors" else [])
    try:
        assert make_factor("flat_installed").name == "flat_installed"
    finally:
        FACTORS.pop("flat_installed", None)


def test_decode_without_data_decodes_the_cached_twin_of_its_seed(twin, monkeypatch):
    from factorasm import twins

    asked = []
    monkeypatch.setattr(twins, "cached_twin", lambda seed, cache=None, progress=None: asked.append(seed) or twin)
    decoded = decode_held_out(MODEL, HELD_OUT, seed=5, factor="pairwise_translation")
    assert asked == [5] and decoded.metrics is not None
    others = [v.name for v in load_dataset(twin).videos if v.name != HELD_OUT]
    assert sorted(decoded.pipeline.trained_on) == sorted(others)


def test_predicted_labels_replay_up_to_symmetry_with_single_steps_and_compound_changes(chair):
    """A first frame that is not empty (a zero-length action at its time), a change that is one
    connection only up to symmetry (written as that connection), and a change that removes and
    adds joints (a disconnect, then a connect, in the gap): the rows replay to the states."""
    from factorasm.assembly import StateVocabulary
    from factorasm.assembly.labels import parse_paper_label, state_sequence
    from factorasm.experiments.predictions import predicted_label_rows
    from tests.conftest import CHAIR_BUILD

    build = state_sequence([parse_paper_label(t, start=float(i), end=i + 0.5) for i, t in enumerate(CHAIR_BUILD)], chair)
    other = state_sequence([parse_paper_label("connect(right_side, back_beam, hole_2-hole_2)")], chair)[1]
    states = StateVocabulary.canonical(chair, [build[1], build[2], other])
    one_beam = next(k for k, s in enumerate(states) if s.equivalent(build[1]))
    two_beams = next(k for k, s in enumerate(states) if s.equivalent(build[2]))
    right_side = next(k for k, s in enumerate(states) if s.equivalent(other))
    predicted = np.array([one_beam, one_beam, two_beams, two_beams, right_side, right_side])
    times = np.arange(6) * 0.5
    rows = predicted_label_rows(states, times, predicted)
    replay = frame_states_of(chair, rows, times)
    assert [s.canonical_key() for s in replay] == [states[k].canonical_key() for k in predicted]
    steps: dict[tuple[float, float], set[str]] = {}
    for row in rows:
        steps.setdefault((row.start, row.end), set()).add(row.action)
    assert steps == {(0.0, 0.0): {"connect"}, (0.75, 1.0): {"connect"},  # one connection: the beam on the left side
                     (1.625, 1.75): {"disconnect"}, (1.875, 2.0): {"connect"}}  # both beams off, the right side's on
    assert sum(r.action == "connect" and (r.start, r.end) == (0.75, 1.0) for r in rows) == 1


def frame_states_of(model, rows, times):
    from factorasm.assembly.labels import state_sequence

    states = state_sequence(rows, model)
    ends = sorted({row.end for row in rows})
    return [states[int(np.searchsorted(ends, t, side="right"))] for t in times]


def test_a_framewise_pipeline_round_trips_and_overwrite_spares_folders_that_are_not_outputs(twin, tmp_path):
    dataset = load_dataset(twin)
    framewise = fit(dataset, MODEL.read_text(), "pairwise_translation", FoldSettings(sequence_model=False))
    again = load(save(framewise, tmp_path / "framewise"))
    assert framewise.fold.crf is None and again.fold.crf is None and again.fold.values == framewise.fold.values
    video = dataset.videos[0]
    np.testing.assert_array_equal(predict_states(again, dataset, video), predict_states(framewise, dataset, video))
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep me")
    with pytest.raises(PipelineError, match="not a pipeline folder"):
        save(framewise, precious, overwrite=True)
    with pytest.raises(OutputFolderError, match="holds no factorasm results"):
        apply_saved_pipeline(tmp_path / "framewise", twin, precious, overwrite=True)
    assert [p.name for p in precious.iterdir()] == ["notes.txt"] and (precious / "notes.txt").read_text() == "keep me"


def predict_states(pipeline, dataset, video):
    from factorasm.pipelines.pipeline import predict

    return predict(pipeline, dataset, video)[1]


def test_apply_can_let_a_recording_stop_mid_assembly(twin):
    """A pipeline fitted with counted end states ends every decode in a state training videos
    ended in; ``with_open_end`` (``apply --open-end``) lifts that."""
    dataset = load_dataset(twin)
    pipeline = fit(dataset, MODEL.read_text(), "pairwise_translation")
    assert pipeline.settings.end_states == "counted" and np.isneginf(pipeline.fold.crf.end).any()
    opened = pipeline.with_open_end()
    assert (opened.fold.crf.end == 0).all() and opened.settings.end_states == "any"
    assert opened.fold.crf.w_obs == pipeline.fold.crf.w_obs and opened.fold.values == pipeline.fold.values
    video = dataset.videos[0]
    times, observations = dataset.part_observations(video)
    cut = len(times) // 2  # the recording stops halfway through the build
    from factorasm.data.format.observations import PoseObservations

    half = PoseObservations.create(observations.parts, observations.poses[:cut], observations.observed[:cut])
    terms = pipeline.factor.linear_terms(half, list(pipeline.states))
    ends = {int(pipeline.fold.decode(terms)[-1]), int(opened.fold.decode(terms)[-1])}
    counted_ends = set(np.flatnonzero(np.isfinite(pipeline.fold.crf.end)).tolist())
    assert int(pipeline.fold.decode(terms)[-1]) in counted_ends
    assert ends - counted_ends, "the open end should let the half recording stop where it is"


def test_apply_refuses_a_dataset_of_another_assembly(twin, tmp_path):
    dataset = load_dataset(twin)
    save(fit(dataset, MODEL.read_text(), "pairwise_translation"), tmp_path / "pipeline")
    data = tmp_path / "data"
    shutil.copytree(twin, data)
    manifest = json.loads((data / "dataset.json").read_text())
    (data / "dataset.json").write_text(json.dumps({**manifest, "model": "duplo"}))
    with pytest.raises(DatasetFormatError, match="field 'model': names .*another assembly"):
        apply_saved_pipeline(tmp_path / "pipeline", data, tmp_path / "out")
    assert not (tmp_path / "out").exists()
