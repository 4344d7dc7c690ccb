"""Fusing marker pose estimates into part poses."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.errors import PoseInputError
from factorasm.geometry.fusion import fuse_pose_estimates, part_poses_from_markers
from factorasm.geometry.lie import se3_exp, se3_log
from factorasm.geometry.se3 import invert


def test_agreeing_estimates_fuse_to_their_pose_and_missing_ones_are_ignored():
    rng = np.random.default_rng(0)
    truth = se3_exp(rng.normal(size=6))
    estimates = np.stack([truth, truth, np.full((4, 4), np.nan)])[None]
    fused = fuse_pose_estimates(estimates, [[True, True, False]])
    np.testing.assert_allclose(fused.poses[0], truth, atol=1e-12)
    assert fused.observed.tolist() == [True] and fused.count.tolist() == [2]
    nothing = fuse_pose_estimates(estimates, [[False, False, False]])
    assert not nothing.observed[0] and np.isnan(nothing.covariance[0]).all()


def test_weighted_means_and_the_covariance_of_the_mean():
    rng = np.random.default_rng(1)
    truth = se3_exp(rng.normal(size=6))
    noise = rng.normal(size=(4000, 6)) * np.array([0.02] * 3 + [0.005] * 3)
    estimates = (truth @ se3_exp(noise))[None]
    fused = fuse_pose_estimates(estimates, np.ones((1, 4000), bool))
    error = se3_log(invert(truth) @ fused.poses[0])
    assert np.abs(error).max() < 4 * 0.02 / np.sqrt(4000)
    expected = np.diag([0.02**2] * 3 + [0.005**2] * 3) / 4000
    np.testing.assert_allclose(np.diag(fused.covariance[0]), np.diag(expected), rtol=0.1)
    two = np.stack([se3_exp([0, 0, 0, 0, 0, 0]), se3_exp([0, 0, 0, 1.0, 0, 0])])[None]
    weighted = fuse_pose_estimates(two, [[True, True]], weights=[3.0, 1.0])
    assert weighted.poses[0, 0, 3] == pytest.approx(0.25)


def test_marker_bundles_seen_by_two_cameras_recover_the_part_pose():
    rng = np.random.default_rng(2)
    part = se3_exp(rng.normal(size=6))
    cameras = se3_exp(rng.normal(size=(2, 6)))
    bundle = se3_exp(rng.normal(size=(3, 6)) * 0.2)  # T_part_marker
    marker_in_camera = invert(cameras)[:, None] @ part @ bundle[None]  # (C, M, 4, 4)
    valid = np.array([[True, False, True], [False, True, False]])
    fused = part_poses_from_markers(marker_in_camera[None], valid[None], bundle, cameras)
    np.testing.assert_allclose(fused.poses[0], part, atol=1e-12)
    assert fused.count[0] == 3


def test_bad_estimates_are_refused_by_name():
    with pytest.raises(PoseInputError, match=r"\(T, K, 4, 4\)"):
        fuse_pose_estimates(np.zeros((2, 4, 4)), np.ones((2, 1), bool))
    with pytest.raises(PoseInputError, match=r"estimate \[0, 1\] is marked valid but is not finite"):
        fuse_pose_estimates(np.stack([np.eye(4), np.full((4, 4), np.nan)])[None], [[True, True]])
    with pytest.raises(PoseInputError, match="weights must be finite and >= 0"):
        fuse_pose_estimates(np.eye(4)[None, None], [[True]], weights=[-1.0])
    with pytest.raises(PoseInputError, match=r"part_to_marker must be \(2, 4, 4\)"):
        part_poses_from_markers(np.tile(np.eye(4), (1, 1, 2, 1, 1)), np.ones((1, 1, 2), bool), np.eye(4)[None])


def test_a_wild_estimate_is_dropped_before_averaging():
    rng = np.random.default_rng(3)
    truth = se3_exp(rng.normal(size=6))
    estimates = np.stack([truth @ se3_exp(rng.normal(size=6) * 0.002) for _ in range(4)]
                         + [truth @ se3_exp([0.0, 2.0, 0.0, 0.3, 0.0, 0.0])])[None]
    plain = fuse_pose_estimates(estimates, np.ones((1, 5), bool))
    robust = fuse_pose_estimates(estimates, np.ones((1, 5), bool), outlier_m=0.05, outlier_deg=15.0)
    assert np.linalg.norm(plain.poses[0, :3, 3] - truth[:3, 3]) > 0.05
    assert np.linalg.norm(robust.poses[0, :3, 3] - truth[:3, 3]) < 0.005 and robust.count[0] == 4


def test_the_fused_pose_is_the_weighted_euclidean_and_chordal_mean_computed_by_hand():
    """README, "Pose fusion": position ``sum w_k t_k / sum w_k``; rotation the chordal L2 mean
    ``argmin_R sum w_k |R - R_k|_F^2``, the SVD projection ``U diag(1, 1, det UV^T) V^T`` of
    ``sum w_k R_k`` (Hartley et al. 2013, Sec. 5.3); covariance of the mean
    ``sum s_k r_k r_k^T * sum s_k^2`` with shares ``s = w / sum w`` and residuals
    ``r_k = Log(fused^-1 T_k)`` (here from GTSAM's Pose3.Logmap). Missing estimates count for
    nothing, whatever they hold."""
    import gtsam

    rng = np.random.default_rng(4)
    truth = se3_exp(rng.normal(size=(3, 6)))
    estimates = truth[:, None] @ se3_exp(rng.normal(size=(3, 5, 6)) * np.array([0.3] * 3 + [0.05] * 3))
    valid = np.array([[True] * 5, [True, False, True, True, False], [False, True, False, False, False]])
    estimates[~valid] = np.nan
    weights = rng.uniform(0.2, 2.0, size=5)
    fused = fuse_pose_estimates(estimates, valid, weights=weights)
    for t in range(3):
        w = np.where(valid[t], weights, 0.0)
        share = w / w.sum()
        present = np.nan_to_num(estimates[t])
        np.testing.assert_allclose(fused.poses[t, :3, 3], share @ present[:, :3, 3], atol=1e-12)
        u, _, vt = np.linalg.svd(np.einsum("k,kij->ij", share, present[:, :3, :3]))
        rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
        np.testing.assert_allclose(fused.poses[t, :3, :3], rotation, atol=1e-12)
        assert fused.count[t] == valid[t].sum()
        if valid[t].sum() < 2:
            assert np.isnan(fused.covariance[t]).all()
            continue
        mean = gtsam.Pose3(fused.poses[t])
        residual = np.array([gtsam.Pose3.Logmap(mean.between(gtsam.Pose3(present[k]))) if valid[t, k]
                             else np.zeros(6) for k in range(5)])
        expected = np.einsum("k,ki,kj->ij", share, residual, residual) * (share**2).sum()
        np.testing.assert_allclose(fused.covariance[t], expected, atol=1e-12)


@pytest.mark.parametrize("offset, kept", [
    ({"trans_m": 0.049}, True), ({"trans_m": 0.051}, False),
    ({"rot_deg": 14.9}, True), ({"rot_deg": 15.1}, False),
])
def test_the_datasets_outlier_rule_drops_estimates_beyond_5_cm_or_15_degrees_from_the_medoid(offset, kept):
    """README, "Part poses": ``Dataset.part_observations`` drops a detection more than 5 cm or
    15 degrees from its frame's medoid estimate: its defaults, and the rule at either side."""
    import inspect

    from factorasm.data.format.dataset import Dataset

    defaults = inspect.signature(Dataset.part_observations).parameters
    outlier_m, outlier_deg = defaults["outlier_m"].default, defaults["outlier_deg"].default
    assert (outlier_m, outlier_deg) == (0.05, 15.0)
    rng = np.random.default_rng(5)
    truth = se3_exp(rng.normal(size=6))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    step = np.concatenate([axis * np.radians(offset.get("rot_deg", 0.0)), np.zeros(3)])
    candidate = truth @ se3_exp(step)
    candidate[:3, 3] += axis * offset.get("trans_m", 0.0)
    estimates = np.stack([truth, truth, truth, candidate])[None]
    fused = fuse_pose_estimates(estimates, np.ones((1, 4), bool), outlier_m=outlier_m,
                                outlier_deg=outlier_deg)
    assert fused.count[0] == (4 if kept else 3)
