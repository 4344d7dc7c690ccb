"""ArUco markers rendered at known poses, detected, and turned into part poses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from factorasm.data.sensing.markers import detect_bundle_poses, detect_marker_poses, render_markers
from factorasm.errors import PoseInputError
from factorasm.geometry.fusion import fuse_pose_estimates
from factorasm.geometry.lie import se3_log
from factorasm.geometry.se3 import invert

CAMERA = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]])
SIZE = (480, 640)


def looking_at_origin(eye):
    """T_world_camera of a camera at ``eye`` looking at the origin (OpenCV axes)."""
    z = -np.asarray(eye, float) / np.linalg.norm(eye)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = eye
    return pose


def random_pose(rng, tilt_deg, spread_m):
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [*rng.uniform(-tilt_deg, tilt_deg, 2), rng.uniform(0, 360)], degrees=True).as_matrix()
    pose[:3, 3] = rng.uniform(-spread_m, spread_m, 3)
    return pose


def errors(truth, estimate):
    return np.degrees(np.linalg.norm(se3_log(invert(truth) @ estimate)[:3])), np.linalg.norm(estimate[:3, 3] - truth[:3, 3])


def test_single_markers_are_found_and_posed_within_a_degree_and_a_centimetre_typically():
    rng = np.random.default_rng(0)
    found, measured = 0, []
    for _ in range(8):
        poses = {}
        for marker, (x, y) in enumerate([(-0.2, -0.12), (0.2, -0.12), (-0.2, 0.12), (0.2, 0.12)]):
            pose = random_pose(rng, 35, 0.0) @ np.diag([1.0, -1.0, -1.0, 1.0])  # printed face towards the camera
            pose[:3, 3] = [x, y, rng.uniform(0.8, 1.2)]
            poses[marker] = pose
        estimates = detect_marker_poses(render_markers(poses, CAMERA, SIZE, 0.08), CAMERA, None, 0.08)
        found += len(estimates)
        measured += [errors(poses[m], estimate) for m, estimate in estimates.items()]
    measured = np.array(measured)
    assert found == 32
    assert np.median(measured[:, 0]) < 1.5 and np.median(measured[:, 1]) < 0.01
    assert measured[:, 0].max() < 6.0 and measured[:, 1].max() < 0.03


def test_a_marker_bundle_in_two_cameras_gives_the_part_pose_within_two_degrees_and_a_centimetre():
    rng = np.random.default_rng(1)
    bundle = {7: np.eye(4), 8: np.eye(4), 9: np.eye(4)}
    for marker, x in zip(bundle, (-0.1, 0.0, 0.1)):
        bundle[marker][0, 3] = x  # three markers along a 30 cm board, facing up
    cameras = [looking_at_origin([-0.3, 0.0, 1.0]), looking_at_origin([0.3, 0.0, 1.0])]
    for _ in range(10):
        part = random_pose(rng, 30, 0.1)
        estimates = []
        for world_camera in cameras:
            frame = render_markers({m: invert(world_camera) @ part @ t for m, t in bundle.items()}, CAMERA, SIZE, 0.07)
            seen = detect_bundle_poses(frame, CAMERA, None, 0.07, {"board": bundle})
            assert seen["board"].markers == (7, 8, 9)
            estimates.append(world_camera @ seen["board"].pose)
        fused = fuse_pose_estimates(np.array(estimates)[None], np.ones((1, 2), bool)).poses[0]
        rotation_deg, translation_m = errors(part, fused)
        assert rotation_deg < 2.0 and translation_m < 0.01


def test_unseen_markers_and_bad_dictionaries():
    blank = np.full(SIZE, 200, np.uint8)
    assert detect_marker_poses(blank, CAMERA, None, 0.08) == {}
    assert detect_bundle_poses(blank, CAMERA, None, 0.08, {"board": {1: np.eye(4)}}) == {}
    behind = np.eye(4)
    behind[2, 3] = -1.0
    assert (render_markers({3: behind}, CAMERA, SIZE, 0.08) == 200).all()
    with pytest.raises(PoseInputError, match="unknown marker dictionary 'DICT_9X9'; choose one of DICT_4X4_50"):
        detect_marker_poses(blank, CAMERA, None, 0.08, dictionary="DICT_9X9")
