"""A planar marker's two pose solutions, and choosing the ones that agree (geometry/ambiguity.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from factorasm.data.format.dataset import load_dataset
from factorasm.twins.chair.twin import simulate_ikea_chair
from factorasm.twins.chair.config import TwinConfig
from factorasm.errors import PoseInputError
from factorasm.geometry.ambiguity import planar_pose_alternative, pose_distance, resolve_flips
from factorasm.geometry.lie import se3_exp
from factorasm.geometry.se3 import invert


def test_the_second_solution_mirrors_the_normal_about_the_line_of_sight_and_is_an_involution():
    rng = np.random.default_rng(0)
    poses = se3_exp(rng.normal(size=(50, 6)) * [0.5, 0.5, 0.5, 0.3, 0.3, 0.0]) @ se3_exp([0, 0, 0, 0, 0, 2.0])
    second = planar_pose_alternative(poses)
    np.testing.assert_allclose(second[:, :3, 3], poses[:, :3, 3])
    np.testing.assert_allclose(np.swapaxes(second[:, :3, :3], 1, 2) @ second[:, :3, :3], np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(second[:, :3, :3]), 1.0)
    sight = poses[:, :3, 3] / np.linalg.norm(poses[:, :3, 3], axis=1, keepdims=True)
    normal = poses[:, :3, 2]
    mirrored = 2 * (normal * sight).sum(axis=1, keepdims=True) * sight - normal
    np.testing.assert_allclose(second[:, :3, 2], mirrored, atol=1e-12)
    np.testing.assert_allclose(planar_pose_alternative(second), poses, atol=1e-12)
    with pytest.raises(PoseInputError, match="camera centre"):
        planar_pose_alternative(np.eye(4))


def _part_seen_by_markers(part_pose: np.ndarray, faces: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(K, 4, 4) part estimates and their alternatives from markers at ``faces`` (T_part_marker),
    seen by a camera at the origin."""
    estimates, alternatives = [], []
    for face in faces:
        camera_marker = part_pose @ face
        estimates.append(camera_marker @ invert(face))
        alternatives.append(planar_pose_alternative(camera_marker) @ invert(face))
    return np.array(estimates), np.array(alternatives)


FACES = [se3_exp([0, 0, 0, 0, 0, 0.1]), se3_exp([np.pi / 2, 0, 0, 0, 0.1, 0]), se3_exp([0, -np.pi / 2, 0, 0.1, 0, 0])]
PART = se3_exp([2.4, 0.3, 0.2, 0.1, -0.2, 1.8])


def test_a_flipped_marker_is_found_by_the_markers_that_agree():
    estimates, alternatives = _part_seen_by_markers(PART, FACES)
    assert pose_distance(estimates[0], alternatives[0]) > 0.5  # the flip matters here
    measured, other = estimates.copy(), alternatives.copy()
    measured[1], other[1] = alternatives[1], estimates[1]  # marker 1 came out flipped
    flipped = resolve_flips(measured[None], other[None], np.ones((1, 3), bool), np.array([[0, 1, 2]]))
    assert flipped.tolist() == [[False, True, False]]
    clean = resolve_flips(estimates[None], alternatives[None], np.ones((1, 3), bool), np.array([[0, 1, 2]]))
    assert not clean.any()


def test_two_cameras_on_one_marker_do_not_vouch_for_its_flip_but_the_previous_frame_does():
    """Frame 0: three markers agree. Frame 1: only marker 2, seen by two cameras, both flipped
    (their flips agree with each other): the previous frame decides. Without frame 0 the
    detector's answer stands."""
    estimates, alternatives = _part_seen_by_markers(PART, FACES)
    moved = se3_exp([0.0, 0.0, 0.05, 0.02, 0.0, 0.0]) @ PART
    later, later_other = _part_seen_by_markers(moved, FACES[2:])
    first = np.stack([estimates, np.stack([later_other[0], later_other[0], later_other[0]])])
    second = np.stack([alternatives, np.stack([later[0], later[0], later[0]])])
    valid = np.array([[True, True, True], [True, True, False]])
    markers = np.array([[0, 1, 2], [2, 2, -1]])
    assert resolve_flips(first, second, valid, markers).tolist() == [[False, False, False], [True, True, False]]
    assert not resolve_flips(first[1:], second[1:], valid[1:], markers[1:]).any()


def test_resolve_flips_names_the_shapes_it_needs():
    with pytest.raises(PoseInputError, match=r"\(T, K, 4, 4\)"):
        resolve_flips(np.zeros((2, 3, 4, 4)), np.zeros((2, 3, 4, 4)), np.ones((2, 3), bool), np.zeros((2, 2)))


def test_the_twins_flips_are_undone_by_the_fusion(tmp_path):
    """Fused part poses of a twin whose markers flip (the default) against the same twin without
    flips (same seed, same detections): resolving the flips removes most of the disagreement,
    and changes nothing where nothing flipped."""
    config = TwinConfig(participants=2)
    flipping = load_dataset(simulate_ikea_chair(tmp_path / "flips", seed=7, config=config))
    clean = load_dataset(simulate_ikea_chair(tmp_path / "clean", seed=7, config=replace(config, flip_rate=0.0)))
    off = {"raw": 0, "resolved": 0, "clean": 0}
    frames = 0
    for noisy, exact in zip(flipping.videos, clean.videos):
        _, truth = clean.part_observations(exact, resolve_marker_flips=False)
        _, raw = flipping.part_observations(noisy, resolve_marker_flips=False)
        _, resolved = flipping.part_observations(noisy)
        _, untouched = clean.part_observations(exact)
        both = truth.observed & resolved.observed
        frames += both.sum()
        for key, fused in (("raw", raw), ("resolved", resolved), ("clean", untouched)):
            off[key] += (np.linalg.norm(fused.poses[..., :3, 3] - truth.poses[..., :3, 3], axis=-1)[both] > 0.05).sum()
    assert off["clean"] == 0
    assert off["raw"] > 0.004 * frames
    assert off["resolved"] < 0.5 * off["raw"]
