"""The registration's fast renderer: a z-buffer of surface samples (point splatting).

A template's surface is sampled once (:func:`surface_samples`): on each brick, the body's top
face (where no stud's ring covers it; the open hole's floor is kept), its four side walls, and
each stud's top ring and outer wall, on a lattice of ``spacing`` (walls :data:`WALL_STRETCH`
times sparser in height); every sample carries its
outward normal and its part. Samples inside another brick of the component (the faces two bricks
share) are dropped. To render at a pose (:func:`splat`), the samples that face the camera
(``n . (c - X) > 0``) are projected through the camera model (:meth:`.camera.ImageCamera.pixels`)
and each pixel keeps its nearest sample: a z-buffer over points, as in point-based rendering
(Levoy and Whitted, "The use of points as a display primitive", UNC TR 85-022, 1985; Pfister et
al., "Surfels", SIGGRAPH 2000). Its cost is one pass over the samples whatever the number of
bricks, and a batch of poses is one pass too (the grid search of :mod:`.registration`).

What it leaves out against the exact ray caster (:mod:`.raycast`): the studs' hole walls, and
the sub-pixel detail of the studs (a ring 1.2 mm wide in a pixel 2 mm across): where the exact
caster's ray through a pixel's centre meets the floor beside a ring, the z-buffer keeps the
ring's top sample in that pixel, 4.4 mm higher. ``tests/factors/test_image_registration.py``
states the agreement: the covered pixel sets overlap at an intersection-over-union above 0.9;
on the pixels both cover, depth agrees at the median (within 0.5 mm), within the stud's height
at the 90th percentile, and the same brick shows at 97% of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.factors.image.bricks import BrickShape
from factorasm.factors.image.camera import ImageCamera

Array = NDArray[np.float64]
WALL_STRETCH = 2.0
"""Vertical walls are sampled this much more sparsely in height: seen from a camera at most
``atan(1 / WALL_STRETCH)`` (27 degrees) off its axis, as the overhead camera sees the table, a
wall's height shrinks at least that much in the image."""


@dataclass(frozen=True)
class SurfaceSamples:
    """``points`` (M, 3) and outward ``normals`` (M, 3) in the template's base frame, ``part``
    (M,) the brick each lies on, and the lattice's ``spacing`` (metres)."""

    points: Array
    normals: Array
    part: NDArray[np.intp]
    spacing: float


def _grid(low: float, high: float, spacing: float) -> Array:
    """Cell centres covering [low, high] at about ``spacing``."""
    count = max(1, int(np.ceil((high - low) / spacing)))
    return low + (np.arange(count) + 0.5) * (high - low) / count


_BRICK_SAMPLES: dict[tuple, tuple[Array, Array]] = {}


def brick_samples(shape: BrickShape, spacing: float) -> tuple[Array, Array]:
    """(M, 3) points and (M, 3) normals on one brick in its part frame (module docstring),
    computed once per shape and spacing (read-only arrays)."""
    key = (shape.half_x, shape.half_y, shape.height, shape.studs.tobytes(), shape.stud_radius,
           shape.stud_hole_radius, shape.stud_height, spacing)
    if key not in _BRICK_SAMPLES:
        points, normals = _sample_brick(shape, spacing)
        points.setflags(write=False)
        normals.setflags(write=False)
        _BRICK_SAMPLES[key] = points, normals
    return _BRICK_SAMPLES[key]


def _sample_brick(shape: BrickShape, spacing: float) -> tuple[Array, Array]:
    """:func:`brick_samples` computed."""
    points, normals = [], []
    xs, ys = _grid(-shape.half_x, shape.half_x, spacing), _grid(-shape.half_y, shape.half_y, spacing)
    zs = _grid(0.0, shape.height, WALL_STRETCH * spacing)
    x, y = (g.ravel() for g in np.meshgrid(xs, ys))
    rho = np.min(np.linalg.norm(np.stack([x, y], axis=1)[:, None] - shape.studs[None], axis=-1), axis=1)
    top = (rho < shape.stud_hole_radius) | (rho > shape.stud_radius)
    points.append(np.stack([x[top], y[top], np.full(top.sum(), shape.height)], axis=1))
    normals.append(np.tile([0.0, 0.0, 1.0], (top.sum(), 1)))
    for axis, half, other in ((0, shape.half_x, ys), (1, shape.half_y, xs)):
        u, z = (g.ravel() for g in np.meshgrid(other, zs))
        for sign in (1.0, -1.0):
            wall = np.zeros((len(u), 3))
            wall[:, axis], wall[:, 1 - axis], wall[:, 2] = sign * half, u, z
            normal = np.zeros(3)
            normal[axis] = sign
            points.append(wall)
            normals.append(np.tile(normal, (len(u), 1)))
    radii = _grid(shape.stud_hole_radius, shape.stud_radius, spacing)
    ring_top = shape.height + shape.stud_height
    for centre in shape.studs:
        for radius in radii:
            angles = np.linspace(0.0, 2 * np.pi, max(6, int(np.ceil(2 * np.pi * radius / spacing))), endpoint=False)
            ring = np.stack([centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles),
                             np.full(len(angles), ring_top)], axis=1)
            points.append(ring)
            normals.append(np.tile([0.0, 0.0, 1.0], (len(angles), 1)))
        angles = np.linspace(0.0, 2 * np.pi, max(6, int(np.ceil(2 * np.pi * shape.stud_radius / spacing))),
                             endpoint=False)
        a, z = (g.ravel() for g in np.meshgrid(angles, _grid(shape.height, ring_top, WALL_STRETCH * spacing)))
        radial = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
        points.append(np.stack([centre[0] + shape.stud_radius * radial[:, 0],
                                centre[1] + shape.stud_radius * radial[:, 1], z], axis=1))
        normals.append(radial)
    return np.concatenate(points), np.concatenate(normals)


def surface_samples(shapes: tuple[BrickShape, ...], T_base_part: Array, spacing: float) -> SurfaceSamples:
    """The samples of placed bricks (module docstring), in the base frame."""
    points, normals, parts = [], [], []
    for index, (shape, pose) in enumerate(zip(shapes, T_base_part)):
        local_points, local_normals = brick_samples(shape, spacing)
        points.append(local_points @ pose[:3, :3].T + pose[:3, 3])
        normals.append(local_normals @ pose[:3, :3].T)
        parts.append(np.full(len(local_points), index, dtype=np.intp))
    points_all, normals_all, part_all = np.concatenate(points), np.concatenate(normals), np.concatenate(parts)
    keep = np.ones(len(points_all), dtype=bool)
    margin = 1e-4
    for index, (shape, pose) in enumerate(zip(shapes, T_base_part)):
        local = (points_all - pose[:3, 3]) @ pose[:3, :3]
        inside = (np.abs(local[:, 0]) < shape.half_x + margin) & (np.abs(local[:, 1]) < shape.half_y + margin) & \
            (local[:, 2] > -margin) & (local[:, 2] < shape.height + margin)
        keep &= ~(inside & (part_all != index))
    return SurfaceSamples(points_all[keep], normals_all[keep], part_all[keep], spacing)


@dataclass(frozen=True)
class Splatted:
    """Per covered pixel (N,): ``rows``, ``columns``, ``depth`` (camera z) and ``part``; and
    ``outside``, the pixels the template covers beyond the image, estimated from the samples
    that land there (each covers ``spacing^2 (f / (s z))^2`` pixels of a surface facing the
    camera at depth ``z``)."""

    rows: NDArray[np.intp]
    columns: NDArray[np.intp]
    depth: Array
    part: NDArray[np.intp]
    outside: int


def splat(camera: ImageCamera, samples: SurfaceSamples, T_camera_base: Array) -> Splatted:
    """The samples rendered at ``T_camera_base`` (4, 4) by ``camera`` (module docstring)."""
    rotation, translation = T_camera_base[:3, :3], T_camera_base[:3, 3]
    points = samples.points @ rotation.T + translation
    facing = np.einsum("ij,ij->i", samples.normals @ rotation.T, points) < 0
    facing &= points[:, 2] > 1e-3
    points, part = points[facing], samples.part[facing]
    pixels = np.round(camera.pixels(points)).astype(np.intp)
    rows_n, columns_n = camera.shape
    inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < columns_n) & (pixels[:, 1] >= 0) & (pixels[:, 1] < rows_n)
    key = pixels[inside, 1] * columns_n + pixels[inside, 0]
    depth = points[inside, 2]
    order = np.lexsort((depth, key))
    key, depth, part = key[order], depth[order], part[inside][order]
    first = np.ones(len(key), dtype=bool)
    first[1:] = key[1:] != key[:-1]
    rows, columns = np.divmod(key[first], columns_n)
    focal = camera.K[0, 0] / camera.scale
    beyond = points[~inside, 2]
    outside = int(round(float(np.sum((samples.spacing * focal / beyond) ** 2)))) if len(beyond) else 0
    return Splatted(rows.astype(np.intp), columns.astype(np.intp), depth[first], part[first], outside)
