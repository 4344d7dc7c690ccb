"""The image factor's geometry (factorasm.factors.image: camera, bricks, raycast): pixel rays
that project back onto their pixels, brick shapes that match the LDraw parts library, and the
exact ray caster against depths worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.assembly import load_model
from factorasm.errors import FactorConfigError
from factorasm.factors.image import ImageCamera, ImageGeometryError, brick_shapes, cast_rays, render
from factorasm.factors.image.bricks import DUPLO_STUD, BrickShape
from factorasm.geometry.lie import so3_exp
from tests.conftest import shared_folder

OVERHEAD = np.diag([1.0, -1.0, -1.0, 1.0])  # camera z down onto the table, image y along world -y
OVERHEAD[2, 3] = 0.6


def _camera(scale: int = 1) -> ImageCamera:
    K = np.array([[268.9, 0, 160.0], [0, 269.5, 120.0], [0, 0, 1]])
    return ImageCamera(320, 240, K, np.array([0.043, -0.157, 0.001, -0.002, 0.01]), OVERHEAD, scale)


def _shapes():
    return brick_shapes(load_model("duplo_blocks"))


@pytest.mark.parametrize("scale", [1, 2, 4])
def test_every_pixel_ray_projects_back_onto_its_pixel_centre(scale: int) -> None:
    camera = _camera(scale)
    rays = camera.rays()
    assert rays.shape == (240 // scale, 320 // scale, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    back = camera.project(rays.reshape(-1, 3)).reshape(*camera.shape, 2)
    np.testing.assert_allclose(back, camera.pixel_centres(), atol=1e-6)
    # a coarse pixel's ray is the full-resolution ray through its block's centre
    assert camera.pixel_centres()[1, 2].tolist() == [2 * scale + (scale - 1) / 2, scale + (scale - 1) / 2]


def test_a_scale_that_does_not_divide_the_image_is_refused() -> None:
    with pytest.raises(FactorConfigError, match="scale 7 must divide the image size 320x240"):
        _camera(7)


def test_brick_shapes_come_from_the_model_and_match_the_ldraw_bricks() -> None:
    from factorasm.geometry.formats.ldraw import load_ldraw

    shapes = _shapes()
    assert set(shapes) == {"brick_2x2", "brick_2x4"}
    two_by_four = shapes["brick_2x4"]
    assert len(two_by_four.studs) == 8 and two_by_four.height == pytest.approx(0.0192)
    assert (two_by_four.half_x, two_by_four.half_y) == pytest.approx((2 * 0.0159, 0.0159))
    folder = shared_folder("ldraw-duplo")
    for part, shape in (("3437", shapes["brick_2x2"]), ("3011", two_by_four)):
        low, high = load_ldraw(folder / "parts" / f"{part}.dat", [folder]).bounds
        extent = high - low
        # the model's 15.9 mm pitch against LDraw's 16 mm: plan within 0.6 %, height and studs exact
        np.testing.assert_allclose(sorted(extent[:2]), sorted([2 * shape.half_x, 2 * shape.half_y]), rtol=6.5e-3)
        assert extent[2] == pytest.approx(shape.height + shape.stud_height, abs=1e-9)


def test_bad_shapes_and_stud_settings_are_typed_errors() -> None:
    with pytest.raises(ImageGeometryError, match="unknown stud setting 'stud_colour'; settings: stud_radius"):
        brick_shapes(load_model("duplo_blocks"), {"stud_colour": 1.0})
    with pytest.raises(ImageGeometryError, match="hole radius 0.005 must be below the stud radius 0.004"):
        BrickShape(0.01, 0.01, 0.02, [[0, 0]], stud_radius=0.004, stud_hole_radius=0.005)
    with pytest.raises(ImageGeometryError, match="part type 'leg' has no contacts of kind 'stud'"):
        brick_shapes(_ModelWithoutStuds())


class _ModelWithoutStuds:
    """What brick_shapes reads of a model: one part type with no contacts."""

    class _Type:
        contact_names = ()

    part_types = {"leg": _Type()}


def _flat(x: float = 0.0, y: float = 0.0, yaw: float = 0.0, z: float = 0.0) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = so3_exp(np.array([0.0, 0.0, yaw]))
    pose[:3, 3] = [x, y, z]
    return pose


def test_rays_straight_down_hit_the_top_face_the_stud_rings_and_the_hole_floors() -> None:
    shape = _shapes()["brick_2x2"]
    down = np.array([[0.0, 0.0, -1.0]] * 4)
    stud = shape.studs[0]
    origins_xy = np.array([[0.0, 0.0],  # between the four studs: the top face
                           stud + [0.5 * (DUPLO_STUD["stud_radius"] + DUPLO_STUD["stud_hole_radius"]), 0],  # ring
                           stud,  # down the stud's axis: the hole's floor, the top face again
                           [0.03, 0.0]])  # beside the brick: nothing
    for (x, y), expected in zip(origins_xy, [0.6 - 0.0192, 0.6 - 0.0192 - 0.0044, 0.6 - 0.0192, np.inf]):
        hits = cast_rays(np.array([x, y, 0.6]), down[:1], [(shape, _flat())])
        assert hits.distance[0] == pytest.approx(expected, abs=1e-12)
        if np.isfinite(expected):
            np.testing.assert_allclose(hits.normal[0], [0, 0, 1], atol=1e-12)
        else:
            assert hits.brick[0] == -1


def test_horizontal_rays_hit_the_body_and_a_studs_outer_wall_where_worked_out() -> None:
    shape = _shapes()["brick_2x4"]
    pose = _flat(0.1, 0.05, yaw=np.pi / 2)  # turned a quarter: its long side along world y
    to_minus_x = np.array([[-1.0, 0.0, 0.0]])
    body = cast_rays(np.array([0.3, 0.05, 0.01]), to_minus_x, [(shape, pose)])
    assert body.distance[0] == pytest.approx(0.3 - (0.1 + shape.half_y), abs=1e-12)
    np.testing.assert_allclose(body.normal[0], [1, 0, 0], atol=1e-12)
    stud_world = pose[:3, :3] @ np.r_[shape.studs[0], 0] + pose[:3, 3]
    level = shape.height + shape.stud_height / 2
    wall = cast_rays(np.array([0.3, stud_world[1], level]), to_minus_x, [(shape, pose)])
    assert wall.distance[0] == pytest.approx(0.3 - stud_world[0] - shape.stud_radius, abs=1e-12)
    np.testing.assert_allclose(wall.normal[0], [1, 0, 0], atol=1e-12)


def test_a_slanted_ray_into_a_stud_hole_stops_at_the_hole_wall() -> None:
    shape = _shapes()["brick_2x2"]
    stud = shape.studs[0]
    r, top = shape.stud_hole_radius, shape.height + shape.stud_height
    # enters the hole at its axis at the rim's height, heading 45 degrees down towards +x:
    # it meets the hole's wall after r horizontally, r lower (above the floor: 3.6 < 4.4 mm)
    direction = np.array([[1.0, 0.0, -1.0]]) / np.sqrt(2)
    start = np.array([stud[0] - 0.01, stud[1], top + 0.01])
    hits = cast_rays(start, direction, [(shape, _flat())])
    assert hits.distance[0] == pytest.approx(np.sqrt(2) * (0.01 + r), abs=1e-12)
    np.testing.assert_allclose(hits.normal[0], [-1, 0, 0], atol=1e-12)


def test_the_nearer_of_two_stacked_bricks_is_hit_and_the_depth_image_is_z() -> None:
    shapes = _shapes()
    lower, upper = (shapes["brick_2x4"], _flat()), (shapes["brick_2x2"], _flat(z=0.0192))
    camera = _camera(4)
    image = render(camera, [lower, upper])
    centre = image.brick[camera.shape[0] // 2, camera.shape[1] // 2]
    assert centre == 1 and set(np.unique(image.brick)) == {-1, 0, 1}
    rays = camera.rays()
    seen = image.brick >= 0
    # depth is camera z: rays through the top face of the upper brick all read 0.6 - 2 h
    top_face = (image.brick == 1) & (np.abs(image.normal[..., 2] - 1) < 1e-12)
    assert top_face.sum() > 10 and seen.sum() > top_face.sum()
    depths = image.depth[top_face]
    assert np.all((np.abs(depths - (0.6 - 0.0384)) < 1e-12) | (np.abs(depths - (0.6 - 0.0384 - 0.0044)) < 1e-12))
    assert np.all(image.depth[~seen] == 0) and np.all(rays[..., 2] > 0)


def test_the_skin_mask_removes_a_synthetic_hand_and_no_brick_colour() -> None:
    from factorasm.factors.image.skin import skin_mask

    model = load_model("duplo_blocks")
    image = np.zeros((60, 80, 3), dtype=np.uint8)
    for k, colour in enumerate(sorted(set(model.part_colors.values()))):  # four brick-coloured bands
        image[:, 20 * k: 20 * (k + 1)] = np.round(np.array(colour) * 255)  # sRGB in [0, 1]
    assert not skin_mask(image).any()  # the control: bricks alone are no skin
    rows, columns = np.mgrid[:60, :80]
    hand = (rows - 30) ** 2 + (columns - 40) ** 2 <= 12 ** 2
    for tone in ([224, 172, 140], [141, 85, 36], [255, 219, 172]):  # light, dark and pale skin
        shown = image.copy()
        shown[hand] = tone
        mask = skin_mask(shown, grow=0)
        assert (mask == hand).all(), tone
        grown = skin_mask(shown, grow=2)
        assert grown[hand].all() and grown.sum() > hand.sum() and not grown[:, :10].any()
    with pytest.raises(ImageGeometryError, match=r"image must be an \(H, W, 3\) uint8 RGB array, got shape "
                                                 r"\(60, 80, 3\) float64"):
        skin_mask(image.astype(np.float64))


def test_the_skin_mask_that_knows_the_brick_colours_keeps_a_lit_red_brick_and_the_hand() -> None:
    from factorasm.factors.image.skin import colour_hue, skin_mask

    model = load_model("duplo_blocks")
    hues = sorted({colour_hue(colour) for colour in model.part_colors.values()})
    image = np.zeros((40, 80, 3), dtype=np.uint8)
    image[:, :40] = [240, 160, 158]  # a red brick in highlight, as the twin's held bricks look
    image[:, 40:] = [141, 85, 36]  # dark skin
    assert skin_mask(image, grow=0).all()  # the control: the YCbCr box alone takes the brick
    knowing = skin_mask(image, grow=0, brick_hues=hues)
    assert not knowing[:, :40].any() and knowing[:, 40:].all()
    assert abs(colour_hue((0.788235294117647, 0.10196078431372549, 0.03529411764705882)) - 5.3) < 1.5  # (26 - 9) / (201 - 9) 60 deg


def test_the_table_plane_is_found_under_bricks_and_its_absence_is_an_error() -> None:
    from factorasm.factors.image.table import above_table, fit_table

    camera = _camera(4)
    tilted = np.eye(4)
    tilted[:3, :3] = so3_exp(np.array([0.03, -0.02, 0.0]))  # a loosely calibrated camera: the table tilts
    tilted = OVERHEAD @ tilted
    shapes = _shapes()
    bricks = [(shapes["brick_2x4"], _flat(0.02, 0.01, 0.4)), (shapes["brick_2x2"], _flat(-0.05, 0.03))]
    tilted_camera = ImageCamera(camera.width, camera.height, camera.K, camera.distortion, tilted, 4)
    bricks_image = render(tilted_camera, bricks)
    rays = tilted_camera.rays()
    # the table z = 0 seen by the tilted camera: depth along each ray to the plane, as camera z
    origin, directions = tilted[:3, 3], rays @ tilted[:3, :3].T
    table_depth = (-origin[2] / directions[..., 2]) * rays[..., 2]
    depth = np.where(bricks_image.brick >= 0, bricks_image.depth, table_depth)
    depth[::7, ::5] = 0.0  # holes: no reading
    table = fit_table(tilted_camera, depth, seed=3)
    expected_normal = tilted[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # world up in the camera frame
    assert np.degrees(np.arccos(min(1.0, table.normal @ expected_normal))) < 0.01
    assert table.offset == pytest.approx(expected_normal @ (tilted[:3, :3].T @ -origin), abs=1e-6)
    above = above_table(tilted_camera, depth, table)
    np.testing.assert_array_equal(above, (bricks_image.brick >= 0) & (depth > 0))
    with pytest.raises(ImageGeometryError, match=r"the best plane holds .*% of the \d+ pixels with depth"):
        fit_table(tilted_camera, np.random.default_rng(0).uniform(0.3, 0.6, camera.shape), seed=0)


def _twin_imports(source: str) -> list[str]:
    """The modules under factorasm.twins that a module's source imports."""
    import ast

    found = []
    for node in ast.walk(ast.parse(source)):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module or ""] if isinstance(node, ast.ImportFrom) else []
        found += [name for name in names if name.startswith("factorasm.twins")]
    return found


def test_the_image_factor_imports_nothing_of_the_twins_renderer_or_sensor_model() -> None:
    from pathlib import Path

    import factorasm.factors.image as image

    modules = sorted(Path(image.__file__).parent.glob("*.py"))
    assert len(modules) >= 5
    assert {m.name: _twin_imports(m.read_text()) for m in modules} == {m.name: [] for m in modules}
    # the control: the scan sees an import of the twin's renderer, however it is written
    planted = "from factorasm.twins.blocks.rgbd import SceneRenderer\nimport factorasm.twins.blocks.shaders"
    assert _twin_imports(planted) == ["factorasm.twins.blocks.rgbd", "factorasm.twins.blocks.shaders"]
