"""Fusing several pose estimates of one rigid body into one pose per frame.

Each marker on a part, seen by each camera, gives an estimate of the part's pose,
``T_world_part = T_world_camera @ T_camera_marker @ inv(T_part_marker)``. The fused pose takes
the weighted Euclidean mean of the positions and the weighted L2 chordal mean of the rotations
(Hartley, Trumpf, Dai & Li, "Rotation averaging", IJCV 2013), as the paper does for its ALVAR
marker bundles. Where two or more estimates exist, the covariance of the fused pose is the
weighted sample covariance of the estimates' tangent residuals ``Log(fused^-1 estimate)``
(GTSAM's ``[omega, v]`` order) divided by the effective number of estimates
``n_eff = (sum w)^2 / sum w^2``: the covariance of a mean.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import PoseInputError
from factorasm.geometry.lie import chordal_mean, se3_log
from factorasm.geometry.se3 import invert

Array = NDArray[np.float64]


class FusedPoses(NamedTuple):
    """One pose per frame: ``poses`` (T, 4, 4) (identity where unobserved), ``observed`` (T,),
    ``count`` (T,) estimates used, ``covariance`` (T, 6, 6) (NaN where fewer than two)."""

    poses: Array
    observed: NDArray[np.bool_]
    count: NDArray[np.intp]
    covariance: Array


def fuse_pose_estimates(estimates: ArrayLike, valid: ArrayLike, weights: ArrayLike | None = None,
                        outlier_m: float | None = None, outlier_deg: float | None = None) -> FusedPoses:
    """Fuse (T, K, 4, 4) pose estimates, of which ``valid`` (T, K) are present, with optional
    weights (T, K) or (K,) >= 0 (default 1). Invalid estimates may hold anything (NaN too).

    With ``outlier_m`` / ``outlier_deg``, an estimate farther than that (in position / in
    rotation angle) from the frame's medoid estimate (the one with the least total distance to
    the others, positions plus 1 m per radian) is dropped before averaging, so one wild
    detection does not drag the mean; a frame with two estimates that disagree keeps the
    first (the medoid of two is the first)."""
    poses = np.asarray(estimates, dtype=np.float64)
    present = np.asarray(valid, dtype=bool)
    if poses.ndim != 4 or poses.shape[2:] != (4, 4) or present.shape != poses.shape[:2]:
        raise PoseInputError(f"estimates must be (T, K, 4, 4) with valid (T, K); got {poses.shape} and {present.shape}")
    w = np.ones(present.shape) if weights is None else np.broadcast_to(np.asarray(weights, dtype=np.float64), present.shape)
    if not np.isfinite(w).all() or (w < 0).any():
        raise PoseInputError("weights must be finite and >= 0")
    w = np.where(present, w, 0.0)
    bad = present & ~np.isfinite(poses).all(axis=(2, 3))
    if bad.any():
        t, k = np.argwhere(bad)[0]
        raise PoseInputError(f"estimate [{t}, {k}] is marked valid but is not finite")
    clean = np.where(present[..., None, None], poses, np.eye(4))
    if outlier_m is not None or outlier_deg is not None:
        w = np.where(_far_from_medoid(clean, w > 0, outlier_m, outlier_deg), 0.0, w)
    total = w.sum(axis=1)
    observed = total > 0
    share = np.where(observed[:, None], w / np.where(observed, total, 1.0)[:, None], 0.0)
    fused = np.tile(np.eye(4), (poses.shape[0], 1, 1))
    fused[:, :3, 3] = np.einsum("tk,tki->ti", share, clean[:, :, :3, 3])
    fused[observed, :3, :3] = chordal_mean(clean[observed, :, :3, :3], share[observed])
    count = (w > 0).sum(axis=1)
    covariance = np.full((poses.shape[0], 6, 6), np.nan)
    several = count >= 2
    if several.any():
        residual = se3_log(invert(fused[several])[:, None] @ clean[several])  # (T', K, 6)
        s = share[several]
        spread = np.einsum("tk,tki,tkj->tij", s, residual, residual)
        effective = 1.0 / (s**2).sum(axis=1)
        covariance[several] = spread / effective[:, None, None]
    return FusedPoses(fused, observed, count, covariance)


def _far_from_medoid(poses: Array, present: NDArray[np.bool_], outlier_m: float | None,
                     outlier_deg: float | None) -> NDArray[np.bool_]:
    """(T, K): estimates beyond the thresholds from their frame's medoid estimate."""
    gap_m = np.linalg.norm(poses[:, :, None, :3, 3] - poses[:, None, :, :3, 3], axis=-1)  # (T, K, K)
    cosine = (np.einsum("tkij,tlij->tkl", poses[..., :3, :3], poses[..., :3, :3]) - 1.0) / 2.0
    gap_rad = np.arccos(np.clip(cosine, -1.0, 1.0))
    pair = present[:, :, None] & present[:, None, :]
    cost = np.where(pair, gap_m + gap_rad, 0.0).sum(axis=2)
    medoid = np.argmin(np.where(present, cost, np.inf), axis=1)
    frames = np.arange(poses.shape[0])
    far = np.zeros(present.shape, dtype=bool)
    if outlier_m is not None:
        far |= gap_m[frames, medoid] > outlier_m
    if outlier_deg is not None:
        far |= gap_rad[frames, medoid] > np.radians(outlier_deg)
    return far & present


def part_poses_from_markers(
    marker_poses: ArrayLike, marker_valid: ArrayLike, part_to_marker: ArrayLike,
    camera_poses: ArrayLike | None = None, weights: ArrayLike | None = None,
) -> FusedPoses:
    """One part's fused poses from its markers.

    ``marker_poses`` (T, C, M, 4, 4): ``T_camera_marker`` of M markers in C cameras, present
    where ``marker_valid`` (T, C, M); ``part_to_marker`` (M, 4, 4): ``T_part_marker``, the
    marker's fixed pose on the part; ``camera_poses`` (C, 4, 4): ``T_world_camera`` (default
    identity: marker poses already in the world frame); ``weights`` (C, M) or (T, C, M).
    """
    poses = np.asarray(marker_poses, dtype=np.float64)
    present = np.asarray(marker_valid, dtype=bool)
    bundle = np.asarray(part_to_marker, dtype=np.float64)
    if poses.ndim != 5 or poses.shape[3:] != (4, 4) or present.shape != poses.shape[:3]:
        raise PoseInputError(f"marker_poses must be (T, C, M, 4, 4) with marker_valid (T, C, M); "
                             f"got {poses.shape} and {present.shape}")
    num_frames, num_cameras, num_markers = present.shape
    if bundle.shape != (num_markers, 4, 4):
        raise PoseInputError(f"part_to_marker must be ({num_markers}, 4, 4), got {bundle.shape}")
    cameras = np.tile(np.eye(4), (num_cameras, 1, 1)) if camera_poses is None else np.asarray(camera_poses, dtype=np.float64)
    if cameras.shape != (num_cameras, 4, 4):
        raise PoseInputError(f"camera_poses must be ({num_cameras}, 4, 4), got {cameras.shape}")
    estimates = cameras[None, :, None] @ np.where(present[..., None, None], poses, np.eye(4)) @ invert(bundle)[None, None]
    w = None if weights is None else np.broadcast_to(np.asarray(weights, dtype=np.float64), present.shape).reshape(num_frames, -1)
    return fuse_pose_estimates(estimates.reshape(num_frames, -1, 4, 4), present.reshape(num_frames, -1), w)
