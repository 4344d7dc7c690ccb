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

Shading: :mod:`factorasm.twins.blocks.shaders`; meshes: :mod:`factorasm.twins.blocks.meshes`; hands:
:mod:`factorasm.twins.blocks.hands`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Self

import cv2
import moderngl
import numba
import numpy as np
from numpy.typing import NDArray

from factorasm.twins.blocks.hands import (
    ELBOW_RADIUS,
    WRIST_RADIUS,
    Hand,
    hand_primitives,
    sphere_matrices,
    tube_matrices,
)
from factorasm.twins.blocks.meshes import (
    BRICK_STUDS,
    Mesh,
    RenderError,
    basket_mesh,
    brick_mesh,
    patch_mesh,
    sphere_mesh,
    tube_mesh,
)
from factorasm.twins.blocks.shaders import (
    FRAGMENT_SHADER,
    GROUND,
    LIGHT_INTENSITY,
    LIGHTS,
    MATERIALS,
    SKY,
    VERTEX_SHADER,
)

Array = NDArray[np.float64]

BASKET_COLOR = (0.30, 0.20, 0.13)
"""sRGB colour of the basket (dark brown)."""

TABLE_ID, BASKET_ID, HAND_ID = -1, -2, -3
"""Instance-buffer labels of the table (also background), the basket, and hands with forearms."""

_TABLE_CELL_M, _TABLE_MARGIN_M, _TABLE_HALF_M = 0.05, 0.03, 2.0  # cell, margin about the view, half-size if unbounded
_ID_OFFSET = 4  # instance labels are stored as label + 4, so that a cleared 0 means "nothing" (see _unpack)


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
    table = patch_mesh(np.array([low[0], low[1], 0.0]), np.array([high[0] - low[0], 0.0, 0.0]),
                   np.array([0.0, high[1] - low[1], 0.0]), _TABLE_CELL_M)
    return {"finger": tube_mesh(1.0, 0.0, 1.0, 12, 2), "joint": sphere_mesh(1), "ball": sphere_mesh(2),
            "forearm": tube_mesh(1.0, 0.0, 1.0, 16, 24, taper=ELBOW_RADIUS / WRIST_RADIUS),
            **{kind: brick_mesh(kind) for kind in BRICK_STUDS}, "basket": basket_mesh(), "table": table}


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
    strength, exponent, textured = MATERIALS[material]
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
    balls = np.concatenate([np.stack([p.palm for p in parts]), sphere_matrices(wrists, np.full(len(parts), WRIST_RADIUS)),
                            sphere_matrices(elbows, np.full(len(parts), ELBOW_RADIUS))])
    return {
        "finger": _records(tube_matrices(joints[:, :, :-1].reshape(-1, 3), joints[:, :, 1:].reshape(-1, 3),
                                          radii.reshape(-1)), np.repeat(skins, 15, axis=0), "skin", HAND_ID),
        "joint": _records(sphere_matrices(joints[:, :, 1:].reshape(-1, 3), radii.reshape(-1)),
                          np.repeat(skins, 15, axis=0), "skin", HAND_ID),
        "forearm": _records(tube_matrices(wrists, elbows, np.full(len(parts), WRIST_RADIUS)), skins, "skin", HAND_ID),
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
        self._program = self._ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=FRAGMENT_SHADER)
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
        program["u_light_position"].value = LIGHTS
        program["u_light_intensity"].value = [(LIGHT_INTENSITY,) * 3] * len(LIGHTS)
        program["u_sky"].value, program["u_ground"].value = SKY, GROUND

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
