"""The synthetic IKEA-chair twin: deterministic, round-trips through the dataset format, and
shows what it claims (grammar-following builds with undone mistakes, durations, detections)."""

from __future__ import annotations

import dataclasses
import subprocess

import numpy as np
import pytest

from factorasm.assembly.labels import actions_from_labels, state_sequence
from factorasm.cli import main
from factorasm.data.dataset import load_dataset, write_dataset
from factorasm.data.synthetic import CHAIR_MODEL, TwinConfig, build_actions, twin_videos
from factorasm.factors import PoseGraphFactor

SMALL = TwinConfig(participants=1)


def test_simulate_load_round_trip_is_identical(tmp_path):
    twin = twin_videos(seed=3, config=SMALL)
    root = write_dataset(tmp_path / "twin", "t", CHAIR_MODEL, 2.0, twin["cameras"], twin["bundles"], twin["videos"])
    dataset = load_dataset(root)
    assert [v.name for v in dataset.videos] == ["p01_efficient", "p01_youtuber"]
    for video in dataset.videos:
        tables, rows = twin["videos"][video.name]
        for camera, table in tables.items():
            for column in ("timestamp", "marker", "values"):
                np.testing.assert_array_equal(getattr(video.markers[camera], column), getattr(table, column))
        assert [dataclasses.replace(r, line=0) for r in video.labels] == list(rows)


def test_the_same_seed_writes_the_same_files_and_another_seed_does_not(tmp_path):
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        assert main(["simulate", "ikea-chair", "--out", str(tmp_path / name), "--seed", str(seed),
                     "--knob", "participants=1"]) == 0
    same = subprocess.run(["diff", "-r", "-q", str(tmp_path / "a"), str(tmp_path / "b")], capture_output=True, check=False)
    other = subprocess.run(["diff", "-r", "-q", str(tmp_path / "a"), str(tmp_path / "c")], capture_output=True, check=False)
    assert same.returncode == 0 and other.returncode == 1


def test_builds_follow_the_grammar_and_undo_their_mistakes(chair):
    twin = twin_videos(seed=1, config=TwinConfig(participants=3, error_rate=0.5))
    mistakes = 0
    for tables, rows in twin["videos"].values():
        states = state_sequence(rows, chair)
        assert len(states[-1].joints) == 8 and len(states[-1].components) == 1  # the finished chair
        actions = [a.action for a in actions_from_labels(rows, chair)]
        for k, action in enumerate(actions):
            if action.kind == "disconnect":
                mistakes += 1
                assert actions[k - 1] == action.inverse()  # undone at once
        assert all(len(t.timestamp) > 0 for t in tables.values())
    assert mistakes > 0
    rng = np.random.default_rng(0)
    goal = state_sequence(twin["videos"]["p01_efficient"][1], chair)[-1]
    assert all(len(build_actions(goal, 0.0, rng)) == 8 for _ in range(20))


def test_durations_follow_the_stated_medians():
    twin = twin_videos(seed=2, config=TwinConfig(participants=9))
    durations = {condition: [] for condition in ("efficient", "youtuber")}
    for name, (_, rows) in twin["videos"].items():
        durations[name.split("_")[1]] += [r.end - r.start for r in {(r.start, r.end): r for r in rows}.values()]
    assert np.median(durations["efficient"]) == pytest.approx(11.0, rel=0.15)
    assert np.median(durations["youtuber"]) == pytest.approx(11.0 * 1.6, rel=0.15)


def test_fused_poses_of_the_twin_identify_its_states(chair, tmp_path):
    """End to end: detections -> fused part poses -> the pose-graph score puts the labelled
    state on top (ties included) in nearly every frame of a video, with its outliers and
    dropouts: the fusion drops detections far from the medoid."""
    twin = twin_videos(seed=4, config=SMALL)
    root = write_dataset(tmp_path / "twin", "t", CHAIR_MODEL, 2.0, twin["cameras"], twin["bundles"], twin["videos"])
    dataset = load_dataset(root)
    video = dataset.videos[0]
    times, observations = dataset.part_observations(video)
    states = state_sequence(video.labels, chair)
    ends = sorted({r.end for r in video.labels})
    truth = [states[np.searchsorted(ends, t, side="right")] for t in times]
    distinct = list({s.canonical_key(): s for s in states}.values())
    scores = PoseGraphFactor().score(observations, distinct)
    index = [next(i for i, s in enumerate(distinct) if s.equivalent(t)) for t in truth]
    on_top = scores[np.arange(len(times)), index] >= scores.max(axis=1) - 1e-6 * np.maximum(1, np.abs(scores.max(axis=1)))
    assert on_top.mean() > 0.95


def test_bad_knobs_are_refused_by_name(capsys):
    assert main(["simulate", "ikea-chair", "--out", "/tmp/never", "--knob", "dropuot=0.3"]) == 2
    assert "unknown twin knob 'dropuot'; knobs: participants" in capsys.readouterr().err
    assert main(["simulate", "ikea-chair", "--out", "/tmp/never", "--knob", "dropout=1.5"]) == 2
    assert "dropout must be in [0, 1)" in capsys.readouterr().err
    assert main(["simulate", "ikea-chair", "--out", "/tmp/never", "--knob", "dropout"]) == 2
    assert "--knob takes NAME=VALUE" in capsys.readouterr().err


def test_plot_writes_a_png_of_one_video(tmp_path, capsys):
    assert main(["simulate", "ikea-chair", "--out", str(tmp_path / "twin"), "--knob", "participants=1"]) == 0
    out = tmp_path / "figure.png"
    assert main(["plot", str(tmp_path / "twin"), "--video", "p01_efficient", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert main(["plot", str(tmp_path / "twin"), "--video", "p09_nope", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert "no video 'p09_nope'" in error and "videos: p01_efficient, p01_youtuber" in error


def test_the_cached_twin_is_generated_once_per_configuration(tmp_path):
    from factorasm.data.synthetic import cached_twin

    messages = []
    first = cached_twin(1, TwinConfig(participants=1), tmp_path, messages.append)
    stamp = (first / "dataset.json").stat().st_mtime_ns
    assert cached_twin(1, TwinConfig(participants=1), tmp_path, messages.append) == first
    assert (first / "dataset.json").stat().st_mtime_ns == stamp and len(messages) == 1
    other = cached_twin(1, TwinConfig(participants=1, dropout=0.5), tmp_path, messages.append)
    assert other != first and len(messages) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([first.name, other.name])  # no staging left
