"""The twins' shared pieces: rigid group motion, the marker camera's occlusion, noise and flips."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.twins.common.motion import Choreography, min_jerk
from factorasm.twins.chair.sensors import (
    MarkerCamera,
    MarkerLayout,
    MarkerNoise,
    detect_markers,
    flip_chance,
    occluded_by_boxes,
    persistent_bernoulli,
)
from factorasm.geometry.ambiguity import planar_pose_alternative
from factorasm.geometry.lie import se3_exp
from factorasm.geometry.se3 import invert


def _noise(**settings) -> MarkerNoise:
    """The sensor's settings with the twin's defaults, some replaced."""
    defaults = {"marker_length_m": 0.08, "marker_noise_px": 0.3, "noise_correlation": 0.7, "flip_rate": 0.05,
                "dropout": 0.15, "hand_occlusion": 0.25, "occlusion_persistence": 0.6}
    return MarkerNoise(**{**defaults, **settings})


def _pose(translation, rotation=(0.0, 0.0, 0.0)):
    return se3_exp([*rotation, 0.0, 0.0, 0.0]) @ np.block([[np.eye(3), np.asarray(translation, float)[:, None]],
                                                           [np.zeros((1, 3)), np.ones((1, 1))]])


def test_a_group_moves_rigidly_its_pivot_on_a_straight_line_at_bounded_speed():
    initial = np.stack([_pose([0.0, 0.0, 0.0]), _pose([0.3, 0.0, 0.0]), _pose([2.0, 0.0, 0.0])])
    chore = Choreography(initial)
    transform = _pose([0.5, 0.8, 0.1], rotation=(0.0, 0.0, 2.5))
    seconds = chore.travel_time((0, 1), transform, max_speed=0.6, minimum=1.0)
    chore.move((0, 1), 1.0, 1.0 + seconds, transform)
    times = np.linspace(0.0, 2.0 + seconds, 400)
    poses = chore.poses(times)
    relative = invert(poses[:, 0]) @ poses[:, 1]
    np.testing.assert_allclose(relative, np.broadcast_to(invert(initial[0]) @ initial[1], relative.shape), atol=1e-12)
    np.testing.assert_allclose(poses[:, 2], np.broadcast_to(initial[2], poses[:, 2].shape))  # not in the group
    pivot = (poses[:, 0, :3, 3] + poses[:, 1, :3, 3]) / 2
    direction = pivot[-1] - pivot[0]
    off_line = np.cross(pivot - pivot[0], direction / np.linalg.norm(direction))
    assert np.abs(off_line).max() < 1e-9
    speed = np.linalg.norm(np.diff(poses[:, :2, :3, 3], axis=0), axis=-1) / np.diff(times)[:, None]
    assert speed.max() <= 0.6 * 1.01
    np.testing.assert_allclose(poses[-1, :2], transform @ initial[:2])
    assert min_jerk(np.array([0.0, 0.5, 1.0])).tolist() == [0.0, 0.5, 1.0]
    with pytest.raises(ValueError, match="still moving"):
        chore.move((1,), 1.5, 3.0, transform)


def test_hand_occlusion_has_its_stationary_rate_and_persistence():
    active = np.ones((20_000, 4), dtype=bool)
    active[:, 3] = False
    hidden = persistent_bernoulli(active, 0.5, 0.6, np.random.default_rng(0))
    assert hidden[:, :3].mean() == pytest.approx(0.5, abs=0.02)
    assert not hidden[:, 3].any()
    x = hidden[:, 0].astype(float) - hidden[:, 0].mean()
    assert (x[1:] * x[:-1]).mean() / x.var() == pytest.approx(0.6, abs=0.03)


def _layout(num_parts):
    boxes = np.tile([[-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]], (num_parts, 1, 1))
    return MarkerLayout(np.arange(num_parts), np.tile(np.eye(4), (num_parts, 1, 1)), np.arange(num_parts), boxes)


def test_a_box_on_the_line_of_sight_hides_a_marker_and_its_own_box_does_not():
    layout = _layout(2)
    camera = np.zeros((2, 3))
    markers = np.array([[[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]], [[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]]])
    parts = np.stack([np.stack([_pose([0.0, 0.0, 2.0]), _pose([0.0, 0.0, 1.0])]),
                      np.stack([_pose([0.0, 0.0, 2.0]), _pose([0.5, 0.0, 1.0])])])
    hidden = occluded_by_boxes(camera, markers, parts, layout)
    assert hidden.tolist() == [[True, False], [False, False]]


def _frontal_marker(distance, tilt_deg, frames):
    part = np.tile(_pose([0.0, 0.0, distance]) @ se3_exp([0.0, np.pi + np.radians(tilt_deg), 0.0, 0.0, 0.0, 0.0]),
                   (frames, 1, 1, 1))
    return part


def test_noise_along_the_ray_grows_with_the_square_of_range_and_falls_with_marker_size():
    camera, layout = MarkerCamera(), MarkerLayout(np.array([0]), np.eye(4)[None], np.array([0]), np.zeros((1, 2, 3)))
    spread = {}
    for distance, length in ((1.0, 0.08), (2.0, 0.08), (1.0, 0.16)):
        noise = _noise(marker_length_m=length, noise_correlation=0.0, flip_rate=0.0, dropout=0.0)
        part = _frontal_marker(distance, 5.0, 4000)
        seen, measured = detect_markers(part, np.tile(np.eye(4), (4000, 1, 1)), np.zeros((4000, 1), bool), layout,
                                        camera, noise, np.zeros((4000, 1), bool), np.random.default_rng(1))
        assert seen.all()
        spread[distance, length] = measured[:, 0, 2, 3].std()
    assert spread[2.0, 0.08] / spread[1.0, 0.08] == pytest.approx(4.0, rel=0.1)
    assert spread[1.0, 0.08] / spread[1.0, 0.16] == pytest.approx(2.0, rel=0.1)


def test_a_flip_is_the_planar_markers_other_solution_taken_at_the_stated_chance():
    """The sensor's flip (a turn by twice the viewing angle) is the geometry's reflected second
    solution (written independently), taken at ``flip_rate exp(-(d / sigma)^2 / 2)``."""
    camera, layout = MarkerCamera(), MarkerLayout(np.array([0]), np.eye(4)[None], np.array([0]), np.zeros((1, 2, 3)))
    noise = _noise(flip_rate=0.5, dropout=0.0, noise_correlation=0.0)
    frames, distance, view = 4000, 2.5, 40.0
    part = _frontal_marker(distance, view, frames)
    _, measured = detect_markers(part, np.tile(np.eye(4), (frames, 1, 1)), np.zeros((frames, 1), bool), layout,
                                 camera, noise, np.zeros((frames, 1), bool), np.random.default_rng(2))
    truth = part[0, 0]
    second = planar_pose_alternative(truth)
    normal = measured[:, 0, :3, 2]
    kept = np.degrees(np.arccos(np.clip(normal @ truth[:3, 2], -1, 1))) < 10.0
    flipped = np.degrees(np.arccos(np.clip(normal @ second[:3, 2], -1, 1))) < 10.0
    assert (kept ^ flipped).all()
    assert np.degrees(np.arccos(truth[:3, 2] @ second[:3, 2])) == pytest.approx(2 * view)
    cue_px = 0.08**2 * 600 * np.sin(np.radians(view)) / distance**2
    expected = 0.5 * np.exp(-0.5 * (cue_px / 0.3) ** 2)
    assert flip_chance(np.array(distance), np.radians(view), camera, noise) == pytest.approx(expected)
    assert flipped.mean() == pytest.approx(expected, abs=4 * np.sqrt(expected / frames))
    rotation_gap = np.swapaxes(measured[flipped, 0, :3, :3], 1, 2) @ second[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(rotation_gap, axis1=1, axis2=2) - 1) / 2, -1, 1))).max() < 10.0


def test_small_distant_markers_flip_most():
    camera, noise = MarkerCamera(), _noise(flip_rate=0.5)
    chance = {(r, length): flip_chance(np.array(r), np.radians(40.0), camera, _noise(flip_rate=0.5, marker_length_m=length))
              for r in (1.0, 2.5) for length in (0.05, 0.08)}
    assert chance[1.0, 0.08] < chance[2.5, 0.08] < 0.5
    assert chance[2.5, 0.08] < chance[2.5, 0.05]
    assert flip_chance(np.array(1.0), 0.0, camera, noise) == 0.5  # no perspective cue at all
