"""The overhead RGB-D camera of the DUPLO block-building study, rendered for the synthetic twin.

A PrimeSense Carmine (320 x 240) looks straight down at a table; this module renders what it
sees: bricks, the builder's hands and forearms, a basket, and a textured table, as *ideal*
images (no sensor noise). :mod:`factorasm.twins.blocks.structured_light` turns them into what
the sensor records. It is the simulator's renderer, independent of any observation factor.

Frames and units: metres, radians; poses are (4, 4) ``T_world_X``; the table is the plane
``z = 0`` of the world, z up; camera frames use OpenCV axes (x right, y down, z forward).

Camera model (OpenCV's): a camera-frame point ``(X, Y, Z)`` has normalised coordinates
``(x, y) = (X / Z, Y / Z)``, ``r^2 = x^2 + y^2``, is distorted to
``x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)`` (and ``y_d``
likewise with p1 and p2 swapped) and lands at pixel ``(fx x_d + cx, fy y_d + cy)``, pixel
centres at integers. Distortion is applied to every vertex in the vertex shader, on meshes
tessellated finely enough (edges of at most about 12 px) that the images of straight edges,
which the rasteriser keeps straight, bend by less than 0.1 px for the default camera (0.03 px on
bricks). So each output pixel samples the scene along its own distorted ray, where
``cv2.projectPoints`` places points, and depth and instance labels are sampled at the pixel
centres. (Rendering a pinhole image and warping it with nearest-neighbour lookups would move the
samples by up to half a pixel: for a brick near an image corner, 6 to 9 % of its pixels would then
land on the wrong side of a stud rim, 4.4 mm off in depth.) The table alone has coarser cells
(5 cm, for speed): its texture may sit up to about 1 px off near the image corners, while its
depth and label stay exact (for a camera parallel to it its depth is constant). Beyond the radius
where ``r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` stops increasing (far outside the image) the model
would fold back, so there the radial factor is held at its value at that radius.

Shading (linear RGB): hemispherical ambient light plus two point lights on the ceiling that
stand for the room's overhead area light; Lambert diffuse plus a normalised Blinn-Phong lobe
``(s + 8) / 8 (n . h)^s`` (Blinn 1977), strong for glossy ABS, weak for skin and wood; the table
albedo carries a fixed procedural wood-grain texture (a deterministic hash, not a random draw).
Colours are given as sRGB in [0, 1] and converted to linear (IEC 61966-2-1) before lighting.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import NamedTuple, Self

import cv2
import moderngl
import numba
import numpy as np
import trimesh
from numpy.typing import NDArray

from factorasm.twins.blocks.bricks import HEIGHT_M, PITCH_M, STUDS
from factorasm.errors import FactorasmError

Array = NDArray[np.float64]

STUD_PITCH = PITCH_M
"""Stud pitch of DUPLO bricks (m), as in models/duplo_blocks.toml (the twin's stacking geometry's)."""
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
BASKET_COLOR = (0.30, 0.20, 0.13)
"""sRGB colour of the basket (dark brown)."""

TABLE_ID, BASKET_ID, HAND_ID = -1, -2, -3
"""Instance-buffer labels of the table (also background), the basket, and hands with forearms."""

_CELL_M = 0.016  # largest edge of the flat patches of bricks (about 7 px at 0.6 m)
_TABLE_CELL_M, _TABLE_MARGIN_M, _TABLE_HALF_M = 0.05, 0.03, 2.0  # cell, margin about the view, half-size if unbounded
_ID_OFFSET = 4  # instance labels are stored as label + 4, so that a cleared 0 means "nothing" (see _unpack)
_MATERIALS = {  # (Blinn-Phong strength, exponent, textured)
    "abs": (0.06, 60.0, 0.0), "skin": (0.05, 12.0, 0.0), "table": (0.04, 20.0, 1.0), "basket": (0.03, 30.0, 0.0),
}


class RenderError(FactorasmError, ValueError):
    """A scene that cannot be drawn (e.g. an unknown brick kind)."""


def _overhead_pose() -> Array:
    """``T_world_camera`` of the study's camera: 0.606 m above the table, Rx(180 deg)."""
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[2, 3] = 0.606
    return pose


@dataclass(frozen=True, eq=False)
class RGBDCamera:
    """Registered RGB and depth camera: OpenCV intrinsics, distortion (k1, k2, p1, p2, k3), pose.

    Defaults are the authors' published calibration of the overhead Carmine at 320 x 240.
    """

    width: int = 320
    height: int = 240
    fx: float = 268.9
    fy: float = 269.5
    cx: float = 160.0
    cy: float = 120.0
    distortion: tuple[float, float, float, float, float] = (0.043, -0.157, 0.0, 0.0, 0.0)
    T_world_camera: Array = field(default_factory=_overhead_pose)

    def matrix(self) -> Array:
        """(3, 3) intrinsic matrix ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def pixel_rays(camera: RGBDCamera) -> Array:
    """(H, W, 2) undistorted normalised coordinates ``(x, y)`` of every pixel centre: pixel
    ``(u, v)`` sees along the camera-frame ray ``(x, y, 1)``. Inverts the distortion iteratively
    (``cv2.undistortPoints`` iterated to 1e-12); cached per set of intrinsics; read-only."""
    return _pixel_rays(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy,
                       tuple(float(k) for k in camera.distortion))


@lru_cache(maxsize=8)
def _pixel_rays(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                distortion: tuple[float, ...]) -> Array:
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    matrix = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rays = cv2.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2), matrix, np.asarray(distortion),
                               criteria=criteria).reshape(height, width, 2)
    rays.setflags(write=False)
    return rays


@dataclass(frozen=True, eq=False)
class Brick:
    """One block: ``kind`` in :data:`BRICK_STUDS`, rigid pose ``T_world_brick`` (4, 4), sRGB colour,
    and the id written to the instance buffer (0 <= id < 2^24; distractor bricks use ids >= 1000)."""

    kind: str
    pose: Array
    color: tuple[float, float, float]
    instance: int


@dataclass(frozen=True, eq=False)
class Hand:
    """One of the builder's hands with its forearm.

    ``pose`` is ``T_world_hand`` (4, 4): origin at the palm centre, z the palm normal (pointing
    down, towards what it grasps), x towards the fingers. ``elbow`` (3,) is the world point the
    forearm runs to; ``grip`` in [0, 1] curls the fingers from flat (0) to closed around a block
    (1); ``skin`` is sRGB. ``right`` says which hand it is: a right hand's thumb is on its -y side.
    """

    pose: Array
    elbow: Array
    grip: float
    skin: tuple[float, float, float]
    right: bool = True


@dataclass(frozen=True, eq=False)
class Scene:
    """What is in view at one instant; ``basket`` is the (4, 4) pose of the basket or None."""

    bricks: Sequence[Brick]
    hands: Sequence[Hand] = ()
    basket: Array | None = None


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """Ideal images in the distorted camera image (float64 unless stated).

    ``rgb`` (H, W, 3) *linear* RGB radiance, about [0, 1] (specular highlights may exceed 1);
    ``depth_m`` (H, W) camera-frame z in metres, 0 where nothing is drawn; ``instance`` (H, W)
    int32: :data:`TABLE_ID` (also background), :data:`BASKET_ID`, :data:`HAND_ID`, or a
    :attr:`Brick.instance`; ``normal`` (H, W, 3) unit camera-frame normals facing the camera (0
    where nothing is drawn).
    """

    rgb: Array
    depth_m: Array
    instance: NDArray[np.int32]
    normal: Array

    def visible_pixels(self, instance: int) -> int:
        """Number of pixels whose instance label is ``instance``."""
        return int(np.count_nonzero(self.instance == instance))


def srgb_to_linear(color: Sequence[float] | Array) -> Array:
    """IEC 61966-2-1 decoding: ``c / 12.92`` for ``c <= 0.04045``, else ``((c + 0.055) / 1.055)^2.4``."""
    c = np.asarray(color, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def stud_positions(kind: str) -> Array:
    """(nx ny, 3) stud base centres in the brick frame: ``((i - (nx-1)/2) p, (j - (ny-1)/2) p, BRICK_HEIGHT)``."""
    if kind not in BRICK_STUDS:
        raise RenderError(f"unknown brick kind '{kind}'; valid kinds: {', '.join(sorted(BRICK_STUDS))}")
    nx, ny = BRICK_STUDS[kind]
    i, j = np.meshgrid(np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2, indexing="ij")
    return np.stack([i.ravel() * STUD_PITCH, j.ravel() * STUD_PITCH, np.full(nx * ny, BRICK_HEIGHT)], axis=1)


# --- meshes ---------------------------------------------------------------------------------------------

class Mesh(NamedTuple):
    """Indexed triangles: positions (n, 3), unit normals (n, 3), faces (m, 3) wound counter-clockwise
    seen from outside."""

    positions: Array
    normals: Array
    faces: NDArray[np.int64]


def _concat(meshes: Sequence[Mesh]) -> Mesh:
    """One mesh of all ``meshes`` (faces re-indexed)."""
    offsets = np.cumsum([0] + [len(m.positions) for m in meshes[:-1]])
    return Mesh(np.concatenate([m.positions for m in meshes]), np.concatenate([m.normals for m in meshes]),
                 np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]))


def _patch(origin: Array, u: Array, v: Array, cell: float) -> Mesh:
    """Flat grid ``origin + s u + t v`` (s, t in [0, 1]) with cells of at most ``cell``; normal ``u x v``."""
    nu, nv = (max(1, int(np.ceil(np.linalg.norm(w) / cell))) for w in (u, v))
    s, t = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    positions = (origin + s[..., None] * u + t[..., None] * v).reshape(-1, 3)
    normal = np.cross(u, v) / np.linalg.norm(np.cross(u, v))
    k = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = k[:-1, :-1].ravel(), k[1:, :-1].ravel(), k[1:, 1:].ravel(), k[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return Mesh(positions, np.tile(normal, (len(positions), 1)), faces)


def _box(size: Sequence[float], centre: Sequence[float], cell: float) -> Mesh:
    """Axis-aligned box of ``size`` (3,) about ``centre`` (3,), six flat-shaded patches."""
    half, c, eye = np.asarray(size) / 2, np.asarray(centre, dtype=np.float64), np.eye(3)
    patches = []
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3  # e_i x e_j = e_k
        u, v = 2 * half[i] * eye[i], 2 * half[j] * eye[j]
        for sign in (1.0, -1.0):
            origin = c + sign * half[k] * eye[k] - half[i] * eye[i] - half[j] * eye[j]
            patches.append(_patch(origin, u, v, cell) if sign > 0 else _patch(origin, v, u, cell))
    return _concat(patches)


def _tube(radius: float, z0: float, z1: float, sections: int, rings: int, inward: bool = False,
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


def _ring(inner: float, outer: float, z: float, sections: int) -> Mesh:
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
    parts = [_box((nx * STUD_PITCH, ny * STUD_PITCH, BRICK_HEIGHT), (0, 0, BRICK_HEIGHT / 2), _CELL_M)]
    top = BRICK_HEIGHT + STUD_HEIGHT
    stud = _concat([_tube(STUD_RADIUS, BRICK_HEIGHT, top, STUD_SECTIONS, 1),
                    _tube(STUD_HOLE_RADIUS, BRICK_HEIGHT, top, STUD_SECTIONS, 1, inward=True),
                    _ring(STUD_HOLE_RADIUS, STUD_RADIUS, top, STUD_SECTIONS)])
    for x, y, _ in studs:
        parts.append(stud._replace(positions=stud.positions + [x, y, 0.0]))
    return _concat(parts)


def _basket_mesh(wall: float = BASKET_FLOOR_M) -> Mesh:
    """Open-top box of outside size :data:`BASKET_SIZE`: a floor and four walls ``wall`` thick."""
    sx, sy, sz = BASKET_SIZE
    return _concat([
        _box((sx, sy, wall), (0, 0, wall / 2), 0.03),
        *(_box((wall, sy, sz), (s * (sx - wall) / 2, 0, sz / 2), 0.03) for s in (-1, 1)),
        *(_box((sx - 2 * wall, wall, sz), (0, s * (sy - wall) / 2, sz / 2), 0.03) for s in (-1, 1)),
    ])


def _sphere_mesh(subdivisions: int) -> Mesh:
    """Unit icosphere (``20 * 4^subdivisions`` faces), normals = positions."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    return Mesh(np.asarray(sphere.vertices), np.asarray(sphere.vertices), np.asarray(sphere.faces))


def _table_extent(camera: RGBDCamera) -> tuple[Array, Array]:
    """(2,) lower and upper x, y corners of the part of the plane z = 0 the camera sees (the
    border pixels' rays met with the plane), widened by a margin; +-2 m when a ray misses the plane."""
    rays = pixel_rays(camera)
    border = np.concatenate([rays[0], rays[-1], rays[:, 0], rays[:, -1]])
    directions = np.concatenate([border, np.ones((len(border), 1))], 1) @ camera.T_world_camera[:3, :3].T
    centre = camera.T_world_camera[:3, 3]
    reach = -centre[2] / np.where(directions[:, 2] < 0, directions[:, 2], np.nan)
    if centre[2] <= 0 or not np.all(np.isfinite(reach)):
        return np.full(2, -_TABLE_HALF_M), np.full(2, _TABLE_HALF_M)
    ground = centre[:2] + reach[:, None] * directions[:, :2]
    return ground.min(axis=0) - _TABLE_MARGIN_M, ground.max(axis=0) + _TABLE_MARGIN_M


def _meshes(camera: RGBDCamera) -> dict[str, Mesh]:
    """Every mesh the renderer instances, in drawing order (what is usually nearer first): the unit
    ``finger`` tube, spheres (a coarse ``joint`` for knuckles, ``ball`` for palms and forearm ends),
    the tapered unit ``forearm`` tube (radius 1 to ELBOW/WRIST radius, z in [0, 1]), bricks, basket,
    and the table (the part ``camera`` sees)."""
    low, high = _table_extent(camera)
    table = _patch(np.array([low[0], low[1], 0.0]), np.array([high[0] - low[0], 0.0, 0.0]),
                   np.array([0.0, high[1] - low[1], 0.0]), _TABLE_CELL_M)
    return {"finger": _tube(1.0, 0.0, 1.0, 12, 2), "joint": _sphere_mesh(1), "ball": _sphere_mesh(2),
            "forearm": _tube(1.0, 0.0, 1.0, 16, 24, taper=ELBOW_RADIUS / WRIST_RADIUS),
            **{kind: brick_mesh(kind) for kind in BRICK_STUDS}, "basket": _basket_mesh(), "table": table}


# --- hands ----------------------------------------------------------------------------------------------

_PALM_HALF = (0.045, 0.040, 0.015)  # semi-axes of the palm ellipsoid: 9 x 8 x 3 cm
_FINGER_BASES = np.array([  # hand frame, y on the thumb's side positive: index, middle, ring, little, thumb
    [0.030, 0.027, 0.0], [0.038, 0.009, 0.0], [0.037, -0.009, 0.0], [0.029, -0.027, 0.0], [0.005, 0.035, 0.008]])
"""Finger bases just inside the palm ellipsoid's rim (its x extent at y = 0.027 is 0.033 m)."""
_PHALANX_LENGTHS = np.array([
    [0.040, 0.024, 0.020], [0.045, 0.028, 0.021], [0.042, 0.026, 0.020], [0.034, 0.020, 0.018], [0.038, 0.030, 0.025]])
_FINGER_RADII = np.array([0.0095, 0.0098, 0.0092, 0.0082, 0.0105])
_TAPER = np.array([1.0, 0.92, 0.85])  # radius of each phalanx relative to its finger's
_YAW_OPEN = np.array([0.12, 0.04, -0.04, -0.12, 0.90])  # splay (rad) from x towards the thumb's side at grip 0
_YAW_CLOSE = np.array([-0.084, -0.028, 0.028, 0.084, -0.60])  # change of splay from grip 0 to 1
_FLEX_OPEN = np.array([[0.08] * 3] * 4 + [[0.25, 0.15, 0.15]])  # joint angles (rad) at grip 0
_FLEX_CLOSE = np.array([[1.25, 1.45, 0.90]] * 4 + [[0.60, 0.50, 0.50]])  # change from grip 0 to 1
_WRIST = (-0.07, 0.0, -0.004)  # start of the forearm's axis, hand frame
WRIST_RADIUS, ELBOW_RADIUS = 0.025, 0.035
"""Radii (m) of the forearm, a capsule tapering from the wrist to the elbow."""


class HandPrimitives(NamedTuple):
    """A hand as primitives, in world coordinates.

    ``palm`` (4, 4) maps the unit sphere onto the palm ellipsoid (``T_world_hand diag(a, b, c, 1)``);
    ``joints`` (5, 4, 3) are the joints of the index, middle, ring and little fingers and the
    thumb, base first (phalanx ``i`` of finger ``f`` is a capsule from ``joints[f, i]`` to
    ``joints[f, i + 1]`` of radius ``radii[f, i]``, (5, 3)); the forearm is a capsule from
    ``wrist`` (3,) to ``elbow`` (3,) whose radius tapers from :data:`WRIST_RADIUS` to :data:`ELBOW_RADIUS`.
    """

    palm: Array
    joints: Array
    radii: Array
    wrist: Array
    elbow: Array


def hand_primitives(hand: Hand) -> HandPrimitives:
    """The palm, fingers and forearm of ``hand``.

    With ``g = clip(grip, 0, 1)``, finger ``f`` leaves its base with yaw ``psi_f`` (from x towards
    the thumb's side) and bends towards +z (the palm side) at each joint by ``theta_fi``, both
    linear in ``g``; phalanx ``i`` points along ``(cos a cos psi, cos a sin psi, sin a)``, ``a`` the
    sum of the first ``i + 1`` joint angles. At ``g = 1`` the fingers curl by about 75, 90 and 55 deg.
    """
    g = float(np.clip(hand.grip, 0.0, 1.0))
    side = np.array([1.0, -1.0 if hand.right else 1.0, 1.0])  # mirror y for a right hand (thumb on -y)
    yaw = (_YAW_OPEN + g * _YAW_CLOSE)[:, None] * side[1]
    angles = np.cumsum(_FLEX_OPEN + g * _FLEX_CLOSE, axis=1)
    steps = np.stack([np.cos(angles) * np.cos(yaw), np.cos(angles) * np.sin(yaw), np.sin(angles)], -1)
    joints = np.concatenate([_FINGER_BASES[:, None] * side, steps * _PHALANX_LENGTHS[..., None]], axis=1)
    rotation, origin = hand.pose[:3, :3], hand.pose[:3, 3]
    return HandPrimitives(hand.pose @ np.diag([*_PALM_HALF, 1.0]), np.cumsum(joints, axis=1) @ rotation.T + origin,
                          _FINGER_RADII[:, None] * _TAPER, origin + rotation @ np.asarray(_WRIST),
                          np.asarray(hand.elbow, dtype=np.float64))


def _tube_matrices(starts: Array, ends: Array, radii: Array) -> Array:
    """(n, 4, 4) affine maps of the unit tube (radius 1, z in [0, 1]) onto the cylinders from
    ``starts`` (n, 3) to ``ends`` (n, 3) of ``radii`` (n,): columns ``r x, r y, end - start, start``
    with ``(x, y, z)`` orthonormal and ``z`` along the axis."""
    axes = ends - starts
    z = axes / np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-9)
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    matrices = np.zeros((len(starts), 4, 4))
    matrices[:, :3, 0], matrices[:, :3, 1] = x * radii[:, None], np.cross(z, x) * radii[:, None]
    matrices[:, :3, 2], matrices[:, :3, 3], matrices[:, 3, 3] = axes, starts, 1.0
    return matrices


def _sphere_matrices(centres: Array, radii: Array) -> Array:
    """(n, 4, 4) maps of the unit sphere onto spheres of ``radii`` (n,) about ``centres`` (n, 3)."""
    matrices = np.zeros((len(centres), 4, 4))
    matrices[:, [0, 1, 2], [0, 1, 2]] = radii[:, None]
    matrices[:, :3, 3], matrices[:, 3, 3] = centres, 1.0
    return matrices


# --- GPU side -------------------------------------------------------------------------------------------

_VERTEX_SHADER = """
#version 330
uniform mat4 u_view;          // T_camera_world
uniform vec4 u_intrinsics;    // fx, fy, cx, cy
uniform vec4 u_radial;        // k1, k2, k3, r^2 beyond which the radial factor is held
uniform vec2 u_tangential;    // p1, p2
uniform vec2 u_size;          // width, height (px)
uniform vec2 u_clip;          // near, far (m)
in vec3 in_position;
in vec3 in_normal;
in mat4 in_model;
in vec3 in_albedo;
in vec4 in_material;          // specular strength, exponent, stored label, textured
out vec3 v_world;
out vec3 v_normal;
out float v_depth;
flat out vec3 v_albedo;
flat out vec4 v_material;

vec2 distort(vec2 p) {
    float r2 = dot(p, p);
    float s = r2 > u_radial.w ? sqrt(u_radial.w / r2) : 1.0;
    vec2 q = p * s;
    float q2 = r2 * s * s;
    float radial = 1.0 + q2 * (u_radial.x + q2 * (u_radial.y + q2 * u_radial.z));
    vec2 tangential = vec2(2.0 * u_tangential.x * q.x * q.y + u_tangential.y * (q2 + 2.0 * q.x * q.x),
                           u_tangential.x * (q2 + 2.0 * q.y * q.y) + 2.0 * u_tangential.y * q.x * q.y);
    return (q * radial + tangential) / s;
}

void main() {
    vec4 world = in_model * vec4(in_position, 1.0);
    vec3 c = (u_view * world).xyz;
    vec2 pixel = u_intrinsics.xy * distort(c.xy / max(c.z, 1e-6)) + u_intrinsics.zw;
    vec2 ndc = 2.0 * (pixel + 0.5) / u_size - 1.0;   // row v of the image is row v of the framebuffer
    float n = u_clip.x, f = u_clip.y;
    gl_Position = vec4(ndc * c.z, (f + n) / (f - n) * c.z - 2.0 * f * n / (f - n), c.z);
    v_world = world.xyz;
    mat3 m = mat3(in_model);      // orthogonal columns: its inverse transpose is m diag(1 / |m_i|^2)
    v_normal = m * (in_normal / vec3(dot(m[0], m[0]), dot(m[1], m[1]), dot(m[2], m[2])));
    v_depth = c.z;
    v_albedo = in_albedo;
    v_material = in_material;
}
"""

_FRAGMENT_SHADER = """
#version 330
uniform vec3 u_eye;               // camera centre (world)
uniform mat3 u_view_rotation;     // R_camera_world
uniform vec3 u_light_position[2];
uniform vec3 u_light_intensity[2];
uniform vec3 u_sky;
uniform vec3 u_ground;
uniform bool u_labels_only;       // instance counting: write the label, skip the shading
in vec3 v_world;
in vec3 v_normal;
in float v_depth;
flat in vec3 v_albedo;
flat in vec4 v_material;
layout(location = 0) out vec4 out_colour;
layout(location = 1) out vec4 out_geometry;

float hash(vec2 p) {              // Hoskins' sine-free hash, in [0, 1)
    vec3 q = fract(vec3(p.xyx) * 0.1031);
    q += dot(q, q.yzx + 33.33);
    return fract((q.x + q.y) * q.z);
}

float value_noise(vec2 p) {
    vec2 i = floor(p), f = fract(p), u = f * f * (3.0 - 2.0 * f);
    return mix(mix(hash(i), hash(i + vec2(1.0, 0.0)), u.x), mix(hash(i + vec2(0.0, 1.0)), hash(i + vec2(1.0)), u.x), u.y);
}

float wood(vec2 xy) {             // albedo factor, mean about 1: grain along x, blotches, speckle
    return 0.91 + 0.10 * value_noise(xy * vec2(12.0, 260.0)) + 0.06 * value_noise(xy * 7.0)
         + 0.04 * value_noise(xy * 450.0);
}

void main() {
    if (u_labels_only) {
        out_colour = vec4(0.0, 0.0, 0.0, v_material.z);
        out_geometry = vec4(0.0);
        return;
    }
    vec3 n = normalize(v_normal);
    vec3 to_eye = normalize(u_eye - v_world);
    if (dot(n, to_eye) < 0.0) n = -n;                // two-sided (the basket's walls)
    vec3 albedo = v_material.w > 0.5 ? v_albedo * wood(v_world.xy) : v_albedo;
    vec3 radiance = albedo * mix(u_ground, u_sky, 0.5 + 0.5 * n.z);
    for (int i = 0; i < 2; ++i) {
        vec3 l = u_light_position[i] - v_world;
        float d2 = dot(l, l);
        l *= inversesqrt(d2);
        float cosine = max(dot(n, l), 0.0);
        float lobe = v_material.x * (v_material.y + 8.0) / 8.0 * pow(max(dot(n, normalize(l + to_eye)), 0.0), v_material.y);
        radiance += u_light_intensity[i] / d2 * cosine * (albedo + lobe);
    }
    out_colour = vec4(radiance, v_material.z);
    out_geometry = vec4(u_view_rotation * n, v_depth);
}
"""

_LIGHTS = ((0.25, 0.15, 1.6), (-0.25, 0.15, 1.6))
"""Ceiling lights (world, m) standing for the overhead area light."""
_LIGHT_INTENSITY = 1.07
"""Per light: a white upward surface under the camera gets irradiance 0.4 from each (exposure units)."""
_SKY, _GROUND = (0.22, 0.22, 0.23), (0.06, 0.055, 0.05)
"""Hemispherical ambient for normals up and down (exposure units)."""
_CLIP = (0.02, 5.0)
COUNT_SCALE = 2
"""Instance counting renders at half the camera's resolution (occlusion shares are ratios)."""
_RECORD = "16f 3f 4f/i"
_RECORD_FLOATS = 23
_NO_ROWS = np.empty((0, _RECORD_FLOATS), dtype=np.float32)


def _radial_limit(k1: float, k2: float, k3: float) -> float:
    """Smallest ``s = r^2 > 0`` where ``d/dr [r (1 + k1 s + k2 s^2 + k3 s^3)] = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3``
    vanishes (the distortion stops being monotonic), or 1e6 when it never does."""
    roots = np.roots([7 * k3, 5 * k2, 3 * k1, 1.0]) if (k1, k2, k3) != (0.0, 0.0, 0.0) else np.array([])
    positive = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
    return min(positive, default=1e6)


def _records(models: Array, albedo: Array, material: str, label: int | Array) -> NDArray[np.float32]:
    """(n, 23) per-instance rows: the model matrix column-major, linear albedo, then
    (specular strength, exponent, label + 4, textured)."""
    n = len(models)
    strength, exponent, textured = _MATERIALS[material]
    rows = np.empty((n, _RECORD_FLOATS), dtype=np.float32)
    rows[:, :16] = np.transpose(models, (0, 2, 1)).reshape(n, 16)
    rows[:, 16:19] = albedo
    rows[:, 19:] = np.stack(np.broadcast_arrays(strength, exponent, np.asarray(label) + _ID_OFFSET, textured), -1)
    return rows


class _GpuMesh:
    """A mesh uploaded once, drawn instanced from a per-frame buffer of :func:`_records` rows."""

    def __init__(self, ctx: moderngl.Context, program: moderngl.Program, mesh: Mesh) -> None:
        self._ctx, self._program = ctx, program
        self._vertices = ctx.buffer(np.hstack([mesh.positions, mesh.normals]).astype(np.float32).tobytes())
        self._faces = ctx.buffer(mesh.faces.astype(np.int32).tobytes())
        self._capacity = 0
        self._instances: moderngl.Buffer | None = None
        self._vao: moderngl.VertexArray | None = None

    def draw(self, rows: NDArray[np.float32]) -> None:
        if len(rows) == 0:
            return
        if len(rows) > self._capacity:
            self._allocate(max(len(rows), 2 * self._capacity, 8))
        assert self._instances is not None and self._vao is not None
        self._instances.write(rows.tobytes())
        self._vao.render(moderngl.TRIANGLES, instances=len(rows))

    def _allocate(self, capacity: int) -> None:
        for resource in (self._vao, self._instances):
            if resource is not None:
                resource.release()
        self._instances = self._ctx.buffer(reserve=capacity * _RECORD_FLOATS * 4)
        self._vao = self._ctx.vertex_array(self._program, [
            (self._vertices, "3f 3f", "in_position", "in_normal"),
            (self._instances, _RECORD, "in_model", "in_albedo", "in_material"),
        ], index_buffer=self._faces, index_element_size=4)
        self._capacity = capacity


def _hand_rows(hands: Sequence[Hand]) -> dict[str, NDArray[np.float32]]:
    """Instance rows of the hands' meshes: per hand 15 ``finger`` tubes, 15 ``joint`` spheres (the
    knuckles and tips; the finger bases lie in the palm), one ``forearm`` and three ``ball`` s (palm, wrist, elbow)."""
    parts = [hand_primitives(hand) for hand in hands]
    skins = srgb_to_linear([hand.skin for hand in hands])
    joints = np.stack([p.joints for p in parts])  # (h, 5, 4, 3)
    radii = np.stack([p.radii for p in parts])  # (h, 5, 3)
    wrists, elbows = np.stack([p.wrist for p in parts]), np.stack([p.elbow for p in parts])
    balls = np.concatenate([np.stack([p.palm for p in parts]), _sphere_matrices(wrists, np.full(len(parts), WRIST_RADIUS)),
                            _sphere_matrices(elbows, np.full(len(parts), ELBOW_RADIUS))])
    return {
        "finger": _records(_tube_matrices(joints[:, :, :-1].reshape(-1, 3), joints[:, :, 1:].reshape(-1, 3),
                                          radii.reshape(-1)), np.repeat(skins, 15, axis=0), "skin", HAND_ID),
        "joint": _records(_sphere_matrices(joints[:, :, 1:].reshape(-1, 3), radii.reshape(-1)),
                          np.repeat(skins, 15, axis=0), "skin", HAND_ID),
        "forearm": _records(_tube_matrices(wrists, elbows, np.full(len(parts), WRIST_RADIUS)), skins, "skin", HAND_ID),
        "ball": _records(balls, np.tile(skins, (3, 1)), "skin", HAND_ID),
    }


@numba.njit(cache=True)
def _unpack(colour: NDArray[np.float32], geometry: NDArray[np.float32]) -> tuple[Array, Array, NDArray[np.int32], Array]:
    """The render targets, (H, W, 4) (RGB, label + 4) and (normal, z), as the fields of a
    :class:`RenderedFrame`: rgb, depth, instance (a stored 0, nothing drawn, becomes TABLE_ID), normal."""
    height, width, _ = colour.shape
    rgb, normal = np.empty((height, width, 3)), np.empty((height, width, 3))
    depth, instance = np.empty((height, width)), np.empty((height, width), dtype=np.int32)
    for i in range(height):
        for j in range(width):
            for c in range(3):
                rgb[i, j, c], normal[i, j, c] = colour[i, j, c], geometry[i, j, c]
            depth[i, j] = geometry[i, j, 3]
            stored = round(colour[i, j, 3])
            instance[i, j] = stored - _ID_OFFSET if stored > 0 else TABLE_ID
    return rgb, depth, instance, normal


class SceneRenderer:
    """Renders :class:`Scene` s as the camera sees them (see the module docstring).

    The headless OpenGL context (EGL), the shaders and every mesh are created once here; a frame
    only uploads per-instance rows (model matrix, albedo, material, label) and reads back two
    float32 RGBA targets: (linear RGB, label) and (camera-frame normal, camera z). Use as a
    context manager, or call :meth:`close`.
    """

    def __init__(self, camera: RGBDCamera, table_color: tuple[float, float, float] = (0.62, 0.55, 0.45)) -> None:
        self.camera = camera
        self._table_albedo = srgb_to_linear(table_color)
        self._ctx = moderngl.create_context(standalone=True, backend="egl")
        self._program = self._ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
        self._meshes = {name: _GpuMesh(self._ctx, self._program, mesh) for name, mesh in _meshes(camera).items()}
        size = (camera.width, camera.height)
        self._colour = self._ctx.texture(size, 4, dtype="f4")
        self._geometry = self._ctx.texture(size, 4, dtype="f4")
        self._fbo = self._ctx.framebuffer([self._colour, self._geometry], self._ctx.depth_renderbuffer(size))
        small = (camera.width // COUNT_SCALE, camera.height // COUNT_SCALE)
        self._labels = self._ctx.texture(small, 4, dtype="f4")
        self._count_fbo = self._ctx.framebuffer([self._labels, self._ctx.texture(small, 4, dtype="f4")],
                                                self._ctx.depth_renderbuffer(small))
        self._set_uniforms()

    def _set_uniforms(self) -> None:
        camera, program = self.camera, self._program
        k1, k2, p1, p2, k3 = (float(k) for k in camera.distortion)
        view = np.linalg.inv(camera.T_world_camera)
        program["u_view"].write(view.T.astype(np.float32).tobytes())
        program["u_view_rotation"].write(view[:3, :3].T.astype(np.float32).tobytes())
        program["u_intrinsics"].value = (camera.fx, camera.fy, camera.cx, camera.cy)
        program["u_radial"].value = (k1, k2, k3, _radial_limit(k1, k2, k3))
        program["u_tangential"].value = (p1, p2)
        program["u_size"].value = (camera.width, camera.height)
        program["u_clip"].value = _CLIP
        program["u_eye"].value = tuple(camera.T_world_camera[:3, 3])
        program["u_light_position"].value = _LIGHTS
        program["u_light_intensity"].value = [(_LIGHT_INTENSITY,) * 3] * len(_LIGHTS)
        program["u_sky"].value, program["u_ground"].value = _SKY, _GROUND

    def _rows(self, scene: Scene) -> dict[str, NDArray[np.float32]]:
        """Per mesh, the instance rows of ``scene``."""
        rows = {"table": _records(np.eye(4)[None], self._table_albedo, "table", TABLE_ID)}
        for kind in BRICK_STUDS:
            bricks = [b for b in scene.bricks if b.kind == kind]
            if bricks:
                rows[kind] = _records(np.stack([b.pose for b in bricks]), srgb_to_linear([b.color for b in bricks]),
                                      "abs", np.array([b.instance for b in bricks]))
        unknown = {b.kind for b in scene.bricks} - set(BRICK_STUDS)
        if unknown:
            raise RenderError(f"unknown brick kind(s) {sorted(unknown)}; valid kinds: {', '.join(sorted(BRICK_STUDS))}")
        if any(not 0 <= b.instance < 2**24 for b in scene.bricks):
            raise RenderError("brick instance ids must lie in [0, 2^24) (they travel as float32)")
        if scene.basket is not None:
            rows["basket"] = _records(np.asarray(scene.basket)[None], srgb_to_linear(BASKET_COLOR), "basket", BASKET_ID)
        if scene.hands:
            rows.update(_hand_rows(scene.hands))
        return rows

    def render(self, scene: Scene) -> RenderedFrame:
        """The ideal frame of ``scene`` (see :class:`RenderedFrame`)."""
        with self._ctx:  # make this renderer's context current (others may exist)
            self._draw(self._rows(scene), labels_only=False)
            colour, geometry = self._colour.read(), self._geometry.read()
        shape = (self.camera.height, self.camera.width, 4)
        return RenderedFrame(*_unpack(np.frombuffer(colour, dtype=np.float32).reshape(shape),
                                      np.frombuffer(geometry, dtype=np.float32).reshape(shape)))

    def instance_counts(self, scene: Scene) -> dict[int, int]:
        """Per brick instance of ``scene``, its visible pixel count at ``1 / COUNT_SCALE`` of the
        resolution (one count per ``COUNT_SCALE x COUNT_SCALE`` block of pixels): the same
        geometry as :meth:`render` (the table and basket left out: they hide no brick above
        them), drawn without shading into a smaller target, for occlusion statistics."""
        rows = {name: r for name, r in self._rows(scene).items() if name not in ("table", "basket")}
        with self._ctx:
            self._draw(rows, labels_only=True, target=self._count_fbo)
            colour = np.frombuffer(self._labels.read(), dtype=np.float32)[3::4]
        labels, counts = np.unique(np.round(colour).astype(np.int64) - int(_ID_OFFSET), return_counts=True)
        found = dict(zip(labels.tolist(), counts.tolist()))
        return {brick.instance: found.get(brick.instance, 0) for brick in scene.bricks}

    def _draw(self, rows: dict[str, NDArray[np.float32]], labels_only: bool,
              target: moderngl.Framebuffer | None = None) -> None:
        """Draw ``rows`` into ``target`` (the full-size frame by default); the vertex shader
        maps pixels to clip space by the camera's size, so a smaller target holds the same
        image at a lower resolution."""
        target = target or self._fbo
        self._program["u_labels_only"].value = labels_only
        target.use()
        target.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self._ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self._ctx.front_face = "cw"  # image rows run down, so the framebuffer holds GL's mirror image
        for name, mesh in self._meshes.items():  # near to far, so that early depth tests skip shading
            mesh.draw(rows.get(name, _NO_ROWS))

    def render_blurred(self, scenes: Sequence[Scene]) -> RenderedFrame:
        """Motion blur over an exposure: ``rgb`` is the mean of the linear renders of ``scenes`` (the
        sub-frame instants, in order); depth, labels and normals are those of ``scenes[len // 2]``."""
        if not scenes:
            raise RenderError("render_blurred needs at least one sub-frame scene")
        frames = [self.render(scene) for scene in scenes]
        middle = frames[len(frames) // 2]
        return replace(middle, rgb=np.mean([f.rgb for f in frames], axis=0))

    def close(self) -> None:
        """Release the OpenGL context and everything in it."""
        self._ctx.release()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def visible_without_hands(renderer: SceneRenderer, scene: Scene) -> dict[int, int]:
    """Per brick instance of ``scene``, its pixel count in a render of ``scene`` without its hands
    (the unoccluded visibility, for occlusion statistics; 0 for a brick hidden by other things)."""
    return renderer.instance_counts(replace(scene, hands=()))
