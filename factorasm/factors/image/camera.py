"""The RGB-D camera's geometry as the image factor uses it: pixel rays and projection.

The manifest's ``rgbd`` (:class:`~factorasm.data.format.manifest.RGBDSettings`) gives the
image size, ``K`` (fx, fy, cx, cy; pixel centres at integers), OpenCV's distortion
``k1, k2, p1, p2, k3`` and ``T_world_camera`` (camera axes: x right, y down, z forward). A
normalised camera point ``(x, y) = (X / Z, Y / Z)`` with ``r^2 = x^2 + y^2`` is distorted to
``x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)`` (``y_d`` with p1 and p2
swapped) and lands at ``(fx x_d + cx, fy y_d + cy)`` (OpenCV, "Camera Calibration and 3D
Reconstruction"). :meth:`ImageCamera.rays` inverts this per pixel by Newton's method
(:func:`undistort`, to 1e-12 in normalised coordinates); :meth:`ImageCamera.project` applies it
with ``cv2.projectPoints``.

A camera at ``scale`` s (an integer >= 1) has ``W // s x H // s`` pixels, pixel (u, v) being the
mean of the full-resolution block whose centre is ``(s u + (s - 1) / 2, s v + (s - 1) / 2)``: its
ray is the full-resolution ray through that point, so a coarse registration and the full one
share one geometry.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

from factorasm.data.format.manifest import RGBDSettings
from factorasm.errors import FactorConfigError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ImageCamera:
    """One RGB-D camera at ``scale``: full-resolution ``width`` x ``height``, ``K`` (3, 3),
    ``distortion`` (5,), ``T_world_camera`` (4, 4)."""

    width: int
    height: int
    K: Array
    distortion: Array
    T_world_camera: Array
    scale: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.scale, bool) or not isinstance(self.scale, int) or self.scale < 1:
            raise FactorConfigError(f"camera scale must be an integer >= 1, got {self.scale!r}", "scale")
        if self.width % self.scale or self.height % self.scale:
            raise FactorConfigError(f"camera scale {self.scale} must divide the image size {self.width}x{self.height}",
                                    "scale")

    @classmethod
    def from_settings(cls, settings: RGBDSettings, scale: int = 1) -> ImageCamera:
        """The camera of a dataset's manifest."""
        return cls(settings.width, settings.height, np.asarray(settings.K, dtype=np.float64),
                   np.asarray(settings.distortion, dtype=np.float64), np.asarray(settings.T_world_camera,
                                                                                 dtype=np.float64), scale)

    def at_scale(self, scale: int) -> ImageCamera:
        """The same camera at another ``scale``."""
        return ImageCamera(self.width, self.height, self.K, self.distortion, self.T_world_camera, scale)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of an image at this scale."""
        return self.height // self.scale, self.width // self.scale

    def pixel_centres(self) -> Array:
        """(rows, columns, 2) full-resolution ``(u, v)`` coordinates of each pixel's centre."""
        rows, columns = self.shape
        offset = (self.scale - 1) / 2
        u = np.arange(columns) * self.scale + offset
        v = np.arange(rows) * self.scale + offset
        return np.stack(np.meshgrid(u, v), axis=-1).astype(np.float64)

    @cached_property
    def _rays(self) -> Array:
        targets = (self.pixel_centres().reshape(-1, 2) - self.K[:2, 2]) / np.diag(self.K)[:2]
        normalised = undistort(targets, self.distortion)
        rays = np.concatenate([normalised, np.ones((len(normalised), 1))], axis=1)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        rays.setflags(write=False)
        return rays.reshape(*self.shape, 3)

    def rays(self) -> Array:
        """(rows, columns, 3) unit ray directions in the camera frame through each pixel (cached)."""
        return self._rays

    def project(self, points_camera: Array) -> Array:
        """(N, 2) full-resolution pixel coordinates of (N, 3) camera-frame points (Z > 0)."""
        points = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
        if len(points) == 0:
            return np.zeros((0, 2))
        pixels, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), self.K, self.distortion)
        return pixels.reshape(-1, 2)

    @cached_property
    def _field_radius(self) -> float:
        """5% beyond the undistorted normalised radius of the image's farthest corner."""
        corners = np.array([[0.0, 0.0], [self.width - 1, 0.0], [0.0, self.height - 1],
                            [self.width - 1, self.height - 1]])
        return 1.05 * float(np.linalg.norm(undistort((corners - self.K[:2, 2]) / np.diag(self.K)[:2],
                                                     self.distortion), axis=1).max())

    def pixels(self, points_camera: Array) -> Array:
        """(..., 2) ``(u, v)`` pixel coordinates at this camera's scale of (..., 3) camera-frame
        points with Z > 0 (the module docstring's model, in numpy; :meth:`project` is OpenCV's).
        Points outside the field of view (beyond its corners' undistorted radius, where a
        polynomial distortion can fold far points back into the image) map to -1e6."""
        points = np.asarray(points_camera, dtype=np.float64)
        normalised = (points[..., :2] / points[..., 2:3]).reshape(-1, 2)
        distorted = distort(normalised, self.distortion, jacobian=False)[0]
        distorted[np.linalg.norm(normalised, axis=1) > self._field_radius] = -1e6
        full = distorted * np.diag(self.K)[:2] + self.K[:2, 2]
        return ((full - (self.scale - 1) / 2) / self.scale).reshape(*points.shape[:-1], 2)

    def to_camera(self, points_world: Array) -> Array:
        """(N, 3) points of the world in the camera frame."""
        world_camera = self.T_world_camera
        return (np.asarray(points_world, dtype=np.float64) - world_camera[:3, 3]) @ world_camera[:3, :3]


def distort(points: Array, distortion: Array, jacobian: bool = True) -> tuple[Array, Array | None]:
    """(N, 2) distorted normalised coordinates of (N, 2) undistorted ones, and the (N, 2, 2)
    Jacobians ``d(x_d, y_d) / d(x, y)`` (module docstring's model; None unless ``jacobian``)."""
    k1, k2, p1, p2, k3 = distortion
    x, y = points[:, 0], points[:, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    if not jacobian:
        return np.stack([xd, yd], axis=1), None
    slope = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r^2
    jacobians = np.empty((len(points), 2, 2))
    jacobians[:, 0, 0] = radial + 2 * x * x * slope + 2 * p1 * y + 6 * p2 * x
    jacobians[:, 0, 1] = 2 * x * y * slope + 2 * p1 * x + 2 * p2 * y
    jacobians[:, 1, 0] = 2 * x * y * slope + 2 * p1 * x + 2 * p2 * y
    jacobians[:, 1, 1] = radial + 2 * y * y * slope + 6 * p1 * y + 2 * p2 * x
    return np.stack([xd, yd], axis=1), jacobians


def undistort(distorted: Array, distortion: Array, iterations: int = 20, tolerance: float = 1e-12) -> Array:
    """(N, 2) undistorted normalised coordinates whose distortion is ``distorted`` (N, 2): Newton's
    method from the distorted point. Raises :class:`FactorConfigError` where it does not converge
    (a distortion that folds the image back on itself)."""
    points = np.array(distorted, dtype=np.float64)
    for _ in range(iterations):
        mapped, jacobian = distort(points, distortion)
        step = np.linalg.solve(jacobian, (mapped - distorted)[..., None])[..., 0]
        points -= step
        if np.abs(step).max(initial=0.0) < tolerance:
            return points
    raise FactorConfigError(f"undistortion did not converge in {iterations} Newton steps for the distortion "
                            f"{list(map(float, distortion))}", "distortion")
