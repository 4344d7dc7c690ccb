"""Batched SE(3) maps against GTSAM, and rotation averaging against brute force."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import minimize

from factorasm.geometry.se3 import invert
from factorasm.geometry.lie import (
    adjoint,
    chordal_mean,
    closest_rotation,
    left_jacobian_inverse_adjoint,
    se3_exp,
    se3_log,
    so3_exp,
)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.0099, 0.0101, 0.5, 2.0, 3.1, np.pi - 0.011, np.pi - 1e-6])
def test_exp_and_log_equal_gtsam_pose3(angle):
    rng = np.random.default_rng(int(angle * 1000))
    xi = rng.normal(size=(30, 6))
    norms = np.linalg.norm(xi[:, :3], axis=1, keepdims=True)
    xi[:, :3] *= angle / norms
    poses = se3_exp(xi)
    expected = np.array([gtsam.Pose3.Expmap(x).matrix() for x in xi])
    np.testing.assert_allclose(poses, expected, atol=1e-13)
    logs = np.array([gtsam.Pose3.Logmap(gtsam.Pose3(p)) for p in poses])
    np.testing.assert_allclose(se3_log(poses), logs, atol=1e-10)


def test_adjoint_moves_a_right_perturbation_to_the_left():
    rng = np.random.default_rng(0)
    pose, xi = se3_exp(rng.normal(size=6)), rng.normal(size=6) * 0.3
    np.testing.assert_allclose(pose @ se3_exp(xi), se3_exp(adjoint(pose) @ xi) @ pose, atol=1e-12)
    np.testing.assert_allclose(invert(pose) @ pose, np.eye(4), atol=1e-12)


def test_left_jacobian_inverse_linearises_the_composition():
    rng = np.random.default_rng(1)
    xi, pose = rng.normal(size=6) * 0.1, se3_exp(rng.normal(size=6))
    a = rng.normal(size=6) * 1e-6
    expected = se3_log(se3_exp(adjoint(pose) @ a) @ se3_exp(xi)) - xi
    np.testing.assert_allclose(left_jacobian_inverse_adjoint(xi, pose) @ a, expected, rtol=1e-6, atol=1e-13)


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 2.0))
def test_closest_rotation_and_chordal_mean_minimise_the_chordal_distance(seed, spread):
    rng = np.random.default_rng(seed)
    rotations = so3_exp(rng.normal(size=(5, 3)) * spread)
    weights = rng.uniform(0.1, 1.0, size=5)
    mean = chordal_mean(rotations, weights)
    np.testing.assert_allclose(mean.T @ mean, np.eye(3), atol=1e-12)
    assert np.linalg.det(mean) == pytest.approx(1.0)

    def cost(w):
        r = so3_exp(w) @ mean
        return float((weights[:, None, None] * (r - rotations) ** 2).sum())

    best = minimize(cost, np.zeros(3), method="BFGS")
    assert cost(np.zeros(3)) <= best.fun + 1e-9
    reflection = np.diag([1.0, 1.0, -1.0])
    fixed = closest_rotation(reflection)
    assert np.linalg.det(fixed) == pytest.approx(1.0)


def _svd_closest_rotation(matrix):
    u, _, vt = np.linalg.svd(matrix)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


@pytest.mark.parametrize("kind", ["gaussian", "near_rotation", "half_turn", "reflection", "rank_two", "rank_one", "zero"])
def test_the_quaternion_closest_rotation_maximises_the_trace_like_the_svd(kind):
    rng = np.random.default_rng(7)
    count = 500
    rotations = so3_exp(rng.normal(size=(count, 3)))
    matrices = {
        "gaussian": rng.normal(size=(count, 3, 3)),
        "near_rotation": rotations + 1e-3 * rng.normal(size=(count, 3, 3)),
        "half_turn": so3_exp(np.pi * np.array([1.0, 2.0, 2.0]) / 3.0) + 1e-9 * rng.normal(size=(count, 3, 3)),
        "reflection": rotations @ np.diag([3.0, 2.0, -1.0]) * rng.uniform(0.1, 3.0, size=(count, 1, 1)),
        "rank_two": rng.normal(size=(count, 3, 2)) @ rng.normal(size=(count, 2, 3)),
        "rank_one": rng.normal(size=(count, 3, 1)) @ rng.normal(size=(count, 1, 3)),
        "zero": np.zeros((count, 3, 3)),
    }[kind]
    ours = closest_rotation(matrices.reshape(20, 25, 3, 3)).reshape(count, 3, 3)
    np.testing.assert_allclose(np.swapaxes(ours, 1, 2) @ ours, np.broadcast_to(np.eye(3), ours.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(ours), 1.0, atol=1e-12)
    reference = np.stack([_svd_closest_rotation(m) for m in matrices])
    objective = np.einsum("bij,bij->b", ours, matrices)
    best = np.einsum("bij,bij->b", reference, matrices)
    scale = np.maximum(1.0, np.linalg.norm(matrices, axis=(1, 2)))
    assert np.all(objective >= best - 1e-12 * scale)
    if kind in ("gaussian", "near_rotation", "half_turn", "reflection"):  # unique maximiser
        np.testing.assert_allclose(ours, reference, atol=1e-8)
