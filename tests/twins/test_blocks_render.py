"""The DUPLO blocks twin's RGB-D renderer (factorasm.twins.blocks.rgbd) and sensor (structured_light).

Geometry is checked against the LDraw parts library's bricks 3437 (2x2) and 3011 (2x4), ray-cast
here through the distorted pixels (../shared/data/ldraw-duplo; those tests skip when absent);
projection against ``cv2.projectPoints``; the sensor against the structured-light model it states.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import cv2
import numpy as np
import pytest

from factorasm.assembly import load_model
from factorasm.twins.blocks.hands import Hand
from factorasm.twins.blocks.meshes import (
    BRICK_HEIGHT,
    BRICK_STUDS,
    STUD_HEIGHT,
    STUD_HOLE_RADIUS,
    STUD_PITCH,
    STUD_RADIUS,
    STUD_SECTIONS,
    stud_positions,
)
from factorasm.twins.blocks.rgbd import (
    COUNT_SCALE,
    HAND_ID,
    Brick,
    RGBDCamera,
    Scene,
    SceneRenderer,
    pixel_rays,
    visible_without_hands,
)
from factorasm.twins.blocks.structured_light import SensorEffects, sense
from factorasm.geometry import rot_z
from factorasm.geometry.formats.ldraw import load_ldraw
from tests.conftest import ROOT
from tests.twins.test_duplo_geometry import _bottom_centre, _brick, _library

RED, BLUE = (0.788, 0.102, 0.035), (0.0, 0.333, 0.749)
SKIN = (0.87, 0.67, 0.55)
QUIET = SensorEffects(edge_dropout=0.0, dark_dropout=0.0, specular_dropout=0.0)  # only shadows and quantisation


@pytest.fixture(scope="module")
def camera() -> RGBDCamera:
    return RGBDCamera()


@pytest.fixture(scope="module")
def renderer(camera: RGBDCamera) -> Iterator[SceneRenderer]:
    with SceneRenderer(camera) as scene_renderer:
        yield scene_renderer


def _pose(x: float, y: float, z: float = 0.0, turn_deg: float = 0.0) -> np.ndarray:
    pose = rot_z(np.radians(turn_deg))
    pose[:3, 3] = (x, y, z)
    return pose


def _project(camera: RGBDCamera, world: np.ndarray, distortion: bool = True) -> np.ndarray:
    """(n, 2) pixels of world points (n, 3) by OpenCV."""
    camera_world = np.linalg.inv(camera.T_world_camera)
    rvec, _ = cv2.Rodrigues(camera_world[:3, :3])
    coefficients = np.asarray(camera.distortion) if distortion else np.zeros(5)
    pixels, _ = cv2.projectPoints(world.reshape(-1, 1, 3), rvec, camera_world[:3, 3], camera.matrix(), coefficients)
    return pixels.reshape(-1, 2)


def _ray_cast(triangles: np.ndarray, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(n,) nearest hit parameter t of rays ``origin + t d`` (directions (n, 3)) with triangles
    (m, 3, 3), inf where none (Moller & Trumbore 1997, in chunks of rays)."""
    a, edge1, edge2 = triangles[:, 0], triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    nearest = np.full(len(directions), np.inf)
    for start in range(0, len(directions), 256):
        d = directions[start:start + 256, None, :]
        p = np.cross(d, edge2)
        det = np.einsum("rmk,mk->rm", p, edge1)
        inv = 1.0 / np.where(np.abs(det) > 1e-15, det, np.nan)
        s = origin - a
        u = np.einsum("rmk,mk->rm", p, s) * inv
        q = np.cross(s, edge1)
        v = np.einsum("rk,mk->rm", d[:, 0], q) * inv
        t = np.einsum("mk,mk->m", q, edge2)[None] * inv
        hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        nearest[start:start + 256] = np.where(hit, t, np.inf).min(axis=1)
    return nearest


LDRAW_PITCH = 0.016  # 40 LDU: the twin's (and so the renderer's) STUD_PITCH; the part model's is 15.9 mm


def _window_rays(camera: RGBDCamera, centre: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel columns and rows (both (2 half + 1,) * 2) of a window about ``centre`` and the world
    directions (n, 3) of their distorted rays, scaled so that the camera-frame z component is 1."""
    u, v = np.meshgrid(np.arange(int(centre[0]) - half, int(centre[0]) + half + 1),
                       np.arange(int(centre[1]) - half, int(centre[1]) + half + 1))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rays = cv2.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2).astype(np.float64), camera.matrix(),
                               np.asarray(camera.distortion), criteria=criteria).reshape(-1, 2)
    return u, v, np.concatenate([rays, np.ones((len(rays), 1))], 1) @ camera.T_world_camera[:3, :3].T


@pytest.mark.shared
@pytest.mark.parametrize(("part", "kind"), [("3437", "brick_2x2"), ("3011", "brick_2x4")])
def test_depth_of_a_brick_matches_ldraw_ray_cast(renderer: SceneRenderer, camera: RGBDCamera, part: str,
                                                 kind: str) -> None:
    """Silhouette and depth against the LDraw part ray-cast through the same distorted pixels:
    the twin draws LDraw's bricks at LDraw's own pitch (16.0 mm, not the part model's 15.9), so
    97 % of the pixels agree within 1 mm with the published geometry; scaled in plan to the part
    model's pitch (the control) they agree less, the studs' rims shifting against their holes."""
    geometry = _brick(part)
    low, high = geometry.bounds
    assert (high - low)[0] >= (high - low)[1]  # LDraw's long axis is x, as the model's: no quarter turn
    pose = _pose(0.03, -0.02, 0.0, 30.0)
    frame = renderer.render(Scene([Brick(kind, pose, RED, 7)]))
    u, v, directions = _window_rays(camera, _project(camera, pose[:3, 3][None])[0], 40)
    rendered = frame.instance[v, u] == 7
    assert frame.visible_pixels(7) == rendered.sum()  # the window holds the whole brick
    agreement = {}
    for plan_scale in (1.0, 0.0159 / LDRAW_PITCH):
        local = (geometry.triangles - _bottom_centre(geometry)) * [plan_scale, plan_scale, 1.0]  # bottom at z = 0
        world = local @ pose[:3, :3].T + pose[:3, 3]
        depth = _ray_cast(world, camera.T_world_camera[:3, 3], directions).reshape(u.shape)  # t is camera z
        ldraw = np.isfinite(depth)
        iou = (ldraw & rendered).sum() / (ldraw | rendered).sum()
        both = ldraw & rendered
        agree = np.mean(np.abs(frame.depth_m[v, u][both] - depth[both]) < 1e-3)
        assert iou > 0.95, f"plan x{plan_scale:.4f}: IoU {iou:.3f}"
        agreement[plan_scale] = agree
    assert STUD_PITCH == LDRAW_PITCH and agreement[1.0] > 0.97 and agreement[1.0] > max(agreement.values()) - 1e-12


@pytest.mark.shared
def test_stud_constants_match_ldraw_stud7() -> None:
    library = _library()
    stud = load_ldraw(library / "p" / "stud7.dat", [library])  # "Stud Duplo Open": LDraw units 0.4 mm
    radial = np.linalg.norm(stud.triangles[..., :2], axis=-1)
    assert radial.max() == pytest.approx(STUD_RADIUS, abs=1e-6)  # 12 LDU
    assert radial.min() == pytest.approx(STUD_HOLE_RADIUS, abs=1e-6)  # 9 LDU: the open stud's hole
    x, y = stud.triangles[..., :2].reshape(-1, 2).T
    assert len(np.unique(np.rint(np.degrees(np.arctan2(y, x)) * 100) % 36000)) == STUD_SECTIONS
    placements = [s for s in _brick("3437").studs if s.file == "stud7.dat"]
    scale = {round(float(s.matrix[2, 2]), 6) for s in placements}
    height = stud.bounds[1, 2] - stud.bounds[0, 2]
    assert len(scale) == 1 and height * scale.pop() == pytest.approx(STUD_HEIGHT, abs=1e-6)  # 4 LDU x 2.75
    # and so, on the brick: the studs rise STUD_HEIGHT above the top face
    body_top = _brick("3437", expand_studs=False).bounds[1, 2]
    assert _brick("3437").bounds[1, 2] - body_top == pytest.approx(STUD_HEIGHT, abs=1e-6)


@pytest.mark.parametrize("kind", sorted(BRICK_STUDS))
def test_stud_grid_is_the_part_models_at_ldraws_pitch(kind: str) -> None:
    """The twin's studs are the part model's grid, stretched in plan from its 15.9 mm pitch to
    LDraw's 16.0 mm (the model error a factor faces); the heights agree."""
    part_type = load_model(ROOT / "models" / "duplo_blocks.toml").part_types[kind]
    model = np.array(sorted(tuple(c.pose[:3, 3]) for c in part_type.contacts if c.kind == "stud"))
    twin = np.array(sorted(map(tuple, stud_positions(kind))))
    np.testing.assert_allclose(twin, model * [STUD_PITCH / 0.0159, STUD_PITCH / 0.0159, 1.0], atol=1e-12)
    assert np.abs(twin - model)[:, :2].max() > 1e-5  # not the model's own grid
    assert model[0, 2] == pytest.approx(BRICK_HEIGHT)


def test_top_face_centre_renders_where_opencv_projects_it(renderer: SceneRenderer, camera: RGBDCamera) -> None:
    pose = _pose(-0.30, 0.225, 0.0, 20.0)  # near the top-left corner, where distortion moves points most
    frame = renderer.render(Scene([Brick("brick_2x2", pose, BLUE, 3)]))
    top_depth = camera.T_world_camera[2, 3] - BRICK_HEIGHT
    rows, cols = np.nonzero((frame.instance == 3) & (np.abs(frame.depth_m - top_depth) < 5e-4))
    assert len(rows) > 50
    centroid = np.array([cols.mean(), rows.mean()])
    top_centre = (pose @ [0.0, 0.0, BRICK_HEIGHT, 1.0])[:3][None]
    assert np.linalg.norm(centroid - _project(camera, top_centre)[0]) < 1.0
    assert np.linalg.norm(centroid - _project(camera, top_centre, distortion=False)[0]) > 2.0  # distortion matters


def _table_depth(camera: RGBDCamera, effects: SensorEffects, seed: int) -> np.ndarray:
    with SceneRenderer(camera) as renderer:
        return sense(renderer.render(Scene([])), camera, effects, np.random.default_rng(seed))[1]


def test_depth_takes_values_on_the_disparity_grid(camera: RGBDCamera) -> None:
    effects = SensorEffects(disparity_noise_px=0.3)  # spread the readings over several levels
    spacing = {}
    for height in (0.606, 0.9):
        pose = camera.T_world_camera.copy()
        pose[2, 3] = height
        lifted = replace(camera, T_world_camera=pose)
        millimetres = _table_depth(lifted, effects, seed=1)
        assert np.all(millimetres > 0)
        focal_baseline = effects.ir_focal_px * effects.baseline_m
        nearest = np.rint(focal_baseline / (millimetres / 1000) / effects.disparity_step_px)
        candidates = nearest[..., None] + np.array([-1.0, 0.0, 1.0])  # steps of ~1 mm: the level is one of these
        on_grid = np.rint(1000 * focal_baseline / (candidates * effects.disparity_step_px)) == millimetres[..., None]
        assert on_grid.any(axis=-1).all()  # every reading is f b / (k step), k integer, to the millimetre
        levels = np.take_along_axis(candidates, on_grid.argmax(axis=-1)[..., None], axis=-1)[..., 0]
        assert len(np.unique(levels)) >= 4
        lowest, highest = levels.min(), levels.max()
        spread = millimetres[levels == lowest].max() - millimetres[levels == highest].max()
        spacing[height] = spread / (highest - lowest)
        expected = height**2 * effects.disparity_step_px / focal_baseline * 1000
        assert spacing[height] == pytest.approx(expected, rel=0.1)
    assert spacing[0.9] / spacing[0.606] == pytest.approx((0.9 / 0.606) ** 2, rel=0.1)
    # with the default (small) noise too, every reading of the table at 0.606 m is on the grid
    effects = SensorEffects()
    millimetres = _table_depth(camera, effects, seed=2)
    focal_baseline = effects.ir_focal_px * effects.baseline_m
    nearest = np.rint(focal_baseline / (millimetres / 1000) / effects.disparity_step_px)[..., None] + np.array([-1.0, 0.0, 1.0])
    assert (np.rint(1000 * focal_baseline / (nearest * effects.disparity_step_px)) == millimetres[..., None]).any(-1).all()


def test_a_tall_stack_casts_a_projector_shadow_away_from_the_projector(renderer: SceneRenderer,
                                                                       camera: RGBDCamera) -> None:
    stack = [Brick("brick_2x2", _pose(0.0, 0.0, k * BRICK_HEIGHT), RED, k) for k in range(6)]
    frame = renderer.render(Scene(stack))
    depth = sense(frame, camera, QUIET, np.random.default_rng(0))[1]
    top = camera.T_world_camera[2, 3] - 6 * BRICK_HEIGHT  # the top face's edge casts the shadow
    width = camera.fx * QUIET.baseline_m * (1 / top - 1 / camera.T_world_camera[2, 3])  # about 8 px
    stack_rows = np.nonzero((frame.instance >= 0).any(axis=1))[0]
    left_bands, right_bands = [], []
    for row in stack_rows[len(stack_rows) // 4: 3 * len(stack_rows) // 4]:
        columns = np.nonzero(frame.instance[row] >= 0)[0]
        left_bands.append(np.count_nonzero(depth[row, columns.min() - 15:columns.min()] == 0))
        right_bands.append(np.count_nonzero(depth[row, columns.max() + 1:columns.max() + 16] == 0))
    # the projector is at +x (image right): the shadow falls on the table left of the stack
    assert np.median(left_bands) == pytest.approx(width, abs=2.0)
    assert max(right_bands) == 0
    assert np.count_nonzero(depth == 0) < 0.02 * depth.size  # and nowhere much else


def _hand_over(x: float, y: float, height: float) -> Hand:
    pose = np.diag([1.0, -1.0, -1.0, 1.0])  # fingers along +x, palm facing down
    pose[:3, 3] = (x, y, height)
    return Hand(pose, np.array([x - 0.3, y, 0.25]), 0.5, SKIN)


def test_hands_occlude_bricks(renderer: SceneRenderer) -> None:
    bricks = [Brick("brick_2x4", _pose(0.05, 0.0), RED, 1), Brick("brick_2x2", _pose(-0.15, 0.1), BLUE, 2)]
    alone = renderer.render(Scene(bricks))
    with_hand = renderer.render(Scene(bricks, hands=[_hand_over(0.05, 0.0, 0.06)]))
    assert with_hand.visible_pixels(1) < 0.5 * alone.visible_pixels(1)
    assert with_hand.visible_pixels(2) == alone.visible_pixels(2)
    assert with_hand.visible_pixels(HAND_ID) > 1000
    hand = with_hand.instance == HAND_ID
    assert np.all(with_hand.depth_m[hand & (alone.instance == 1)] < alone.depth_m[hand & (alone.instance == 1)])
    scene = Scene(bricks, hands=[_hand_over(0.05, 0.0, 0.06)])
    unoccluded = visible_without_hands(renderer, scene)
    assert unoccluded == renderer.instance_counts(Scene(bricks))
    for instance in (1, 2):  # counted at half resolution: a quarter of the full render's pixels
        assert abs(COUNT_SCALE**2 * unoccluded[instance] - alone.visible_pixels(instance)) < 0.08 * alone.visible_pixels(instance)
    counted = renderer.instance_counts(scene)
    assert COUNT_SCALE**2 * counted[1] < 0.5 * alone.visible_pixels(1) and counted[2] == unoccluded[2]


def test_sensing_is_deterministic_per_seed(renderer: SceneRenderer, camera: RGBDCamera) -> None:
    frame = renderer.render(Scene([Brick("brick_2x4", _pose(0.0, 0.0, 0.0, 10.0), BLUE, 0)],
                                  hands=[_hand_over(0.1, -0.05, 0.08)]))
    first, again, other = (sense(frame, camera, SensorEffects(), np.random.default_rng(seed)) for seed in (5, 5, 6))
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    assert np.any(first[0] != other[0]) and np.any(first[1] != other[1])


def test_output_types_and_shapes(renderer: SceneRenderer, camera: RGBDCamera) -> None:
    scene = Scene([Brick("brick_2x2", _pose(0.1, 0.05), RED, 1000)], hands=[_hand_over(-0.05, 0.0, 0.1)],
                  basket=_pose(0.2, -0.1, 0.0, 15.0))
    frame = renderer.render(scene)
    rgb, depth = sense(frame, camera, SensorEffects(), np.random.default_rng(0))
    assert rgb.dtype == np.uint8 and rgb.shape == (240, 320, 3)
    assert depth.dtype == np.uint16 and depth.shape == (240, 320)
    assert frame.rgb.shape == (240, 320, 3) and frame.depth_m.shape == (240, 320)
    assert frame.instance.dtype == np.int32 and set(np.unique(frame.instance)) == {-3, -2, -1, 1000}
    np.testing.assert_allclose(np.linalg.norm(frame.normal, axis=-1), 1.0, atol=1e-5)
    rays = pixel_rays(camera)
    facing = frame.normal[..., 0] * rays[..., 0] + frame.normal[..., 1] * rays[..., 1] + frame.normal[..., 2]
    assert np.all(facing <= 1e-6)  # normals face the camera: against the pixel's ray (x, y, 1)


def test_motion_blur_averages_colour_and_keeps_the_middle_geometry(renderer: SceneRenderer) -> None:
    scenes = [Scene([Brick("brick_2x4", _pose(x, 0.0), RED, 4)]) for x in (-0.01, 0.0, 0.01)]
    blurred = renderer.render_blurred(scenes)
    frames = [renderer.render(scene) for scene in scenes]
    np.testing.assert_allclose(blurred.rgb, np.mean([f.rgb for f in frames], axis=0))
    np.testing.assert_array_equal(blurred.depth_m, frames[1].depth_m)
    np.testing.assert_array_equal(blurred.instance, frames[1].instance)
