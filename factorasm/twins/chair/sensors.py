"""A marker camera's view of moving parts: visibility, occlusion, noise and pose ambiguity.

This is the twins' sensor, written independently of every observation factor: none of its
noise is a factor's likelihood. What a detection of a square marker of side ``L`` at range
``r`` and viewing angle ``theta`` (between its normal and the line of sight) looks like:

- **Visible** when it lies in the image (pinhole, ``focal_px``, ``width x height``), faces the
  camera (``theta < max_view_deg``), spans at least ``min_marker_px`` pixels
  (``L f cos theta / r``), no other part's box lies on the ray to it (a slab test of the
  part boxes), and no hand covers it. Hands cover the markers of the parts being handled: a
  two-state Markov chain per marker with stationary probability ``hand_occlusion`` and lag-1
  correlation ``occlusion_persistence``. Other misses (blur) are independent, ``dropout``.
- **Noise** from corner noise of ``marker_noise_px`` pixels, propagated as a planar target's
  pose error grows (Schweighofer and Pinz, "Robust pose estimation from a planar target",
  TPAMI 2006): across the ray ``sigma_px r / f``, along it ``sqrt 2 sigma_px r^2 / (f L)``
  (depth error grows with the square of range), tilt of the normal ``2 sigma_px r / (f L)``,
  roll about it ``sigma_px r / (f L)``. The noise is AR(1) in time per camera and marker
  (``noise_correlation`` between consecutive frames): tracking filters and slowly changing
  light make real errors persist.
- **Two-fold ambiguity**: a planar square's pose has a second solution whose normal is the
  first's mirrored about the line of sight (Schweighofer and Pinz 2006; IPPE: Collins and
  Bartoli, IJCV 2014; ALVAR and ArUco both flip). What tells the two apart is perspective: the
  marker's near and far edges differ in image length by about ``d = L^2 f sin(theta) / r^2``
  pixels, and the mirrored solution has the opposite difference. When ``d`` is small against
  the corner noise the two fit the corners alike, so the detector takes the wrong one with
  probability ``flip_rate exp(-(d / sigma_px)^2 / 2)`` (``flip_rate`` is the chance at full
  ambiguity, at most 1/2 for a detector that cannot tell them apart). Small, far markers flip
  most, and an oblique one's flip turns its normal by ``2 theta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.geometry.lie import so3_exp
from factorasm.geometry.se3 import invert

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MarkerCamera:
    """A calibrated pinhole camera that detects square markers (see the module docstring)."""

    focal_px: float = 600.0
    width_px: int = 640
    height_px: int = 480
    max_view_deg: float = 70.0
    min_marker_px: float = 16.0


@dataclass(frozen=True)
class MarkerNoise:
    """How detections go wrong (see the module docstring). No defaults here: a twin's config
    (e.g. :class:`~factorasm.twins.chair.config.TwinConfig`) is the one source of values."""

    marker_length_m: float
    marker_noise_px: float
    noise_correlation: float
    flip_rate: float
    dropout: float
    hand_occlusion: float
    occlusion_persistence: float


@dataclass(frozen=True)
class MarkerLayout:
    """Where the markers are: ``owner`` (M,) part index of each marker, ``part_marker`` (M, 4, 4)
    the *true* ``T_part_marker`` (calibration errors included), ``ids`` (M,), and ``boxes``
    (N, 2, 3) each part's occluding box (low and high corners in its frame)."""

    owner: NDArray[np.intp]
    part_marker: Array
    ids: NDArray[np.int64]
    boxes: Array


def persistent_bernoulli(active: NDArray[np.bool_], probability: float, persistence: float,
                         rng: np.random.Generator) -> NDArray[np.bool_]:
    """(T, K) draws of a two-state Markov chain per column, true with stationary probability
    ``probability`` and lag-1 correlation ``persistence``, and false wherever ``active`` is false."""
    stay = probability + persistence * (1.0 - probability)  # P(true -> true)
    enter = probability * (1.0 - persistence)  # P(false -> true)
    uniform = rng.random(active.shape)
    state = np.zeros(active.shape, dtype=bool)
    previous = uniform[0] < probability
    state[0] = previous
    for t in range(1, len(active)):
        previous = uniform[t] < np.where(previous, stay, enter)
        state[t] = previous
    return state & active


def ar1_normals(shape: tuple[int, ...], correlation: float, rng: np.random.Generator) -> Array:
    """Standard normals of ``shape`` (T, ...) that are AR(1) along the first axis."""
    out = rng.normal(size=shape)
    scale = np.sqrt(1.0 - correlation**2)
    for t in range(1, shape[0]):
        out[t] = correlation * out[t - 1] + scale * out[t]
    return out


def occluded_by_boxes(camera_world: Array, markers_world: Array, part_poses: Array, layout: MarkerLayout) -> NDArray[np.bool_]:
    """(T, M) whether another part's box lies between the camera and each marker.

    ``camera_world`` (T, 3) camera centres, ``markers_world`` (T, M, 3) marker centres,
    ``part_poses`` (T, N, 4, 4). The segment ``c + u (m - c)``, ``u in [0, 1 - 5 mm / |m - c|]``,
    is clipped against each box's slabs in the box's frame (Kay and Kajiya, SIGGRAPH 1986).
    """
    to_part = invert(part_poses)  # (T, N, 4, 4)
    c = np.einsum("tnij,tj->tni", to_part[..., :3, :3], camera_world) + to_part[..., :3, 3]  # (T, N, 3)
    m = np.einsum("tnij,tmj->tmni", to_part[..., :3, :3], markers_world) + to_part[:, None, :, :3, 3]  # (T, M, N, 3)
    d = m - c[:, None]
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    low, high = layout.boxes[:, 0], layout.boxes[:, 1]  # (N, 3)
    t1 = (low - c[:, None]) / d
    t2 = (high - c[:, None]) / d
    enter = np.minimum(t1, t2).max(axis=-1)
    leave = np.maximum(t1, t2).min(axis=-1)
    limit = 1.0 - 0.005 / np.linalg.norm(d, axis=-1)
    hit = (enter < leave) & (leave > 0.0) & (enter < limit)  # (T, M, N)
    hit[:, np.arange(len(layout.owner)), layout.owner] = False  # a marker's own box does not hide it
    return hit.any(axis=-1)


def detect_markers(part_poses: Array, camera_poses: Array, handled: NDArray[np.bool_], layout: MarkerLayout,
                   camera: MarkerCamera, noise: MarkerNoise, hand_hidden: NDArray[np.bool_],
                   rng: np.random.Generator) -> tuple[NDArray[np.bool_], Array]:
    """One camera's detections: ``seen`` (T, M) and measured ``T_camera_marker`` (T, M, 4, 4).

    ``part_poses`` (T, N, 4, 4) true world poses, ``camera_poses`` (T, 4, 4) true
    ``T_world_camera``, ``handled`` (T, N) parts in someone's hands, ``hand_hidden`` (T, M)
    the hands' occlusion state of each marker (shared by cameras that look from nearly the
    same place; see :func:`persistent_bernoulli`).
    """
    markers_world = part_poses[:, layout.owner] @ layout.part_marker[None]  # (T, M, 4, 4)
    in_camera = invert(camera_poses)[:, None] @ markers_world
    position, normal = in_camera[..., :3, 3], in_camera[..., :3, 2]
    distance = np.linalg.norm(position, axis=-1)
    towards_camera = -position / distance[..., None]
    cos_view = (normal * towards_camera).sum(axis=-1)
    depth = np.maximum(position[..., 2], 1e-6)
    u = camera.focal_px * position[..., 0] / depth + camera.width_px / 2
    v = camera.focal_px * position[..., 1] / depth + camera.height_px / 2
    apparent = noise.marker_length_m * camera.focal_px * np.clip(cos_view, 0.0, 1.0) / distance
    in_image = (position[..., 2] > 0.1) & (u > 0) & (u < camera.width_px) & (v > 0) & (v < camera.height_px)
    seen = (in_image & (cos_view > np.cos(np.radians(camera.max_view_deg))) & (apparent >= camera.min_marker_px)
            & ~(hand_hidden & handled[:, layout.owner]) & (rng.random(cos_view.shape) >= noise.dropout))
    seen &= ~occluded_by_boxes(camera_poses[:, :3, 3], markers_world[..., :3, 3], part_poses, layout)
    return seen, _measure(in_camera, distance, towards_camera, cos_view, camera, noise, rng)


def flip_chance(distance: Array, view: Array, camera: MarkerCamera, noise: MarkerNoise) -> Array:
    """Probability of the mirrored solution at range ``distance`` (m) and viewing angle ``view``
    (rad), any shape: ``flip_rate exp(-(d / sigma_px)^2 / 2)`` with the perspective cue
    ``d = L^2 f sin(view) / r^2`` pixels (module docstring)."""
    cue_px = noise.marker_length_m**2 * camera.focal_px * np.sin(view) / distance**2
    return noise.flip_rate * np.exp(-0.5 * (cue_px / noise.marker_noise_px) ** 2)


def _measure(in_camera: Array, distance: Array, towards_camera: Array, cos_view: Array,
             camera: MarkerCamera, noise: MarkerNoise, rng: np.random.Generator) -> Array:
    """(T, M, 4, 4) noisy, sometimes flipped, ``T_camera_marker`` (module docstring)."""
    per_px = noise.marker_noise_px / camera.focal_px
    lateral = per_px * distance
    along = np.sqrt(2.0) * per_px * distance**2 / noise.marker_length_m
    tilt = 2.0 * per_px * distance / noise.marker_length_m
    roll = per_px * distance / noise.marker_length_m
    e = ar1_normals((*distance.shape, 6), noise.noise_correlation, rng)
    # Translation: along the ray and across it (a basis orthogonal to the ray).
    ray = -towards_camera
    helper = np.where(np.abs(ray[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    across_1 = np.cross(ray, helper)
    across_1 /= np.linalg.norm(across_1, axis=-1, keepdims=True)
    across_2 = np.cross(ray, across_1)
    shift = (along * e[..., 0])[..., None] * ray + (lateral * e[..., 1])[..., None] * across_1 \
        + (lateral * e[..., 2])[..., None] * across_2
    # Rotation: tilt about the marker's own x and y, roll about its normal (right-multiplied).
    wobble = np.stack([tilt * e[..., 3], tilt * e[..., 4], roll * e[..., 5]], axis=-1)
    measured = in_camera.copy()
    measured[..., :3, :3] = in_camera[..., :3, :3] @ so3_exp(wobble)
    measured[..., :3, 3] += shift
    # The second IPPE solution: the normal mirrored about the line of sight.
    view = np.arccos(np.clip(cos_view, -1.0, 1.0))
    flip = rng.random(view.shape) < flip_chance(distance, view, camera, noise)
    normal = in_camera[..., :3, 2]
    axis = np.cross(normal, towards_camera)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = np.where(norm > 1e-9, axis / np.maximum(norm, 1e-12), 0.0)
    mirror = so3_exp(axis * (2.0 * view)[..., None])
    measured[..., :3, :3] = np.where(flip[..., None, None], mirror @ measured[..., :3, :3], measured[..., :3, :3])
    return measured
