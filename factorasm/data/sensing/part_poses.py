"""Marker-to-part fusion: the part poses a video's marker detections give.

Each detection of marker ``m`` on part ``p`` in camera ``c`` is one estimate of the part's pose,
``T_world_part = T_world_camera T_camera_marker inv(T_part_marker)``, with ``T_world_camera``
from the manifest's ``cameras`` and ``T_part_marker`` from its ``markers``. A frame is every
distinct detection time. Per frame and part the estimates are first made to agree in their
planar-marker flip (:mod:`factorasm.geometry.ambiguity`), then fused, outliers dropped
(:mod:`factorasm.geometry.fusion`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from factorasm.data.format.observations import PoseObservations
from factorasm.data.format.streams import MarkerTable
from factorasm.geometry.ambiguity import planar_pose_alternative, resolve_flips
from factorasm.geometry.fusion import fuse_pose_estimates
from factorasm.geometry.se3 import invert

Array = NDArray[np.float64]
Estimates = list[tuple[int, NDArray[np.intp], Array, Array]]
"""One part's estimates, one entry per marker: ``(marker id, frames (K,), poses (K, 4, 4), their
planar alternatives (K, 4, 4))``."""


def part_observations(parts: Sequence[str], cameras: Mapping[str, Array], bundles: Mapping[str, Mapping[int, Array]],
                      markers: Mapping[str, MarkerTable], outlier_m: float | None = 0.05,
                      outlier_deg: float | None = 15.0,
                      resolve_marker_flips: bool = True) -> tuple[Array, PoseObservations]:
    """The frame times (T,) of one video's ``markers`` (its tables by camera) and the fused poses
    of ``parts`` there (module docstring). ``cameras`` holds ``T_world_camera`` (4, 4) by camera,
    ``bundles`` ``T_part_marker`` (4, 4) by part and marker id (every detected marker on some
    part). With ``resolve_marker_flips``, each estimate first takes whichever of the marker's two
    planar solutions agrees with the part's other markers, or else keeps the part's track
    smoothest over the frames before and after. Estimates more than ``outlier_m`` or
    ``outlier_deg`` from the frame's medoid estimate of that part are then dropped (``None``:
    keep all)."""
    times = np.unique(np.concatenate([t.timestamp for t in markers.values()] or [np.zeros(0)]))
    poses = np.tile(np.eye(4), (len(times), len(parts), 1, 1))
    observed = np.zeros((len(times), len(parts)), dtype=bool)
    for k, estimates in enumerate(_estimates(parts, cameras, bundles, markers, times)):
        if estimates:
            poses[:, k], observed[:, k] = _fuse(estimates, len(times), outlier_m, outlier_deg, resolve_marker_flips)
    return times, PoseObservations.create(list(parts), poses, observed)


def _estimates(parts: Sequence[str], cameras: Mapping[str, Array], bundles: Mapping[str, Mapping[int, Array]],
               markers: Mapping[str, MarkerTable], times: Array) -> list[Estimates]:
    """Per part (in ``parts`` order), its estimates from every camera's detections."""
    owner = {marker: part for part, bundle in bundles.items() for marker in bundle}
    index = {part: k for k, part in enumerate(parts)}
    per_part: list[Estimates] = [[] for _ in parts]
    for camera, table in markers.items():
        frame = np.searchsorted(times, table.timestamp)
        for marker in np.unique(table.marker):
            rows = table.marker == marker
            part = owner[int(marker)]
            to_part = invert(bundles[part][int(marker)])
            estimate = cameras[camera] @ table.poses[rows] @ to_part
            alternative = cameras[camera] @ planar_pose_alternative(table.poses[rows]) @ to_part
            per_part[index[part]].append((int(marker), frame[rows], estimate, alternative))
    return per_part


def _fuse(estimates: Estimates, frames: int, outlier_m: float | None, outlier_deg: float | None,
          resolve_marker_flips: bool) -> tuple[Array, NDArray[np.bool_]]:
    """One part's fused poses (T, 4, 4) and where it is observed (T,): its estimates stacked per
    frame (T, W, 4, 4), W the most any frame holds, flips resolved, then fused."""
    slots = np.zeros(frames, dtype=np.intp)
    width = max(np.bincount(f, minlength=frames).max() for _, f, _, _ in estimates) * len(estimates)
    stacked = np.tile(np.eye(4), (frames, width, 1, 1))
    mirrored = stacked.copy()
    valid = np.zeros((frames, width), dtype=bool)
    source = np.full((frames, width), -1, dtype=np.int64)
    for marker, rows, estimate, alternative in estimates:
        for f, pose, other in zip(rows, estimate, alternative):
            stacked[f, slots[f]], mirrored[f, slots[f]], valid[f, slots[f]] = pose, other, True
            source[f, slots[f]] = marker
            slots[f] += 1
    if resolve_marker_flips:
        flipped = resolve_flips(stacked, mirrored, valid, source)
        stacked[flipped] = mirrored[flipped]
    fused = fuse_pose_estimates(stacked, valid, outlier_m=outlier_m, outlier_deg=outlier_deg)
    return fused.poses, fused.observed
