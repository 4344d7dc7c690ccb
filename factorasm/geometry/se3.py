"""Rigid transforms as 4x4 homogeneous float64 matrices.

Convention (see DESIGN.md): ``T_a_b`` maps coordinates in frame ``b`` to frame ``a``, so
``T_a_c = T_a_b @ T_b_c``; a part pose is ``T_world_part``. Units are metres and radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Pose = NDArray[np.float64]
"""A (4, 4) float64 homogeneous rigid transform."""


def make_pose(rotation: ArrayLike | None = None, translation: ArrayLike | None = None) -> Pose:
    """Assemble a (4, 4) pose from a (3, 3) rotation and a (3,) translation (defaults: identity)."""
    pose = np.eye(4)
    if rotation is not None:
        pose[:3, :3] = np.asarray(rotation, dtype=np.float64)
    if translation is not None:
        pose[:3, 3] = np.asarray(translation, dtype=np.float64)
    return pose


def invert(pose: ArrayLike) -> NDArray[np.float64]:
    """(..., 4, 4) inverses of (..., 4, 4) rigid transforms: ``[R t; 0 1]^-1 = [R^T  -R^T t; 0 1]``
    (one pose or any stack of them)."""
    pose = np.asarray(pose, dtype=np.float64)
    out = np.zeros_like(pose)
    rotation_t = np.swapaxes(pose[..., :3, :3], -1, -2)
    out[..., :3, :3] = rotation_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rotation_t, pose[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def rotation_about(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """(3, 3) rotation by ``angle`` radians about the unit vector ``axis`` (Rodrigues' formula)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * skew + (1.0 - np.cos(angle)) * (skew @ skew)


def rot_z(angle: float) -> Pose:
    """(4, 4) pure rotation by ``angle`` radians about the z axis."""
    return make_pose(rotation_about((0.0, 0.0, 1.0), angle))


def rot_x(angle: float) -> Pose:
    """(4, 4) pure rotation by ``angle`` radians about the x axis."""
    return make_pose(rotation_about((1.0, 0.0, 0.0), angle))


def frame_from_axes(position: ArrayLike, z_axis: ArrayLike, x_axis: ArrayLike) -> Pose:
    """Pose of a frame with origin ``position``, z along ``z_axis`` and x along ``x_axis``.

    ``x_axis`` is made orthogonal to ``z_axis`` (Gram-Schmidt); y = z x x completes a
    right-handed frame. Raises ``ValueError`` if either axis is zero or they are parallel.
    """
    z = np.asarray(z_axis, dtype=np.float64)
    x = np.asarray(x_axis, dtype=np.float64)
    z_norm = np.linalg.norm(z)
    if z_norm == 0.0:
        raise ValueError("z_axis must be non-zero")
    z = z / z_norm
    x = x - (x @ z) * z
    x_norm = np.linalg.norm(x)
    if x_norm < 1e-9:
        raise ValueError("x_axis must not be parallel to z_axis")
    x = x / x_norm
    return make_pose(np.column_stack([x, np.cross(z, x), z]), position)


def is_rigid(pose: NDArray[np.float64], atol: float = 1e-9) -> bool:
    """Whether ``pose`` is a finite (4, 4) matrix with an orthonormal, det +1 rotation block."""
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        return False
    rotation = pose[:3, :3]
    return bool(
        np.allclose(rotation.T @ rotation, np.eye(3), atol=atol)
        and abs(np.linalg.det(rotation) - 1.0) < atol
        and np.allclose(pose[3], (0.0, 0.0, 0.0, 1.0), atol=atol)
    )


def pose_difference(a: Pose, b: Pose) -> tuple[float, float]:
    """(rotation angle in radians, translation distance in metres) of ``a^-1 b``."""
    delta = invert(a) @ b
    cos_angle = np.clip((np.trace(delta[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.arccos(cos_angle)), float(np.linalg.norm(delta[:3, 3]))


def poses_close(a: Pose, b: Pose, rot_tol: float = 1e-6, trans_tol: float = 1e-6) -> bool:
    """Whether two poses agree within ``rot_tol`` radians and ``trans_tol`` metres."""
    angle, distance = pose_difference(a, b)
    return angle <= rot_tol and distance <= trans_tol
