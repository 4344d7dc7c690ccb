"""Batched SO(3) and SE(3) maps in GTSAM's convention, for arrays of any leading shape.

Tangent vectors of SE(3) are ``xi = [omega, v]`` (rotation first, as GTSAM's ``Pose3``), with
``Exp(xi) = [Exp(omega), J(omega) v; 0 1]`` and ``J`` the left Jacobian of SO(3), so that
``se3_log(T)`` equals ``gtsam.Pose3.Logmap`` and ``se3_exp`` equals ``gtsam.Pose3.Expmap``
(Barfoot, "State Estimation for Robotics", 2017, Sec. 7.1). The adjoint maps a perturbation on
the right of ``T`` to one on the left: ``T Exp(xi) = Exp(Ad_T xi) T``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]
_SERIES_BELOW = 1e-2


def skew(w: ArrayLike) -> Array:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors."""
    w = np.asarray(w, dtype=np.float64)
    zero = np.zeros(w.shape[:-1])
    return np.stack([
        np.stack([zero, -w[..., 2], w[..., 1]], axis=-1),
        np.stack([w[..., 2], zero, -w[..., 0]], axis=-1),
        np.stack([-w[..., 1], w[..., 0], zero], axis=-1),
    ], axis=-2)


def so3_exp(w: ArrayLike) -> Array:
    """(..., 3, 3) rotations of (..., 3) rotation vectors (Rodrigues:
    ``R = cos t I + (sin t / t) W + ((1 - cos t) / t^2) w w^T``)."""
    w = np.asarray(w, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)
    a, _ = _left_jacobian_coefficients(theta)
    small = theta < _SERIES_BELOW
    safe = np.where(small, 1.0, theta)
    sinc = np.where(small, 1.0 - theta**2 / 6.0 + theta**4 / 120.0, np.sin(safe) / safe)
    cos = np.cos(theta)
    rotation = a[..., None, None] * w[..., :, None] * w[..., None, :] + sinc[..., None, None] * skew(w)
    rotation[..., [0, 1, 2], [0, 1, 2]] += cos[..., None]
    return rotation


def so3_log(rotation: ArrayLike) -> Array:
    """(..., 3) rotation vectors (angle in [0, pi]) of (..., 3, 3) rotations:
    ``w = t / (2 sin t) vee(R - R^T)``, and scipy's quaternion route within 0.01 of pi."""
    r = np.asarray(rotation, dtype=np.float64)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], axis=-1)
    small = theta < _SERIES_BELOW
    near_pi = theta > np.pi - _SERIES_BELOW
    safe = np.where(small | near_pi, 1.0, theta)
    scale = np.where(small, 0.5 + theta**2 / 12.0 + 7.0 * theta**4 / 720.0, safe / (2.0 * np.sin(safe)))
    w = scale[..., None] * vee
    if near_pi.any():
        w[near_pi] = Rotation.from_matrix(r[near_pi]).as_rotvec()
    return w


def _left_jacobian_coefficients(theta: Array) -> tuple[Array, Array]:
    """``a = (1 - cos t) / t^2 = 2 sin^2(t/2) / t^2`` and ``b = (t - sin t) / t^3`` (series
    below t = 0.01, where the closed forms lose digits)."""
    small = theta < _SERIES_BELOW
    safe = np.where(small, 1.0, theta)
    t2 = theta**2
    a = np.where(small, 0.5 - t2 / 24.0 + t2**2 / 720.0, 2.0 * np.sin(safe / 2.0) ** 2 / safe**2)
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2**2 / 5040.0, (safe - np.sin(safe)) / safe**3)
    return a, b


def _inverse_jacobian_coefficient(theta: Array) -> Array:
    """``c = (1 - (t/2) cot(t/2)) / t^2`` of ``J^-1 = I - W/2 + c W^2`` (series below 0.01)."""
    small = theta < _SERIES_BELOW
    safe = np.where(small, 1.0, theta)
    t2 = theta**2
    return np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0,
                    (1.0 - (safe / 2.0) / np.tan(safe / 2.0)) / safe**2)


def se3_exp(xi: ArrayLike) -> Array:
    """(..., 4, 4) poses of (..., 6) tangent vectors ``[omega, v]`` (``gtsam.Pose3.Expmap``):
    translation ``J v = v + a w x v + b w x (w x v)``."""
    xi = np.asarray(xi, dtype=np.float64)
    omega, v = xi[..., :3], xi[..., 3:]
    a, b = _left_jacobian_coefficients(np.linalg.norm(omega, axis=-1))
    cross = np.cross(omega, v)
    pose = np.zeros((*xi.shape[:-1], 4, 4))
    pose[..., :3, :3] = so3_exp(omega)
    pose[..., :3, 3] = v + a[..., None] * cross + b[..., None] * np.cross(omega, cross)
    pose[..., 3, 3] = 1.0
    return pose


def se3_log(pose: ArrayLike) -> Array:
    """(..., 6) tangent vectors ``[omega, v]`` of (..., 4, 4) poses (``gtsam.Pose3.Logmap``):
    ``v = J^-1 t = t - 1/2 w x t + c w x (w x t)``."""
    pose = np.asarray(pose, dtype=np.float64)
    omega = so3_log(pose[..., :3, :3])
    c = _inverse_jacobian_coefficient(np.linalg.norm(omega, axis=-1))
    t = pose[..., :3, 3]
    cross = np.cross(omega, t)
    v = t - 0.5 * cross + c[..., None] * np.cross(omega, cross)
    return np.concatenate([omega, v], axis=-1)


def inverse(pose: ArrayLike) -> Array:
    """(..., 4, 4) inverses of rigid transforms."""
    pose = np.asarray(pose, dtype=np.float64)
    out = np.zeros_like(pose)
    rotation_t = np.swapaxes(pose[..., :3, :3], -1, -2)
    out[..., :3, :3] = rotation_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rotation_t, pose[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def adjoint(pose: ArrayLike) -> Array:
    """(..., 6, 6) ``Ad_T = [[R, 0], [t^ R, R]]`` in the ``[omega, v]`` order."""
    pose = np.asarray(pose, dtype=np.float64)
    rotation, translation = pose[..., :3, :3], pose[..., :3, 3]
    out = np.zeros((*pose.shape[:-2], 6, 6))
    out[..., :3, :3] = rotation
    out[..., 3:, 3:] = rotation
    out[..., 3:, :3] = skew(translation) @ rotation
    return out


def ad(xi: ArrayLike) -> Array:
    """(..., 6, 6) ``ad_xi = [[omega^, 0], [v^, omega^]]`` (the Lie bracket as a matrix)."""
    xi = np.asarray(xi, dtype=np.float64)
    w, v = skew(xi[..., :3]), skew(xi[..., 3:])
    out = np.zeros((*xi.shape[:-1], 6, 6))
    out[..., :3, :3] = w
    out[..., 3:, 3:] = w
    out[..., 3:, :3] = v
    return out


def left_jacobian_inverse_adjoint(xi: ArrayLike, pose: ArrayLike) -> Array:
    """(..., 6, 6) ``J_l^-1(xi) Ad(pose)`` with ``J_l^-1(xi) = sum_n B_n / n! ad_xi^n`` (Barfoot
    2017, eq. 7.95) to the ``ad^2`` term: ``Log(Exp(a) Exp(xi)) = xi + J_l^-1(xi) a + O(a^2)``.
    The next term is ``ad^4 / 720``, within ``|xi|^4 / 720`` (1.4e-7 at |xi| = 0.1).

    Formed from 3x3 blocks: with ``W = omega^``, ``V = v^``, ``Ad = [[R, 0], [P, R]]``,
    ``J = I - W/2 + W^2/12`` and ``Q = -V/2 + (V W + W V)/12``, the product is
    ``[[J R, 0], [J P + Q R, J R]]``.
    """
    xi = np.asarray(xi, dtype=np.float64)
    pose = np.asarray(pose, dtype=np.float64)
    omega, v = xi[..., :3], xi[..., 3:]
    # W^2 = w w^T - |w|^2 I and V W + W V = w v^T + v w^T - 2 (w . v) I (a^ b^ = b a^T - (a . b) I).
    so3 = (omega[..., :, None] * omega[..., None, :]) / 12.0 - 0.5 * skew(omega)
    so3[..., range(3), range(3)] += 1.0 - (omega**2).sum(axis=-1)[..., None] / 12.0
    mixed = (omega[..., :, None] * v[..., None, :] + v[..., :, None] * omega[..., None, :]) / 12.0 - 0.5 * skew(v)
    mixed[..., range(3), range(3)] -= (omega * v).sum(axis=-1)[..., None] / 6.0
    rotation = pose[..., :3, :3]
    lower = skew(pose[..., :3, 3]) @ rotation
    out = np.zeros((*np.broadcast_shapes(xi.shape[:-1], pose.shape[:-2]), 6, 6))
    out[..., :3, :3] = so3 @ rotation
    out[..., 3:, 3:] = out[..., :3, :3]
    out[..., 3:, :3] = so3 @ lower + mixed @ rotation
    return out


def closest_rotation(matrix: ArrayLike) -> Array:
    """(..., 3, 3): the rotation nearest each (..., 3, 3) matrix in Frobenius norm,
    ``U diag(1, 1, det(U V^T)) V^T`` from its SVD (orthogonal Procrustes)."""
    u, _, vt = np.linalg.svd(np.asarray(matrix, dtype=np.float64))
    sign = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= np.where(sign == 0, 1.0, sign)[..., None]
    return u @ vt


def chordal_mean(rotations: ArrayLike, weights: ArrayLike) -> Array:
    """(..., 3, 3) weighted L2 chordal mean of (..., K, 3, 3) rotations with (..., K) weights
    >= 0: ``argmin_R sum_k w_k ||R - R_k||_F^2 = closest_rotation(sum_k w_k R_k)`` (Hartley,
    Trumpf, Dai & Li, "Rotation averaging", IJCV 2013, Sec. 5.3)."""
    r = np.asarray(rotations, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    return closest_rotation(np.einsum("...k,...kij->...ij", w, r))
