"""The table: the plane the bricks stand on, found in a depth frame, and the pixels above it.

The camera's pose in the manifest says where the world's table plane z = 0 should be, but a
user's recording may be calibrated loosely, so the plane is fitted to the frames themselves:
the valid depth pixels are back-projected through the pixel rays (``X = depth * ray / ray_z``,
camera frame), and a plane ``n . X = d`` is fitted by RANSAC (Fischler and Bolles, CACM 1981)
on seeded triples; the largest consensus set within ``tolerance`` is refined by least squares
(the plane through its centroid normal to its smallest principal axis). ``n`` is oriented
towards the camera, so a point's height ``n . X - d`` is positive on the camera's side. Bricks,
hands and the basket stand above the table: :func:`above_table` is the pixels higher than
``margin``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.factors.image.bricks import ImageGeometryError
from factorasm.factors.image.camera import ImageCamera

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TablePlane:
    """``normal . X = offset`` in the camera frame (``normal`` (3,) unit, towards the camera),
    and the share of the valid pixels within the fit's tolerance of it."""

    normal: Array
    offset: float
    inlier_share: float

    def height(self, points: Array) -> Array:
        """Signed heights (metres, positive on the camera's side) of (..., 3) camera-frame points."""
        return np.asarray(points) @ self.normal - self.offset


def back_project(camera: ImageCamera, depth: Array) -> Array:
    """(rows, columns, 3) camera-frame points of a depth image at the camera's scale (NaN where
    the depth is 0, no reading)."""
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != camera.shape:
        raise ImageGeometryError(f"a depth image of {depth.shape[::-1] if depth.ndim == 2 else depth.shape} pixels; "
                                 f"the camera at scale {camera.scale} has {camera.shape[1]}x{camera.shape[0]}")
    rays = camera.rays()
    points = depth[..., None] * rays / rays[..., 2:3]
    points[depth <= 0] = np.nan
    return points


def fit_table(camera: ImageCamera, depth: Array, seed: int = 0, tolerance: float = 0.003, trials: int = 200,
              min_share: float = 0.3) -> TablePlane:
    """The table plane of one depth image (module docstring). Fewer than ``min_share`` of the
    valid pixels on the best plane (no table in view, or depth missing) is an
    :class:`ImageGeometryError` saying how many there were."""
    points = back_project(camera, depth).reshape(-1, 3)
    points = points[np.isfinite(points[:, 0])]
    if len(points) < 3:
        raise ImageGeometryError(f"fitting the table: {len(points)} pixels have depth; it needs at least 3")
    rng = np.random.default_rng(seed)
    best = np.zeros(len(points), dtype=bool)
    for _ in range(trials):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        size = np.linalg.norm(normal)
        if size < 1e-12:
            continue
        normal /= size
        inliers = np.abs(points @ normal - normal @ a) < tolerance
        if inliers.sum() > best.sum():
            best = inliers
    share = best.sum() / len(points)
    if share < min_share:
        raise ImageGeometryError(f"fitting the table: the best plane holds {100 * share:.1f}% of the {len(points)} "
                                 f"pixels with depth (at least {100 * min_share:.0f}% needed); is a table in view?")
    chosen = points[best]
    centre = chosen.mean(axis=0)
    normal = np.linalg.svd(chosen - centre, full_matrices=False)[2][-1]
    if normal @ centre > 0:  # towards the camera at the origin: n . (0 - centre) > 0
        normal = -normal
    inliers = np.abs((points - centre) @ normal) < tolerance
    return TablePlane(normal, float(normal @ centre), float(inliers.mean()))


def above_table(camera: ImageCamera, depth: Array, table: TablePlane, margin: float = 0.004) -> NDArray[np.bool_]:
    """(rows, columns) True where the depth image reads a point higher than ``margin`` above
    ``table`` (False where there is no reading)."""
    heights = table.height(back_project(camera, depth))
    return np.nan_to_num(heights, nan=-np.inf) > margin
