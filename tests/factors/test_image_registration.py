"""The image factor's registration on synthetic frames: a component rendered at a known pose by
the exact ray caster (depth with sensor noise, shaded colours, a table, a hand) is found again,
a hypothesis one stud off scores worse than the truth, the fast footprint renderer agrees with
the exact one, and bad frames are typed errors."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, Joint, load_model
from factorasm.factors.image import ImageCamera, ImageGeometryError, brick_shapes, render
from factorasm.factors.image.anchors import colour_patches
from factorasm.factors.image.registration import (ResidualWeights, SearchSettings, base_pose, footprint,
                                                  footprint_cost, pose_params, register)
from factorasm.factors.image.keyframes import palette_of
from factorasm.factors.image.skin import colour_hue
from factorasm.factors.image.templates import component_template
from factorasm.factors.image.views import colour_feature, prepare_view, static_mask, table_frame

K = np.array([[268.9, 0.0, 160.0], [0.0, 269.5, 120.0], [0.0, 0.0, 1.0]])
DISTORTION = np.array([0.043, -0.157, 0.0, 0.0, 0.0])
OVERHEAD = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0.606], [0, 0, 0, 1]])
WOOD = np.array([196.0, 170.0, 130.0])
SKIN = np.array([224.0, 172.0, 140.0])


@pytest.fixture(scope="module")
def model():
    return load_model("duplo_blocks")


def _state(model, shift: int) -> AssemblyState:
    """blue_2x2 on red_2x4, at the red brick's left end (``shift`` 0) or one stud in (1)."""
    row = [1, 2, 3, 4]
    pairs = [(1, row[shift]), (2, row[shift + 1]), (3, row[shift] + 4), (4, row[shift + 1] + 4)]
    return AssemblyState.from_joints(model, [Joint("blue_2x2", f"anti_stud_{a}", "red_2x4", f"stud_{b}")
                                             for a, b in pairs])


def _features(model) -> dict[str, np.ndarray]:
    return {p: colour_feature(np.round(np.array(c) * 255).astype(np.uint8).reshape(1, 1, 3))[0, 0]
            for p, c in model.part_colors.items()}


def _frame(model, state: AssemblyState, T_world_base: np.ndarray, seed: int, hand: bool = True):
    """(rgb, depth, template) of a synthetic frame: the component of ``state`` at
    ``T_world_base``, the table at z = 0, optionally a hand 6 cm above the table."""
    rng = np.random.default_rng(seed)
    camera = ImageCamera(320, 240, K, DISTORTION, OVERHEAD)
    template = component_template(state, ("red_2x4", "blue_2x2"), brick_shapes(model), _features(model))
    T_camera_base = np.linalg.inv(OVERHEAD) @ T_world_base
    image = render(camera, template.placed(OVERHEAD @ T_camera_base))
    rays = camera.rays()
    table_depth = 0.606 * rays[..., 2] / -(rays @ OVERHEAD[:3, :3].T)[..., 2]
    depth = np.where(image.brick >= 0, image.depth, table_depth)
    rgb = WOOD + rng.normal(0.0, 6.0, (240, 320, 3))
    for index, part in enumerate(template.parts):
        inside = image.brick == index
        shade = 0.75 + 0.3 * np.abs(image.normal[..., 2])  # tops brighter than walls
        rgb[inside] = (np.array(model.part_colors[part]) * 255)[None] * shade[inside, None]
    if hand:
        rows, columns = np.mgrid[:240, :320]
        palm = (rows - 190) ** 2 / 30 ** 2 + (columns - 250) ** 2 / 45 ** 2 <= 1
        rgb[palm], depth[palm] = SKIN, 0.546
    depth = depth + rng.normal(0.0, 0.0007, depth.shape)
    return np.clip(np.round(rgb), 0, 255).astype(np.uint8), depth, template


def _views(model, rgb, depth, settings=SearchSettings()):
    hues = [colour_hue(c) for c in model.part_colors.values()]
    cameras = {s: ImageCamera(320, 240, K, DISTORTION, OVERHEAD, s) for s in (settings.coarse_scale,
                                                                            settings.fine_scale)}
    return (prepare_view(cameras[settings.coarse_scale], rgb, depth, hues),
            prepare_view(cameras[settings.fine_scale], rgb, depth, hues))


def _register(model, coarse, fine, template, **options):
    """:func:`register` from the coarse view's colour patches."""
    palette, part_palette = palette_of(model)
    colours = np.array([part_palette[p] for p in template.parts])
    return register(coarse, fine, template, colours, colour_patches(coarse, palette), **options)


TRUE_POSE = base_pose(np.array([0.04, -0.03, 0.0, np.radians(37.0), 0.0, 0.0]))


def _errors(found: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Millimetres between the base origins and degrees of yaw, modulo the half turn of a 2x4."""
    yaw = np.degrees(pose_params(found)[3] - pose_params(truth)[3])
    return float(1000 * np.linalg.norm(found[:3, 3] - truth[:3, 3])), float(abs((yaw + 90) % 180 - 90))


def test_registration_recovers_a_known_pose_from_a_rendered_frame(model) -> None:
    rgb, depth, template = _frame(model, _state(model, 0), TRUE_POSE, seed=1)
    grid, fine = _views(model, rgb, depth)
    scale = fine.camera.scale
    assert fine.foreground.sum() > 40 and not fine.valid[190 // scale, 250 // scale]  # the hand is masked out
    found = _register(model, grid, fine, template)
    T_world_table = OVERHEAD @ fine.T_camera_table
    millimetres, degrees = _errors(T_world_table @ found.T_table_base, TRUE_POSE)
    assert millimetres < 2.0 and degrees < 2.0, (millimetres, degrees)
    assert found.score > 0 and abs(found.params[2]) < 0.002  # on the table, explaining pixels
    # the control: the best start alone (no refinement) is off the true pose by more than the tolerance
    coarse = _register(model, grid, fine, template, refine=False)
    millimetres, degrees = _errors(T_world_table @ coarse.T_table_base, TRUE_POSE)
    assert millimetres > 2.0 or degrees > 2.0, (millimetres, degrees)


def test_a_hypothesis_one_stud_off_scores_worse_than_the_truth_on_a_clean_frame(model) -> None:
    rgb, depth, truth = _frame(model, _state(model, 0), TRUE_POSE, seed=2, hand=False)
    grid, fine = _views(model, rgb, depth)
    off = component_template(_state(model, 1), ("red_2x4", "blue_2x2"), brick_shapes(model), _features(model))
    assert truth.key != off.key
    true_score, off_score = _register(model, grid, fine, truth).score, _register(model, grid, fine, off).score
    assert true_score > off_score + 100, (true_score, off_score)
    # the control: on a frame that shows the shifted build, the order turns round
    rgb, depth, _ = _frame(model, _state(model, 1), TRUE_POSE, seed=2, hand=False)
    grid, fine = _views(model, rgb, depth)
    assert _register(model, grid, fine, off).score > _register(model, grid, fine, truth).score + 100


def test_the_fast_splat_renderer_agrees_with_the_exact_ray_caster(model) -> None:
    rgb, depth, template = _frame(model, _state(model, 1), TRUE_POSE, seed=3)
    _, fine = _views(model, rgb, depth)
    T_table_base = np.linalg.inv(fine.T_camera_table) @ np.linalg.inv(OVERHEAD) @ TRUE_POSE
    tilted = T_table_base @ base_pose(np.array([0.0, 0.0, 0.03, 0.0, np.radians(20), np.radians(-10)]))

    def agreement(pose, exact_pose):
        fast = footprint(fine, template, pose, SearchSettings.spacing_m)
        exact = render(fine.camera, template.placed(OVERHEAD @ fine.T_camera_table @ exact_pose))
        covered = np.zeros(fine.camera.shape, dtype=bool)
        covered[fast.rows, fast.columns] = True
        both = covered & (exact.brick >= 0)
        iou = both.sum() / (covered | (exact.brick >= 0)).sum()
        common = both[fast.rows, fast.columns]
        depth_error = np.abs(fast.depth[common] - exact.depth[fast.rows, fast.columns][common])
        same_part = np.mean(fast.part[common] == exact.brick[fast.rows, fast.columns][common])
        return iou, np.percentile(depth_error, [50, 90]), same_part, fast.outside

    stud = template.shapes[0].stud_height
    for pose in (T_table_base, tilted):
        iou, (median, ninetieth), same_part, outside = agreement(pose, pose)
        # studs alias: a pixel shows a ring top to one renderer and the floor beside it to the other
        assert iou > 0.9 and median < 0.0005 and ninetieth < stud + 0.0002 and same_part > 0.97 and outside == 0, \
            (iou, median, ninetieth, same_part)
    # the control: 2 mm and 10 degrees apart, the two renderers disagree beyond those tolerances
    moved = base_pose(pose_params(T_table_base) + [0.002, 0, 0, np.radians(10), 0, 0])
    iou, (median, ninetieth), same_part, _ = agreement(moved, T_table_base)
    assert iou < 0.9 or median > 0.0005 or ninetieth > stud + 0.0002 or same_part < 0.97


def test_a_template_outside_the_image_costs_each_pixel_it_would_cover(model) -> None:
    rgb, depth, template = _frame(model, _state(model, 0), TRUE_POSE, seed=4)
    _, fine = _views(model, rgb, depth)
    beyond = base_pose(np.array([0.45, 0.0, 0.0, 0.0, 0.0, 0.0]))  # the image ends 0.36 m out on the table
    cost, size = footprint_cost(fine, template, beyond, ResidualWeights())
    assert size == 0 and cost > 200 * ResidualWeights().unseen_cost
    # the control: with unseen pixels free, hiding outside the image costs nothing
    assert footprint_cost(fine, template, beyond, ResidualWeights(unseen_cost=0.0)) == (0.0, 0)


def test_bad_frames_are_typed_errors_naming_the_frame(model) -> None:
    rgb, depth, _ = _frame(model, _state(model, 0), TRUE_POSE, seed=5)
    camera = ImageCamera(320, 240, K, DISTORTION, OVERHEAD, 2)
    hues = [colour_hue(c) for c in model.part_colors.values()]
    with pytest.raises(ImageGeometryError, match=r"v007 frame 3: the RGB frame is 160x120 pixels; the dataset's "
                                                 r"camera is 320x240"):
        prepare_view(camera, rgb[::2, ::2], depth, hues, where="v007 frame 3")
    with pytest.raises(ImageGeometryError, match=r"v007 frame 3: the RGB frame must be an \(H, W, 3\) uint8"):
        prepare_view(camera, rgb.astype(np.float32), depth, hues, where="v007 frame 3")
    with pytest.raises(ImageGeometryError, match="must be in metres \\(floating point\\), got uint16"):
        prepare_view(camera, rgb, (depth * 1000).astype(np.uint16), hues, where="f")
    with pytest.raises(ImageGeometryError, match="f: the depth frame has no reading anywhere"):
        prepare_view(camera, rgb, np.zeros_like(depth), hues, where="f")
    with pytest.raises(ImageGeometryError, match="NaN, infinite or negative"):
        prepare_view(camera, rgb, np.where(depth > 0.6, np.nan, depth), hues, where="f")
    state = _state(model, 0)
    shapes = {name: shape for name, shape in brick_shapes(model).items() if name != "brick_2x2"}
    with pytest.raises(ImageGeometryError, match="part 'blue_2x2' \\(type 'brick_2x2'\\) has no brick shape"):
        component_template(state, ("red_2x4", "blue_2x2"), shapes, _features(model))
    features = {p: f for p, f in _features(model).items() if p != "red_2x4"}
    with pytest.raises(ImageGeometryError, match="part 'red_2x4' has no colour"):
        component_template(state, ("red_2x4", "blue_2x2"), brick_shapes(model), features)


def test_the_static_mask_takes_what_stays_put_and_fills_its_inside(model) -> None:
    camera = ImageCamera(320, 240, K, DISTORTION, OVERHEAD, 4)
    rays = ImageCamera(320, 240, K, DISTORTION, OVERHEAD).rays()
    table = 0.606 * rays[..., 2] / -(rays @ OVERHEAD[:3, :3].T)[..., 2]
    frames = []
    for k in range(10):
        depth = table.copy()
        depth[40:120, 20:36] = depth[40:120, 100:116] = 0.56  # the basket's walls, always there
        depth[40:56, 20:116] = depth[104:120, 20:116] = 0.56
        if k < 3:
            depth[60:100, 50:80] = 0.58  # bricks in the basket early on
        depth[150 + 5 * k: 180 + 5 * k, 200:240] = 0.55  # a hand that moves
        frames.append(depth)
    mask = static_mask(camera, frames, grow=0)
    assert mask[80 // 4, 60 // 4] and mask[45 // 4, 60 // 4]  # the basket's inside is filled, its wall kept
    assert not mask[170 // 4, 220 // 4] and not mask[10, 70]
    # the control: at a share of 0.2 the moving hand's track counts as static too
    assert static_mask(camera, frames, share=0.2, grow=0)[170 // 4, 220 // 4]


def test_the_table_frame_is_a_right_handed_frame_on_the_plane() -> None:
    from factorasm.factors.image.table import TablePlane

    normal = np.array([0.1, -0.05, -1.0])
    normal /= np.linalg.norm(normal)
    frame = table_frame(TablePlane(normal, -0.6, 1.0))
    rotation = frame[:3, :3]
    assert np.allclose(rotation.T @ rotation, np.eye(3)) and np.isclose(np.linalg.det(rotation), 1.0)
    assert np.isclose(normal @ frame[:3, 3], -0.6) and np.allclose(rotation[:, 2], normal)


def test_the_template_registration_factor_reads_cached_scores_with_a_fitted_weight(model) -> None:
    from factorasm.errors import FactorConfigError
    from factorasm.factors import make_factor
    from factorasm.factors.image.factor import ImageScoreObservations

    states = [AssemblyState.empty(model), _state(model, 0), _state(model, 1)]
    cached = ImageScoreObservations.create([str(s) for s in states], np.array([[0.0, 3000.0, 2000.0],
                                                                               [0.0, -50.0, 400.0]]))
    factor = make_factor("template_registration", {"weight": 0.002})
    scores = factor.score(cached, [states[2], states[1]])
    assert np.allclose(scores, [[4.0, 6.0], [0.8, -0.1]])
    terms = factor.linear_terms(cached, states)
    assert np.allclose(terms.terms["weight"][:, :, 0], cached.scores) and factor.linear == ("weight",)
    with pytest.raises(FactorConfigError, match="hold no score of the state"):
        factor.score(ImageScoreObservations.create([str(states[0])], np.zeros((2, 1))), states)
    with pytest.raises(FactorConfigError, match="the score of state 1 at keyframe 0 is nan"):
        ImageScoreObservations.create(["a", "b"], np.array([[0.0, np.nan]]))
    with pytest.raises(FactorConfigError, match="weight"):
        make_factor("template_registration", {"weight": -1.0})


def test_per_block_poses_find_each_shown_brick_once_with_a_covariance(model) -> None:
    from factorasm.factors.image.blocks import block_templates, detect_blocks
    from factorasm.factors.image.detections import VideoDetections
    from factorasm.factors.image.keyframes import part_features

    truth = _state(model, 0)
    rgb, depth, template = _frame(model, truth, TRUE_POSE, seed=6, hand=False)
    coarse, fine = _views(model, rgb, depth)
    palette, part_palette = palette_of(model)
    templates = block_templates(model, part_features(model))
    patches = colour_patches(coarse, palette)
    found = detect_blocks(coarse, fine, templates, part_palette, patches, OVERHEAD)
    # the other 2x2 and 2x4 of each colour fit the same patches; each pixel goes to one brick
    assert sorted(d.part for d in found) == ["blue_2x2", "red_2x4"]
    for detection in found:
        j = template.parts.index(detection.part)
        true_pose = TRUE_POSE @ template.T_base_part[j]
        assert np.linalg.norm(detection.T_world_part[:3, 3] - true_pose[:3, 3]) < 0.002
        assert np.all(np.linalg.eigvalsh(detection.covariance) > 0)
    observations = VideoDetections.create(model.part_names, [0, 1], [0, 1], [found, []], [0.0, 0.0]).observations(
        model.part_names)
    assert observations.observed.sum(axis=1).tolist() == [2, 0]
    # the control: without claiming pixels, a blue 2x4 is found on the blue 2x2's patch too
    from factorasm.factors.image.registration import floor_cost, register

    lone = register(coarse, fine, templates["blue_2x4"], np.array([part_palette["blue_2x4"]]), patches,
                    floor=floor_cost(fine, templates["blue_2x4"], ResidualWeights()))
    assert not lone.floor and lone.footprint >= 40


def test_the_pose_graph_route_scores_the_truth_above_one_stud_off_from_the_detections(model) -> None:
    from factorasm.experiments.pose_graph_route import route_factor
    from factorasm.factors.image.blocks import block_templates, detect_blocks
    from factorasm.factors.image.detections import VideoDetections
    from factorasm.factors.image.keyframes import part_features

    truth, shifted = _state(model, 0), _state(model, 1)
    rgb, depth, _ = _frame(model, truth, TRUE_POSE, seed=7, hand=False)
    coarse, fine = _views(model, rgb, depth)
    palette, part_palette = palette_of(model)
    found = detect_blocks(coarse, fine, block_templates(model, part_features(model)), part_palette,
                          colour_patches(coarse, palette), OVERHEAD)
    observations = VideoDetections.create(model.part_names, [0], [0], [found], [0.0]).observations(model.part_names)
    factor = route_factor(model)
    assert factor.symmetry == "turns"
    scores = factor.score(observations, [truth, shifted, AssemblyState.empty(model)])[0]
    # one stud off and apart both score worse (by nats: the Cauchy loss bounds a misfit brick's cost)
    assert scores[0] > scores[1] + 1 and scores[0] > scores[2]
    # the control: the frame of the shifted build turns the order round
    rgb, depth, _ = _frame(model, shifted, TRUE_POSE, seed=7, hand=False)
    coarse, fine = _views(model, rgb, depth)
    found = detect_blocks(coarse, fine, block_templates(model, part_features(model)), part_palette,
                          colour_patches(coarse, palette), OVERHEAD)
    observations = VideoDetections.create(model.part_names, [0], [0], [found], [0.0]).observations(model.part_names)
    scores = factor.score(observations, [truth, shifted])[0]
    assert scores[1] > scores[0] + 1


def test_the_image_tells_states_apart_by_colour_and_pose_not_by_stud_labels(model) -> None:
    from factorasm.factors.image.templates import state_key

    shapes = brick_shapes(model)
    left, centre, right = (state_key(_state(model, shift), shapes) for shift in (0, 1, 2))
    # the 2x2 at the 2x4's right end is the one at its left end with the 2x4 turned half round
    assert left == right and left != centre
    recoloured = AssemblyState.from_joints(model, [Joint("green_2x2", j.contact_a if j.part_a == "blue_2x2" else
                                                         j.contact_b, "red_2x4", j.contact_b if j.part_a ==
                                                         "blue_2x2" else j.contact_a) for j in _state(model, 0).joints])
    assert state_key(recoloured, shapes) != left  # one shape, another colour: the model's symmetry would merge them
    assert recoloured.equivalent(_state(model, 0))
