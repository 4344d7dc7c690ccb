"""The meshes the blocks twin's renderer draws: DUPLO bricks, the basket, spheres and tubes.

Everything is built of flat patches no larger than :data:`CELL_M` (about 7 px at 0.6 m), so that
distorting the vertices (see :mod:`factorasm.twins.blocks.rgbd`) bends straight edges by less
than 0.1 px. A brick's frame is the part model's: bottom face at z = 0, centred; its studs are
LDraw's open DUPLO studs (``stud7.dat``), at LDraw's pitch. Units are metres; normals are unit and point outward,
faces are wound counter-clockwise seen from outside.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import trimesh
from numpy.typing import NDArray

from factorasm.errors import FactorasmError
from factorasm.twins.blocks.bricks import HEIGHT_M, PITCH_M, STUDS

Array = NDArray[np.float64]

STUD_PITCH = PITCH_M
"""Stud pitch of DUPLO bricks (m): LDraw's 40 LDU, the twin's stacking geometry's (not the part
model's 15.9 mm)."""
BRICK_HEIGHT = HEIGHT_M
"""Body height of a DUPLO brick (m): bottom face at z = 0, top face at z = BRICK_HEIGHT."""
STUD_RADIUS = 0.0048
"""Outer radius of a DUPLO stud (m): 12 LDU in LDraw's stud7.dat "Stud Duplo Open"."""
STUD_HOLE_RADIUS = 0.0036
"""Radius of the hole of the open DUPLO stud (m): 9 LDU in stud7.dat."""
STUD_HEIGHT = 0.0044
"""Height of a DUPLO stud above the top face (m): stud7.dat's 4 LDU scaled 2.75 = 11 LDU."""
STUD_SECTIONS = 16
"""Sides of the stud polygons: LDraw's 4-4cylo.dat circles have 16, starting on the x axis."""
BRICK_STUDS = STUDS
"""Stud counts (along x, along y) of the brick kinds."""
BASKET_SIZE = (0.25, 0.18, 0.08)
"""Outside size (m) of the basket, an open-top box whose frame has its floor's underside at z = 0."""
BASKET_FLOOR_M = 0.006
"""Thickness of the basket's floor and walls (m): bricks in the basket rest at this height."""
CELL_M = 0.016
"""Largest edge (m) of the flat patches of bricks (about 7 px at 0.6 m)."""


class RenderError(FactorasmError, ValueError):
    """A scene that cannot be drawn (e.g. an unknown brick kind)."""


def stud_positions(kind: str) -> Array:
    """(nx ny, 3) stud base centres in the brick frame: ``((i - (nx-1)/2) p, (j - (ny-1)/2) p, BRICK_HEIGHT)``."""
    if kind not in BRICK_STUDS:
        raise RenderError(f"unknown brick kind '{kind}'; valid kinds: {', '.join(sorted(BRICK_STUDS))}")
    nx, ny = BRICK_STUDS[kind]
    i, j = np.meshgrid(np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2, indexing="ij")
    return np.stack([i.ravel() * STUD_PITCH, j.ravel() * STUD_PITCH, np.full(nx * ny, BRICK_HEIGHT)], axis=1)


class Mesh(NamedTuple):
    """Indexed triangles: positions (n, 3), unit normals (n, 3), faces (m, 3) wound counter-clockwise
    seen from outside."""

    positions: Array
    normals: Array
    faces: NDArray[np.int64]


def concat_meshes(meshes: Sequence[Mesh]) -> Mesh:
    """One mesh of all ``meshes`` (faces re-indexed)."""
    offsets = np.cumsum([0] + [len(m.positions) for m in meshes[:-1]])
    return Mesh(np.concatenate([m.positions for m in meshes]), np.concatenate([m.normals for m in meshes]),
                 np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]))


def patch_mesh(origin: Array, u: Array, v: Array, cell: float) -> Mesh:
    """Flat grid ``origin + s u + t v`` (s, t in [0, 1]) with cells of at most ``cell``; normal ``u x v``."""
    nu, nv = (max(1, int(np.ceil(np.linalg.norm(w) / cell))) for w in (u, v))
    s, t = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    positions = (origin + s[..., None] * u + t[..., None] * v).reshape(-1, 3)
    normal = np.cross(u, v) / np.linalg.norm(np.cross(u, v))
    k = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = k[:-1, :-1].ravel(), k[1:, :-1].ravel(), k[1:, 1:].ravel(), k[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return Mesh(positions, np.tile(normal, (len(positions), 1)), faces)


def box_mesh(size: Sequence[float], centre: Sequence[float], cell: float) -> Mesh:
    """Axis-aligned box of ``size`` (3,) about ``centre`` (3,), six flat-shaded patches."""
    half, c, eye = np.asarray(size) / 2, np.asarray(centre, dtype=np.float64), np.eye(3)
    patches = []
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3  # e_i x e_j = e_k
        u, v = 2 * half[i] * eye[i], 2 * half[j] * eye[j]
        for sign in (1.0, -1.0):
            origin = c + sign * half[k] * eye[k] - half[i] * eye[i] - half[j] * eye[j]
            patches.append(patch_mesh(origin, u, v, cell) if sign > 0 else patch_mesh(origin, v, u, cell))
    return concat_meshes(patches)


def tube_mesh(radius: float, z0: float, z1: float, sections: int, rings: int, inward: bool = False,
          taper: float = 1.0) -> Mesh:
    """Open wall of a cylinder (or, with ``taper != 1``, a cone frustum) about the z axis,
    ``z0 <= z <= z1``, radius ``radius`` at ``z0`` and ``taper * radius`` at ``z1``; normals outward
    (inward if asked), ``(cos a, sin a, -(taper - 1) radius / (z1 - z0))`` normalised."""
    angle, z = np.meshgrid(np.linspace(0, 2 * np.pi, sections + 1), np.linspace(z0, z1, rings + 1), indexing="ij")
    r = radius * (1 + (taper - 1) * (z - z0) / (z1 - z0))
    positions = np.stack([r * np.cos(angle), r * np.sin(angle), z], -1).reshape(-1, 3)
    slope = np.full_like(angle, -(taper - 1) * radius / (z1 - z0))
    normals = np.stack([np.cos(angle), np.sin(angle), slope], -1).reshape(-1, 3)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    k = np.arange(len(positions)).reshape(sections + 1, rings + 1)
    a, b, c, d = k[:-1, :-1].ravel(), k[1:, :-1].ravel(), k[1:, 1:].ravel(), k[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return Mesh(positions, -normals, faces[:, ::-1]) if inward else Mesh(positions, normals, faces)


def ring_mesh(inner: float, outer: float, z: float, sections: int) -> Mesh:
    """Flat annulus ``inner <= r <= outer`` at height ``z``, normal +z."""
    angle = np.linspace(0, 2 * np.pi, sections + 1)
    circle = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], 1)
    positions = np.concatenate([circle * inner, circle * outer]) + [0.0, 0.0, z]
    a, b = np.arange(sections), np.arange(sections) + sections + 1
    faces = np.concatenate([np.stack([a, b, b + 1], 1), np.stack([a, b + 1, a + 1], 1)])
    return Mesh(positions, np.tile([0.0, 0.0, 1.0], (len(positions), 1)), faces)


def brick_mesh(kind: str) -> Mesh:
    """A DUPLO brick in its frame: solid body ``|x| <= nx p / 2, |y| <= ny p / 2, 0 <= z <= BRICK_HEIGHT``
    and open studs (outer wall, hole wall, rim) on :func:`stud_positions`; the hole's floor is the top face."""
    studs = stud_positions(kind)
    nx, ny = BRICK_STUDS[kind]
    parts = [box_mesh((nx * STUD_PITCH, ny * STUD_PITCH, BRICK_HEIGHT), (0, 0, BRICK_HEIGHT / 2), CELL_M)]
    top = BRICK_HEIGHT + STUD_HEIGHT
    stud = concat_meshes([tube_mesh(STUD_RADIUS, BRICK_HEIGHT, top, STUD_SECTIONS, 1),
                          tube_mesh(STUD_HOLE_RADIUS, BRICK_HEIGHT, top, STUD_SECTIONS, 1, inward=True),
                          ring_mesh(STUD_HOLE_RADIUS, STUD_RADIUS, top, STUD_SECTIONS)])
    for x, y, _ in studs:
        parts.append(stud._replace(positions=stud.positions + [x, y, 0.0]))
    return concat_meshes(parts)


def basket_mesh(wall: float = BASKET_FLOOR_M) -> Mesh:
    """Open-top box of outside size :data:`BASKET_SIZE`: a floor and four walls ``wall`` thick."""
    sx, sy, sz = BASKET_SIZE
    return concat_meshes([
        box_mesh((sx, sy, wall), (0, 0, wall / 2), 0.03),
        *(box_mesh((wall, sy, sz), (s * (sx - wall) / 2, 0, sz / 2), 0.03) for s in (-1, 1)),
        *(box_mesh((sx - 2 * wall, wall, sz), (0, s * (sy - wall) / 2, sz / 2), 0.03) for s in (-1, 1)),
    ])


def sphere_mesh(subdivisions: int) -> Mesh:
    """Unit icosphere (``20 * 4^subdivisions`` faces), normals = positions."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    return Mesh(np.asarray(sphere.vertices), np.asarray(sphere.vertices), np.asarray(sphere.faces))
