"""SE(3) helpers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from factorasm.geometry import frame_from_axes, invert, is_rigid, make_pose, pose_difference, rotation_about

finite = st.floats(-10, 10, allow_nan=False)
vectors = st.tuples(finite, finite, finite).filter(lambda v: np.linalg.norm(v) > 1e-3)


@given(axis=vectors, angle=st.floats(-np.pi, np.pi), t=st.tuples(finite, finite, finite))
def test_rotation_and_inverse(axis, angle, t):
    pose = make_pose(rotation_about(axis, angle), t)
    assert is_rigid(pose)
    np.testing.assert_allclose(pose @ invert(pose), np.eye(4), atol=1e-9)
    rot, trans = pose_difference(np.eye(4), pose)
    assert rot == pytest.approx(abs(angle), abs=1e-6)
    assert trans == pytest.approx(np.linalg.norm(t), abs=1e-9)


def test_one_inverse_for_one_pose_or_a_stack():
    """``invert`` is geometry's only inverse (``lie`` has none of its own): a stack of poses
    inverts entry by entry, exactly as each pose alone, and a pose times its inverse is the identity."""
    from factorasm.geometry import lie, se3

    assert not hasattr(lie, "inverse") and se3.invert is invert
    rng = np.random.default_rng(0)
    poses = lie.se3_exp(rng.normal(size=(3, 5, 6)) * [1, 1, 1, 4, 4, 4])
    stacked = invert(poses)
    assert stacked.shape == (3, 5, 4, 4)
    np.testing.assert_array_equal(stacked[1, 2], invert(poses[1, 2]))
    np.testing.assert_allclose(poses @ stacked, np.broadcast_to(np.eye(4), poses.shape), atol=1e-12)
    rotation, translation = poses[0, 0, :3, :3], poses[0, 0, :3, 3]
    np.testing.assert_allclose(stacked[0, 0], make_pose(rotation.T, -rotation.T @ translation), rtol=0, atol=1e-15)


def test_frame_from_axes_orthonormalises_and_refuses_parallel_axes():
    frame = frame_from_axes([1, 2, 3], [0, 0, 2], [1, 1, 0])
    assert is_rigid(frame)
    np.testing.assert_allclose(frame[:3, 2], [0, 0, 1])
    np.testing.assert_allclose(frame[:3, 0], [1 / np.sqrt(2), 1 / np.sqrt(2), 0])
    with pytest.raises(ValueError, match="parallel"):
        frame_from_axes([0, 0, 0], [0, 0, 1], [0, 0, 5])
    with pytest.raises(ValueError, match="non-zero"):
        frame_from_axes([0, 0, 0], [0, 0, 0], [1, 0, 0])


def test_is_rigid_rejects_reflections_and_nan():
    assert not is_rigid(np.diag([1.0, 1.0, -1.0, 1.0]))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    assert not is_rigid(bad)
