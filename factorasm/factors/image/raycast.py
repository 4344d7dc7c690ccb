"""The exact renderer: every pixel's ray intersected analytically with every brick.

For a ray ``o + t d`` (``|d| = 1``, ``t`` the distance) and a brick placed at ``T_world_part``,
the ray is moved into the part frame and intersected with (:class:`~.bricks.BrickShape`):

- the body, by the slab method (Kay and Kajiya, SIGGRAPH 1986): ``t_in = max_a min(t_a^lo,
  t_a^hi)``, ``t_out = min_a max(t_a^lo, t_a^hi)``, a hit where ``t_in <= t_out`` and ``t_in > 0``;
- each stud, an open tube over the top face ``h <= z <= h + s``: its outer wall entered from
  outside (the smaller root of ``|o_xy + t d_xy - c|^2 = R^2``), its top ring ``r <= rho <= R``
  at ``z = h + s`` entered from above, and its hole's wall entered from the hole (the larger
  root of the same equation at radius ``r``); the hole's floor is the body's top face.

The first surface entered along the ray is the hit. The camera lies outside every solid, so a
ray can only enter one. ``distance`` is ``t``, the depth a sensor reports is ``t d_z`` with
``d`` in the camera frame (:func:`render`). This is the slow reference of the registration
renderer: ``O(pixels x bricks x studs)`` with no culling.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.factors.image.bricks import BrickShape
from factorasm.factors.image.camera import ImageCamera

Array = NDArray[np.float64]
PlacedBrick = tuple[BrickShape, Array]
"""A brick's shape and its (4, 4) ``T_world_part``."""


@dataclass(frozen=True)
class RayHits:
    """Per ray: ``distance`` (N,) to the first surface (``inf`` where none), ``brick`` (N,) the
    index of the brick hit (-1 where none) and ``normal`` (N, 3) the world-frame unit normal
    there (zeros where none)."""

    distance: Array
    brick: NDArray[np.intp]
    normal: Array


def cast_rays(origin: Array, directions: Array, bricks: Sequence[PlacedBrick]) -> RayHits:
    """The first hit of each ray ``origin + t directions[n]`` (world frame, (N, 3) unit
    directions; ``origin`` (3,) shared or (N, 3) one per ray) among ``bricks`` (module docstring)."""
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    n = len(directions)
    distance = np.full(n, np.inf)
    brick = np.full(n, -1, dtype=np.intp)
    normal = np.zeros((n, 3))
    for index, (shape, pose) in enumerate(bricks):
        rotation, translation = pose[:3, :3], pose[:3, 3]
        o = (np.asarray(origin, dtype=np.float64) - translation) @ rotation  # R^T (o - p)
        d = directions @ rotation
        t, local = _first_hit(o, d, shape)
        closer = t < distance
        distance[closer], brick[closer] = t[closer], index
        normal[closer] = local[closer] @ rotation.T
    return RayHits(distance, brick, normal)


def _first_hit(o: Array, d: Array, shape: BrickShape) -> tuple[Array, Array]:
    """Distances (N,) and part-frame normals (N, 3) of the first surface of one brick; the studs
    on a trailing axis (N, K) of their own."""
    t, normal = _box(o, d, np.array([-shape.half_x, -shape.half_y, 0.0]),
                     np.array([shape.half_x, shape.half_y, shape.height]))
    o = np.broadcast_to(o, d.shape)
    rel = o[:, None, :2] - shape.studs[None]  # (N, K, 2) ray origins from each stud's axis
    oz = o[:, 2:3]
    bottom, top = shape.height, shape.height + shape.stud_height
    for candidates, normals in (_wall(rel, oz, d, shape.stud_radius, bottom, top, outer=True),
                                _wall(rel, oz, d, shape.stud_hole_radius, bottom, top, outer=False),
                                _ring(rel, oz, d, shape.stud_hole_radius, shape.stud_radius, top)):
        stud = np.argmin(candidates, axis=1)
        rows = np.arange(len(d))
        candidate = candidates[rows, stud]
        closer = candidate < t
        t = np.where(closer, candidate, t)
        normal[closer] = normals[rows, stud][closer]
    return t, normal


def _box(o: Array, d: Array, low: Array, high: Array) -> tuple[Array, Array]:
    """Slab-method entry distances (N,) and outward normals (N, 3) of an axis-aligned box."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_low, t_high = (low - o) / d, (high - o) / d
    t_low = np.where(np.isnan(t_low), -np.inf, t_low)  # a ray parallel to a slab and inside it
    t_high = np.where(np.isnan(t_high), np.inf, t_high)
    near, far = np.minimum(t_low, t_high), np.maximum(t_low, t_high)
    axis = np.argmax(near, axis=1)
    t_in, t_out = near[np.arange(len(d)), axis], far.min(axis=1)
    hit = (t_in <= t_out) & (t_in > 0)
    normal = np.zeros_like(d)
    normal[np.arange(len(d)), axis] = -np.sign(d[np.arange(len(d)), axis])
    return np.where(hit, t_in, np.inf), normal


def _wall(rel: Array, oz: Array, d: Array, radius: float, bottom: float, top: float,
          outer: bool) -> tuple[Array, Array]:
    """Where the ray enters the tube's solid through a vertical cylinder wall of ``radius``
    about each stud's axis (``rel`` (N, K, 2) the origin's xy from it, ``oz`` (N, 1) its
    height): from outside (``outer``, the smaller root) or from the hole (the larger root);
    distances (N, K) and normals (N, K, 3) pointing into the ray's side."""
    dx, dy = d[:, None, 0], d[:, None, 1]
    a = dx ** 2 + dy ** 2
    b = 2 * (rel[..., 0] * dx + rel[..., 1] * dy)
    c = rel[..., 0] ** 2 + rel[..., 1] ** 2 - radius ** 2
    disc = b * b - 4 * a * c
    ok = (a > 1e-18) & (disc >= 0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(ok, (-b - root) / (2 * a) if outer else (-b + root) / (2 * a), np.inf)
    safe = np.where(np.isfinite(t), t, 0.0)
    z = oz + safe * d[:, None, 2]
    t = np.where(np.isfinite(t) & (t > 0) & (z >= bottom) & (z <= top), t, np.inf)
    finite = np.isfinite(t)
    point = rel + np.where(finite, t, 0.0)[..., None] * d[:, None, :2]
    radial = np.zeros((*t.shape, 3))
    radial[..., :2] = np.where(finite[..., None], point / radius, 0.0)
    return t, radial if outer else -radial


def _ring(rel: Array, oz: Array, d: Array, inner: float, outer: float, top: float) -> tuple[Array, Array]:
    """Where the ray enters each tube's top ring ``inner <= rho <= outer`` at ``z = top`` from
    above: distances (N, K) and normals (N, K, 3)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[:, 2] < 0, (top - oz[:, 0]) / d[:, 2], np.inf)[:, None]  # (N, 1)
    finite = np.isfinite(t) & (t > 0)
    safe = np.where(finite, t, 0.0)
    rho2 = np.where(finite, (rel[..., 0] + safe * d[:, None, 0]) ** 2 + (rel[..., 1] + safe * d[:, None, 1]) ** 2,
                    np.inf)
    t = np.where(finite & (rho2 >= inner ** 2) & (rho2 <= outer ** 2), t, np.inf)
    normal = np.zeros((*t.shape, 3))
    normal[..., 2] = 1.0
    return t, normal


@dataclass(frozen=True)
class Rendering:
    """What :func:`render` gives, per pixel (rows, columns): ``depth`` (camera-frame z, metres;
    0 where no brick, the sensor's "no reading"), ``brick`` (index into the bricks, -1) and
    ``normal`` (world frame, (rows, columns, 3))."""

    depth: Array
    brick: NDArray[np.intp]
    normal: Array


def render(camera: ImageCamera, bricks: Sequence[PlacedBrick]) -> Rendering:
    """Every pixel of ``camera`` (at its scale) cast against ``bricks``."""
    rays = camera.rays().reshape(-1, 3)
    world = camera.T_world_camera
    hits = cast_rays(world[:3, 3], rays @ world[:3, :3].T, bricks)
    depth = np.where(np.isfinite(hits.distance), hits.distance * rays[:, 2], 0.0)
    rows, columns = camera.shape
    return Rendering(depth.reshape(rows, columns), hits.brick.reshape(rows, columns),
                     hits.normal.reshape(rows, columns, 3))
