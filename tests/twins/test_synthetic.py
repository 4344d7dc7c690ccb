"""The synthetic IKEA-chair twin: deterministic, round-trips through the dataset format, and
shows what it claims (manual-order builds with undone mistakes, durations, physical events
inside the labels, continuous motion, detections that identify the states)."""

from __future__ import annotations

import dataclasses
import json
import subprocess

import numpy as np
import pytest

from factorasm.assembly import load_model
from factorasm.assembly.labels import actions_from_labels, parse_paper_label, state_sequence
from factorasm.data.format.dataset import load_dataset, write_dataset
from factorasm.errors import FactorasmError
from factorasm.experiments.dataset_reports import audit_folder, plot_dataset_video
from factorasm.experiments.simulate import simulate_twin
from factorasm.twins import (
    CHAIR_MODEL,
    FINISHED_CHAIR,
    TwinConfig,
    build_actions,
    manual_steps,
    twin_videos,
)
from factorasm.twins.common.audit import audit_dataset
from factorasm.twins.chair.twin import SHOW_LIFT_M, _handled_mask, _Stage
from factorasm.twins.common.motion import Choreography
from factorasm.factors import PoseGraphFactor
from factorasm.geometry.lie import se3_exp
from factorasm.geometry.se3 import invert

SMALL = TwinConfig(participants=1)
ONE = {"participants": "1"}
"""``simulate_twin``'s knobs (as ``--knob participants=1`` gives them) for the config ``SMALL``."""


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
        assert simulate_twin("ikea-chair", tmp_path / name, seed, ONE).root == tmp_path / name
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
    # Medians as stated; youtubers 1.6x slower, and a little more: fastening takes at least
    # fasten_min_s x the slowdown (4 s), which lengthens their shortest actions.
    assert np.median(durations["efficient"]) == pytest.approx(11.0, rel=0.15)
    assert 1.6 * 0.9 <= np.median(durations["youtuber"]) / np.median(durations["efficient"]) <= 1.6 * 1.3


def test_fused_poses_of_the_twin_identify_its_physical_states(chair, tmp_path):
    """End to end: detections -> fused part poses -> the pose-graph score puts the physically
    holding state on top (ties included) in nearly every frame, through hand occlusion,
    calibration errors, joint slack and correlated noise. Against the labelled
    state it does worse: the parts mate before the annotated end of each action."""
    twin = twin_videos(seed=4, config=SMALL)
    root = write_dataset(tmp_path / "twin", "t", CHAIR_MODEL, 2.0, twin["cameras"], twin["bundles"], twin["videos"])
    dataset = load_dataset(root)
    video = dataset.videos[0]
    times, observations = dataset.part_observations(video)
    states = state_sequence(video.labels, chair)
    changes = np.array([t for t, _ in twin["physical"][video.name].changes])
    ends = sorted({r.end for r in video.labels})
    distinct = list({s.canonical_key(): s for s in states}.values())
    scores = PoseGraphFactor().score(observations, distinct)
    on_top = {}
    for truth_name, boundaries in (("physical", changes), ("labels", ends)):
        truth = [states[np.searchsorted(boundaries, t, side="right")] for t in times]
        index = [next(i for i, s in enumerate(distinct) if s.equivalent(t)) for t in truth]
        best = scores.max(axis=1)
        on_top[truth_name] = (scores[np.arange(len(times)), index] >= best - 1e-6 * np.maximum(1, np.abs(best))).mean()
    assert on_top["physical"] > 0.95
    assert on_top["labels"] < on_top["physical"] - 0.03


def test_default_builds_follow_the_manuals_step_order(chair):
    """With no swaps every video is the manual's steps in order (not sorted by part name);
    with the default swap rate, any video that differs does so by swaps of neighbouring steps
    (a step moves at most two places: two swaps can meet)."""
    manual = manual_steps([parse_paper_label(t) for t in FINISHED_CHAIR])
    assert manual[0].parts == ("left_side", "front_beam") or set(manual[0].parts) == {"left_side", "front_beam"}
    assert [tuple(sorted(j.parts)) for j in manual][:2] == [("front_beam", "left_side"), ("back_beam", "left_side")]
    for config, exact in ((TwinConfig(participants=2, swap_rate=0.0), True), (TwinConfig(participants=9), False)):
        for _, rows in twin_videos(seed=11, config=config)["videos"].values():
            done = [a.action for a in actions_from_labels(rows, chair)]
            order = [manual.index(next(iter(a.added))) for a in done]
            if exact:
                assert order == list(range(8))
            else:
                assert sorted(order) == list(range(8))
                assert all(abs(a - b) <= 2 for a, b in zip(order, range(8)))


def test_physical_state_changes_fall_inside_the_labelled_actions():
    """Every physical change (mate or separation) lies inside its action's labelled interval,
    at least half a second from either boundary; label boundaries are never the changes."""
    twin = twin_videos(seed=5, config=TwinConfig(participants=3))
    gaps = []
    for name, (_, rows) in twin["videos"].items():
        intervals = sorted({(r.start, r.end) for r in rows})
        changes = [t for t, _ in twin["physical"][name].changes]
        assert len(changes) == len(intervals)
        for (start, end), change in zip(intervals, changes):
            assert start + 0.5 <= change <= end - 0.99
            gaps.append(end - change)
    assert np.median(gaps) > 2.0


def test_nothing_teleports_and_hands_move_at_hand_speed():
    """True part positions move at most the hand speed's worth between frames (minimum-jerk
    carries at 0.6 m/s), and parts that are not handled do not move (except when their whole
    component is turned or shown, which is handled)."""
    config = TwinConfig(participants=2)
    for events in twin_videos(seed=6, config=config)["physical"].values():
        step = np.linalg.norm(np.diff(events.poses[:, :, :3, 3], axis=0), axis=-1)
        assert step.max() <= config.hand_speed_m_per_s / config.frame_rate_hz * 1.05 + 1e-9
        idle = ~(events.handled[1:] | events.handled[:-1])
        assert step[idle].max(initial=0.0) < 1e-9


def test_a_youtuber_lifts_a_whole_component_rigidly_in_hand_and_puts_it_back():
    """``show``: the component rises by the stated lift with its parts' relative poses fixed, is
    in the builder's hands from the first moment to the last (hold included), and comes back
    to where it was; parts outside it stay put."""
    model = load_model(CHAIR_MODEL)
    rest = np.stack([se3_exp([0.0, 0.0, 0.3 * k, 0.4 * k, 0.1, 0.0]) for k in range(len(model.part_names))])
    stage = _Stage(model, TwinConfig(), np.random.default_rng(0), 1.6, Choreography(rest))
    component = ("left_side", "front_beam")
    end = stage.show(component, 1.0)
    group = stage.index(component)
    times = np.linspace(0.0, end + 1.0, 2000)
    poses = stage.choreography.poses(times)
    relative = invert(poses[:, group[0]]) @ poses[:, group[1]]
    np.testing.assert_allclose(relative, np.broadcast_to(invert(rest[group[0]]) @ rest[group[1]], relative.shape), atol=1e-12)
    rise = np.linalg.norm(poses[:, list(group)][..., :3, 3] - rest[list(group)][:, :3, 3], axis=-1).max(axis=1)
    assert rise.max() == pytest.approx(np.linalg.norm(SHOW_LIFT_M), rel=1e-6)
    np.testing.assert_allclose(poses[-1], rest, atol=1e-12)
    others = [k for k in range(len(rest)) if k not in group]
    np.testing.assert_allclose(poses[:, others], np.broadcast_to(rest[others], poses[:, others].shape))
    held = _handled_mask(stage.handled, times, len(rest))
    moving = (times >= 1.0) & (times <= end)
    assert held[moving][:, list(group)].all() and not held[~moving].any() and not held[:, others].any()
    lifted = rise > 0.2
    assert 2.0 <= np.ptp(times[lifted]) <= 5.0 + 2 * 1.2  # the 2-5 s hold, plus the ends of the carries


def test_the_twin_gives_no_boundary_away_and_no_fused_part_jumps(tmp_path):
    """The audit of a written twin: few connect actions whose parts come within 3 cm / 10 deg
    of the joint only at the labelled end (the old twin: 59%), and no fused jump over 0.5 m."""
    simulate_twin("ikea-chair", tmp_path / "twin", seed=7, knobs={"participants": "3"})
    report = audit_dataset(load_dataset(tmp_path / "twin"))
    assert report.connect_actions == 48
    assert report.onset_at_end / report.connect_actions <= 0.25
    assert report.settled_at_end / report.connect_actions <= 0.25
    assert report.max_jump_m < 0.5
    assert json.loads(json.dumps(audit_folder(tmp_path / "twin"))) == report.as_dict()  # what `audit --json` prints


def test_larger_markers_are_seen_more():
    """``marker_length_m`` acts: detections need enough pixels (its effect on noise is tested
    in test_twin_sensors)."""
    counts = {}
    for length in (0.05, 0.12):
        twin = twin_videos(seed=8, config=TwinConfig(participants=1, marker_length_m=length))
        tables = [t for tables, _ in twin["videos"].values() for t in tables.values()]
        counts[length] = sum(len(t.timestamp) for t in tables)
    assert counts[0.12] > 1.3 * counts[0.05]


def test_bad_knobs_are_refused_by_name_before_anything_is_written(tmp_path):
    """(A knob without ``=``: tests/cli/test_commands.py.)"""
    with pytest.raises(FactorasmError, match="unknown twin knob 'dropuot'; knobs: participants"):
        simulate_twin("ikea-chair", tmp_path / "never", knobs={"dropuot": "0.3"})
    with pytest.raises(FactorasmError, match=r"dropout must be in \[0, 1\)"):
        simulate_twin("ikea-chair", tmp_path / "never", knobs={"dropout": "1.5"})
    assert not (tmp_path / "never").exists()


def test_plot_writes_a_png_of_one_video(tmp_path):
    twin = simulate_twin("ikea-chair", tmp_path / "twin", knobs=ONE).root
    out = tmp_path / "figure.png"
    assert plot_dataset_video(twin, "p01_efficient", out) == out
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    with pytest.raises(FactorasmError, match="no video 'p09_nope' in .*; videos: p01_efficient, p01_youtuber$"):
        plot_dataset_video(twin, "p09_nope", out)


def test_the_cached_twin_is_generated_once_per_configuration(tmp_path):
    from factorasm.twins import cached_twin

    messages = []
    first = cached_twin(1, TwinConfig(participants=1), tmp_path, messages.append)
    stamp = (first / "dataset.json").stat().st_mtime_ns
    assert cached_twin(1, TwinConfig(participants=1), tmp_path, messages.append) == first
    assert (first / "dataset.json").stat().st_mtime_ns == stamp and len(messages) == 1
    other = cached_twin(1, TwinConfig(participants=1, dropout=0.5), tmp_path, messages.append)
    assert other != first and len(messages) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([first.name, other.name])  # no staging left


def _estimate_spread(config: TwinConfig, by_camera: bool) -> float:
    """Median over (frame, part) of the spread of one part's position estimates from its
    distinct markers seen by the top camera (``by_camera``: the distance between the two
    cameras' estimates from the same marker instead)."""
    twin = twin_videos(seed=9, config=config)
    owner = {m: part for part, markers in twin["bundles"].items() for m in markers}
    spreads = []
    for tables, _ in twin["videos"].values():
        estimates: dict[tuple[float, str], dict[tuple[str, int], np.ndarray]] = {}
        for camera, table in tables.items():
            for t, m, pose in zip(table.timestamp, table.marker, table.poses):
                part = owner[int(m)]
                world = twin["cameras"][camera] @ pose @ np.linalg.inv(twin["bundles"][part][int(m)])
                estimates.setdefault((t, part), {})[camera, int(m)] = world[:3, 3]
        for seen in estimates.values():
            if by_camera:
                spreads += [np.linalg.norm(p - seen["bottom", m]) for (c, m), p in seen.items()
                            if c == "top" and ("bottom", m) in seen]
            else:
                points = np.array([p for (c, _), p in seen.items() if c == "top"])
                if len(points) > 1:
                    spreads.append(np.linalg.norm(points - points.mean(axis=0), axis=1).max())
    return float(np.median(spreads))


def test_marker_gluing_and_camera_calibration_errors_are_what_makes_estimates_disagree():
    """With the sensor noise off, a part's estimates from its markers agree to the detections'
    reported precision (``REPORTED_DECIMALS``: 10 um, 1e-5) unless the markers' true placement
    differs from the manifest's (per video), and the two cameras agree unless their extrinsics
    are off (per dataset)."""
    exact = TwinConfig(participants=1, marker_noise_px=1e-9, flip_rate=0.0, marker_calibration_deg=0.0,
                       marker_calibration_m=0.0, camera_calibration_deg=0.0, camera_calibration_m=0.0)
    precision = 3e-5  # metres: 5e-6 rounding per coordinate and 1e-5 per quaternion component, on 0.3 m arms
    assert _estimate_spread(exact, by_camera=False) < precision
    glued = dataclasses.replace(exact, marker_calibration_deg=1.0, marker_calibration_m=0.002)
    assert 0.002 < _estimate_spread(glued, by_camera=False) < 0.05
    assert _estimate_spread(glued, by_camera=True) < precision  # the same marker: its gluing error cancels
    assert _estimate_spread(exact, by_camera=True) < precision
    rig = dataclasses.replace(exact, camera_calibration_deg=0.3, camera_calibration_m=0.003)
    assert 0.002 < _estimate_spread(rig, by_camera=True) < 0.05


def test_recordings_run_on_for_a_random_time_after_the_last_action():
    twin = twin_videos(seed=10, config=TwinConfig(participants=3))
    tails = [twin["physical"][name].times[-1] - max(r.end for r in rows) for name, (_, rows) in twin["videos"].items()]
    assert min(tails) > 0.0 and np.std(tails) > 0.5
