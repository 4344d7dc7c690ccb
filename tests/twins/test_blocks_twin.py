"""The blocks twin's pieces: the stacking geometry against the part model, builders, the
performance (state changes inside labels, no teleports) and the IMUs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, load_model
from factorasm.assembly.labels import state_sequence
from factorasm.twins.blocks.bricks import Slot, collides, stack_joints, supports
from factorasm.twins.blocks.builder import BuildHabits, plan_build
from factorasm.twins.blocks.config import BlocksTwinConfig
from factorasm.twins.blocks.imu import imu_tables
from factorasm.twins.blocks.scene import perform
from factorasm.twins.blocks.targets import TARGETS, target_stacks
from factorasm.geometry.lie import so3_log

MODEL = load_model("duplo_blocks")
CONFIG = BlocksTwinConfig()
HABITS = BuildHabits(CONFIG.error_rate, CONFIG.wrong_slot_share, CONFIG.disassembly_rate, CONFIG.level_bias,
                     CONFIG.under_weight, CONFIG.subassembly_rate, CONFIG.late_notice)


@pytest.mark.parametrize("lower,upper", [("red_2x2", "blue_2x2"), ("red_2x4", "blue_2x2"), ("red_2x4", "blue_2x4"),
                                         ("red_2x2", "blue_2x4")])
def test_lattice_contacts_agree_with_the_part_model(lower: str, upper: str) -> None:
    """One engaged stud per shared cell, and the state's relative pose is the lattice's."""
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(60):
        slot = Slot(int(rng.integers(-3, 4)), int(rng.integers(-3, 4)), 1, int(rng.integers(4)))
        stack = {lower: Slot(0, 0, 0, int(rng.integers(4))), upper: slot}
        shared = slot.cells(MODEL.part_type_of[upper]) & stack[lower].cells(MODEL.part_type_of[lower])
        if not shared:
            continue
        state = AssemblyState.from_joints(MODEL, stack_joints(MODEL, stack))
        assert len(state.joints) == len(shared)
        expected = np.linalg.inv(stack[lower].pose()) @ slot.pose()
        np.testing.assert_allclose(state.relative_pose(lower, upper), expected, atol=1e-9)
        checked += 1
    assert checked > 10


def test_targets_are_connected_and_physical() -> None:
    stacks = target_stacks(MODEL)
    assert set(stacks) == set(TARGETS) and len(stacks) == 6
    for stack in stacks.values():
        state = AssemblyState.from_joints(MODEL, stack_joints(MODEL, stack))
        assert len(state.components) == 1 + len(MODEL.part_names) - len(stack)


def test_builds_stay_physical_and_finish_at_the_target() -> None:
    """Replaying every step: no collision; a connect rests on a brick below it, or goes one level
    under the whole model (one body, every brick on the table resting on it); every component
    of the work area keeps a brick on the table (nothing floats); the build ends at the target."""
    rng = np.random.default_rng(3)
    stacks = target_stacks(MODEL)
    mistakes = unders = 0
    for name, target in stacks.items():
        for _ in range(6):
            stack: dict[str, Slot] = {}
            for step in plan_build(MODEL, target, HABITS, rng):
                if step.in_hand:
                    continue
                if step.kind == "disconnect":
                    assert stack.pop(step.part) == step.slot
                    assert step.slot.level > min(s.level for s in stack.values())  # pulled off something
                    continue
                assert not collides(MODEL, stack, step.part, step.slot), (name, step)
                if step.kind == "connect":
                    if supports(MODEL, stack, step.part, step.slot):
                        assert not any(s.level == step.slot.level + 1 and s.cells(MODEL.part_type_of[p])
                                       & step.slot.cells(MODEL.part_type_of[step.part]) for p, s in stack.items())
                    else:  # under: the model, one body, goes onto it with all its table bricks
                        unders += 1
                        lowest = min(s.level for s in stack.values())
                        assert step.slot.level == lowest - 1
                        state = AssemblyState.from_joints(MODEL, stack_joints(MODEL, stack))
                        assert len(state.component_of(next(iter(stack)))) == len(stack)
                        table = {p for p, s in stack.items() if s.level == lowest}
                        assert all(step.part in supports(MODEL, {**stack, step.part: step.slot}, p, stack[p]) for p in table)
                stack[step.part] = step.slot
                stack.update({p: target[p] for p in step.carried})
                mistakes += step.wrong
                lowest = min(s.level for s in stack.values())
                state = AssemblyState.from_joints(MODEL, stack_joints(MODEL, stack))
                for component in state.components:
                    placed = [p for p in component if p in stack]
                    assert not placed or min(stack[p].level for p in placed) == lowest, (name, step, placed)
            assert stack == target
    assert mistakes > 0 and unders > 0


@pytest.fixture(scope="module")
def performances():
    rng = np.random.default_rng(11)
    stacks = target_stacks(MODEL)
    out = []
    for name in ("bridge", "wall", "twin_towers"):
        steps = plan_build(MODEL, stacks[name], HABITS, rng)
        out.append(perform(MODEL, name, stacks[name], steps, CONFIG, rng))
    return out


def test_state_changes_fall_strictly_inside_their_labelled_actions(performances) -> None:
    for performance in performances:
        intervals = sorted({(r.start, r.end) for r in performance.labels})
        assert len(intervals) == len(performance.changes) > 0
        for (start, end), (change, _) in zip(intervals, performance.changes):
            assert start + 0.2 - 1e-3 <= change <= end - 0.2 + 1e-3
        labelled = state_sequence(performance.labels, MODEL)
        assert [s.joints for s in labelled[1:]] == [s.joints for _, s in performance.changes]


def test_nothing_teleports_floats_or_comes_loose(performances) -> None:
    """No block moves faster than the hands or dips below the table; blocks joined in the true
    state keep their joint's relative pose; a held block stays near its hand; a component that
    nobody holds rests on the table or on the basket's floor."""
    from factorasm.twins.blocks.meshes import BASKET_FLOOR_M

    blocks = len(MODEL.part_names)
    for performance in performances:
        times = np.arange(0.0, performance.duration, 1.0 / 200)
        poses = performance.poses(times)
        speed = np.linalg.norm(np.diff(poses[:, :, :3, 3], axis=0), axis=-1) * 200
        assert speed.max() < 1.1 * CONFIG.hand_speed_m_per_s + 0.05
        turn = np.linalg.norm(so3_log(np.swapaxes(poses[:-1, :, :3, :3], -1, -2) @ poses[1:, :, :3, :3]), axis=-1) * 200
        assert turn.max() < 6.0
        assert poses[:, :blocks, 2, 3].min() > -1e-5  # tremor fading out at contact: micrometres
        every = slice(None, None, 20)  # 10 Hz
        for t, frame, state in zip(times[every], poses[every], performance.states_at(times[every])):
            for joint in state.joints:
                a, b = MODEL.part_names.index(joint.part_a), MODEL.part_names.index(joint.part_b)
                np.testing.assert_allclose(np.linalg.inv(frame[a]) @ frame[b], state.relative_pose(joint.part_a, joint.part_b),
                                           atol=1e-6, err_msg=f"{joint} at {t:.2f} s")
            held = {i for items, start, end in performance.holds if start <= t <= end for i in items[:-1]}
            for items, start, end in performance.holds:
                if start + 0.01 <= t <= end:
                    assert np.linalg.norm(frame[list(items[:-1]), :3, 3] - frame[items[-1], :3, 3], axis=1).max() < 0.25
            for component in state.components:
                indices = [MODEL.part_names.index(p) for p in component]
                if held & set(indices) or any(m.start < t < m.end and set(m.group) & set(indices)
                                              for m in performance.choreography.motions):
                    continue
                assert min(abs(frame[indices, 2, 3].min()), abs(frame[indices, 2, 3].min() - BASKET_FLOOR_M)) < 1e-6, \
                    (component, t)


def test_imus_read_gravity_at_rest_share_rotation_on_one_body_and_stamp_in_order(performances) -> None:
    performance = performances[1]
    rng = np.random.default_rng(5)
    tables = imu_tables(performance, CONFIG, rng)
    assert set(tables) == set(MODEL.part_names)
    first_move = min(m.start for m in performance.choreography.motions if any(i < 8 for i in m.group))
    for table in tables.values():
        assert (np.diff(table.timestamp) >= 0).all()
        rest = table.timestamp < first_move
        assert abs(np.linalg.norm(table.accel[rest], axis=1).mean() - 9.81) < 0.3
        assert np.linalg.norm(table.gyro[rest], axis=1).mean() < 0.05
        expected = performance.duration * CONFIG.imu_rate_hz * (1 - CONFIG.imu_drop_rate)
        assert abs(len(table.timestamp) - expected) < 0.05 * expected
    # Blocks carried together (two or more blocks and the hand) turn alike: over every such
    # carry, each block's gyro magnitude follows the first one's (body frames differ, |w| does not).
    ratios = []
    for other in performances:
        other_tables = tables if other is performance else imu_tables(other, CONFIG, np.random.default_rng(6))
        for motion in other.choreography.motions:
            carried = [MODEL.part_names[i] for i in motion.group if i < 8]
            if len(carried) < 2 or motion.end - motion.start < 0.4:
                continue
            first = other_tables[carried[0]]
            inside = (first.timestamp > motion.start + 0.05) & (first.timestamp < motion.end)
            reference = np.linalg.norm(first.gyro[inside], axis=1)
            moving = reference > 0.3
            for part in carried[1:]:
                table = other_tables[part]
                speed = np.interp(first.timestamp[inside], table.timestamp, np.linalg.norm(table.gyro, axis=1))
                if moving.sum() >= 4:
                    ratios.append(np.median(speed[moving] / reference[moving]))
    ratios = np.array(ratios)  # receive stamps differ by device delays: edges of motions misalign a little
    assert len(ratios) >= 10 and abs(np.median(ratios) - 1.0) < 0.05 and (np.abs(ratios - 1.0) < 0.2).mean() > 0.85
    # No snap jolts a block that is neither moving nor snapped onto: a block nobody touches reads rest.
    touched = {i for _, moving, onto in performance.snaps for i in (*moving, *onto)}
    moved = {i for m in performance.choreography.motions for i in m.group}
    for k, part in enumerate(MODEL.part_names):
        if k not in touched and k not in moved:
            assert np.abs(np.linalg.norm(tables[part].accel, axis=1) - 9.81).max() < 0.5


def test_config_knobs_are_validated() -> None:
    with pytest.raises(ValueError, match="error_rate must be in"):
        BlocksTwinConfig(error_rate=1.5)
    with pytest.raises(ValueError, match="keyframed_videos"):
        BlocksTwinConfig(videos=4, keyframed_videos=5)
    with pytest.raises(ValueError, match="unknown twin knob 'eror_rate'"):
        BlocksTwinConfig.with_knobs({"eror_rate": "0.1"})


# ------------------------------------------------------------------ the twin on disk (renders)
@pytest.fixture(scope="module")
def small_twin(tmp_path_factory):
    from factorasm.experiments.simulate import simulate_twin

    root = tmp_path_factory.mktemp("blocks") / "twin"
    twin = simulate_twin("duplo-blocks", root, seed=7, knobs={"videos": "2", "keyframed_videos": "1"}, small=True,
                         bar=False)
    assert (twin.root, twin.videos) == (root, 2)
    return root


def test_simulate_load_round_trip_gives_identical_arrays(small_twin) -> None:
    """The written and loaded video equals the same seed's video simulated in memory: RGB,
    depth, IMU and labels, bit for bit (so generation is also deterministic)."""
    from factorasm.data.format.dataset import load_dataset
    from factorasm.twins.blocks.twin import simulate_video
    from factorasm.twins.blocks.rgbd import RGBDCamera, SceneRenderer

    dataset = load_dataset(small_twin)
    assert dataset.rgbd is not None and dataset.imu is not None and len(dataset.videos) == 2
    keyframed = [bool(v.keyframes) for v in dataset.videos]
    assert keyframed.count(True) == 1
    loaded = dataset.videos[keyframed.index(True)]
    index = [v.name for v in dataset.videos].index(loaded.name)
    target = json.loads((small_twin / "truth" / f"{loaded.name}.json").read_text())["target"]
    with SceneRenderer(RGBDCamera()) as renderer:
        video = simulate_video(loaded.name, target, np.random.default_rng([7, index]),
                               BlocksTwinConfig(videos=2, keyframed_videos=1), True, renderer)
        frames = list(video.streams.rgbd)
    assert [(r.start, r.end, r.action, r.object, r.target, r.contacts) for r in loaded.labels] == \
        [(r.start, r.end, r.action, r.object, r.target, r.contacts) for r in video.labels]
    assert len(loaded.rgbd) == len(frames) > 10
    for i in (0, len(frames) // 2, len(frames) - 1):
        np.testing.assert_array_equal(loaded.rgbd.rgb(i), frames[i].rgb)
        np.testing.assert_array_equal(loaded.rgbd.depth(i), frames[i].depth)
        assert loaded.rgbd.timestamps[i] == frames[i].timestamp
    for part, table in video.streams.imus.items():
        np.testing.assert_array_equal(loaded.imus[part].timestamp, table.timestamp)
        np.testing.assert_array_equal(loaded.imus[part].accel, table.accel)
        np.testing.assert_array_equal(loaded.imus[part].gyro, table.gyro)
    assert list(loaded.keyframes) == list(video.streams.keyframes)
    depth = loaded.rgbd.depth(0)
    assert depth.dtype == np.uint16 and 0 < (depth == 0).mean() < 0.2 and 550 < np.median(depth[depth > 0]) < 620


def test_keyframes_are_least_occluded_and_inside_their_segments(small_twin) -> None:
    from factorasm.data.format.dataset import load_dataset
    from factorasm.data.format.streams import state_segments

    dataset = load_dataset(small_twin)
    video = next(v for v in dataset.videos if v.keyframes)
    truth = np.load(small_twin / "truth" / f"{video.name}.npz")
    segments = state_segments(video.labels, last=float(video.rgbd.timestamps[-1]))
    assert [k.segment for k in video.keyframes] == list(range(len(segments)))  # one per segment
    searched = {int(f): (t, v, u) for f, t, v, u in zip(truth["search_frames"], truth["search_stamps_s"],
                                                           truth["visible"], truth["unoccluded"])}
    frame_of = dict(zip(video.rgbd.timestamps.tolist(), video.rgbd.frames.tolist()))
    for keyframe in video.keyframes:
        start, end = segments[keyframe.segment]
        assert start <= keyframe.timestamp <= end
        stamp, visible, unoccluded = searched[frame_of[keyframe.timestamp]]
        assert stamp == keyframe.timestamp
        share = visible / unoccluded if unoccluded else 0.0
        others = [v / u for t, v, u in searched.values() if u and start <= t <= end]
        assert share >= max(others, default=0.0)


def test_stats_audit_check_and_plot_of_the_blocks_twin(small_twin, tmp_path) -> None:
    """What ``stats``, ``audit``, ``check`` and ``plot`` report on it (the figures as their
    ``--json`` prints them: JSON-serialisable)."""
    from factorasm.experiments.dataset_reports import audit_folder, dataset_summary, plot_dataset_video
    from factorasm.twins.blocks.statistics import blocks_statistics

    figures = json.loads(json.dumps(blocks_statistics(small_twin)))
    assert figures["videos"] == 2 and figures["keyframed_videos"] == 1 and figures["unique_assemblies"] > 5
    assert 0.0 <= figures["occluded_share"] <= 1.0 and figures["mean_hidden"] > 0.0
    audit = json.loads(json.dumps(audit_folder(small_twin)))
    assert audit["imu_actions"] > 10 and audit["imu_click_within_tol_of_a_boundary"] < 0.1
    assert audit["imu_end_minus_click_s_quartiles"][0] > 0.1  # the largest jolt is not at the labelled end
    summary = dataset_summary(small_twin)
    printed = "\n".join(summary.lines())
    assert "RGB-D frames, IMUs on 8 parts" in printed and "keyframes" in printed and printed.endswith("valid")
    assert [bool(v.streams) for v in summary.videos] == [True, True]
    name = min(p.name for p in small_twin.iterdir() if p.name.startswith("v"))
    assert plot_dataset_video(small_twin, name, tmp_path / "v.png") == tmp_path / "v.png"
    assert (tmp_path / "v.png").stat().st_size > 20_000


def test_stats_refuses_a_dataset_of_another_model(tmp_path) -> None:
    """The figures stand beside the blocks study's: a chair dataset is refused, naming the dataset
    and its model; a blocks dataset (the control) is described."""
    from factorasm.assembly.modelfile import BUILTIN_MODELS
    from factorasm.data.format.dataset import write_manifest
    from factorasm.errors import FactorasmError
    from factorasm.twins.blocks.bricks import BLOCKS_MODEL
    from factorasm.twins.blocks.statistics import NotBlocksDatasetError, blocks_statistics

    chair = write_manifest(tmp_path / "chair", "chair_twin", BUILTIN_MODELS / "ikea_chair.toml", 2.0, {"top": np.eye(4)},
                           {}, [])
    with pytest.raises(NotBlocksDatasetError, match=r"chair: dataset 'chair_twin' is of the model 'ikea_chair' "
                                                    r"\(.*ikea_chair.toml\); `factorasm stats` describes blocks "
                                                    r"datasets \(model 'duplo_blocks'\)") as refused:
        blocks_statistics(chair)
    assert isinstance(refused.value, FactorasmError)
    blocks = write_manifest(tmp_path / "blocks", "blocks", BLOCKS_MODEL, 30.0, {"overhead": np.eye(4)}, {}, [])
    assert blocks_statistics(blocks)["videos"] == 0


def test_the_blocks_twin_is_cached_per_configuration(tmp_path) -> None:
    from factorasm.twins import cached_blocks_twin

    config = BlocksTwinConfig(videos=1, keyframed_videos=0, stored_rate_hz=0.1)
    first = cached_blocks_twin(3, config, cache=tmp_path)
    stamp = (first / "dataset.json").stat().st_mtime_ns
    assert cached_blocks_twin(3, config, cache=tmp_path) == first
    assert (first / "dataset.json").stat().st_mtime_ns == stamp  # reused, not regenerated
    other = cached_blocks_twin(3, BlocksTwinConfig(videos=1, keyframed_videos=0, stored_rate_hz=0.2), cache=tmp_path)
    assert other != first and len(list((other / "v000" / "rgb").iterdir())) > len(list((first / "v000" / "rgb").iterdir()))


def test_the_imu_audit_sees_clicks_placed_on_label_ends(tmp_path) -> None:
    """A control for the audit: IMU tables whose only jolt sits at each label's end are
    reported as giving the boundaries away."""
    from factorasm.assembly.labels import parse_paper_label, rows_for_action
    from factorasm.data.format.dataset import load_dataset, write_manifest, write_video
    from factorasm.data.format.manifest import ImuSettings
    from factorasm.data.format.streams import ImuTable, VideoStreams
    from factorasm.twins.common.imu_audit import audit_imu_boundaries

    row = parse_paper_label("connect(red_2x2, blue_2x4, stud_1-anti_stud_1)")
    labels = []
    for k, (start, end) in enumerate([(1.0, 3.0), (5.0, 8.0)]):
        action = state_sequence([row], MODEL)[1] - AssemblyState.empty(MODEL) if k == 0 else \
            AssemblyState.empty(MODEL) - state_sequence([row], MODEL)[1]
        labels += rows_for_action(action, start, end)
    times = np.round(np.arange(0.0, 10.0, 0.02), 6)
    accel = np.tile([0.0, 0.0, 9.81], (len(times), 1))
    accel[np.isin(times, [3.0, 8.0])] += [0.0, 0.0, 6.0]
    imus = {p: ImuTable(times, accel, np.zeros((len(times), 3))) for p in ("red_2x2", "blue_2x4")}
    from factorasm.assembly.modelfile import BUILTIN_MODELS

    write_manifest(tmp_path, "control", BUILTIN_MODELS / "duplo_blocks.toml", 50.0, {"rig": np.eye(4)}, {}, ["v"],
                   imu=ImuSettings(50.0, ("red_2x2", "blue_2x4")))
    write_video(tmp_path, "v", {}, labels, VideoStreams(imus=imus))
    report = audit_imu_boundaries(load_dataset(tmp_path))
    assert report["actions"] == 2 and report["click_within_tol_of_a_boundary"] == 1.0
