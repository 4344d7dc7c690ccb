"""The blocks twin's pieces: the stacking geometry against the part model, builders, the
performance (state changes inside labels, no teleports) and the IMUs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, load_model
from factorasm.assembly.labels import state_sequence
from factorasm.twins.blocks.bricks import HEIGHT_M, PITCH_M, Slot, collides, model_lattice, stack_joints, supports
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
    """One engaged stud per shared cell, and the state's relative pose is the same lattice
    offset on the model's own lattice (15.9 mm), which is the twin's (LDraw's 16.0 mm) off by
    0.1 mm per stud step."""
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
        lattice = model_lattice(MODEL)
        expected = np.linalg.inv(stack[lower].pose(*lattice)) @ slot.pose(*lattice)
        np.testing.assert_allclose(state.relative_pose(lower, upper), expected, atol=1e-9)
        twin = np.linalg.inv(stack[lower].pose()) @ slot.pose()
        steps = np.round(twin[:3, 3] / (PITCH_M, PITCH_M, HEIGHT_M))
        np.testing.assert_allclose(twin[:3, 3] - expected[:3, 3], steps * (PITCH_M - lattice[0], PITCH_M - lattice[0], 0),
                                   atol=1e-12)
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


def _twin_nominal(model_relative: np.ndarray) -> np.ndarray:
    """The twin's nominal relative pose (LDraw's lattice) of a joint whose pose in the part
    model (its own lattice) is ``model_relative``: the same lattice steps."""
    pitch, height = model_lattice(MODEL)
    nominal = model_relative.copy()
    nominal[:3, 3] = np.round(model_relative[:3, 3] / (pitch, pitch, height)) * (PITCH_M, PITCH_M, HEIGHT_M)
    return nominal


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
    """Each physical change lies inside its labelled action, more than a frame from either
    boundary (nothing clamps it there: the annotator marks what the hands do), and the labels
    replay the physical states."""
    for performance in performances:
        intervals = sorted({(r.start, r.end) for r in performance.labels})
        assert len(intervals) == len(performance.changes) > 0
        for (start, end), (change, _) in zip(intervals, performance.changes):
            assert start + 1 / 30 < change < end - 1 / 30, (start, change, end)
        labelled = state_sequence(performance.labels, MODEL)
        assert [s.joints for s in labelled[1:]] == [s.joints for _, s in performance.changes]


def _connect_lags(performances) -> np.ndarray:
    """Label end minus snap (s) of every connect action."""
    lags = []
    for performance in performances:
        joints = 0
        for (_, end), (change, state) in zip(sorted({(r.start, r.end) for r in performance.labels}), performance.changes):
            if len(state.joints) > joints:
                lags.append(end - change)
            joints = len(state.joints)
    return np.array(lags)


def test_label_ends_lag_the_snaps_irregularly(performances) -> None:
    """The snap-to-label-end lag of connects spreads (interquartile range at least 0.5 s; the
    issue's bar) and almost never sits within a frame of the end."""
    lags = _connect_lags(performances)
    q1, q3 = np.percentile(lags, [25, 75])
    assert len(lags) > 20 and q3 - q1 >= 0.5 and (lags < 1 / 30).mean() <= 0.1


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
        seated: dict[tuple[int, object], np.ndarray] = {}  # (state's index, joint) -> its relative pose
        change_times = [c[0] for c in performance.changes]
        for t, frame, state in zip(times[every], poses[every], performance.states_at(times[every])):
            for joint in state.joints:
                a, b = MODEL.part_names.index(joint.part_a), MODEL.part_names.index(joint.part_b)
                relative = np.linalg.inv(frame[a]) @ frame[b]
                nominal = _twin_nominal(state.relative_pose(joint.part_a, joint.part_b))
                assert np.linalg.norm(relative[:3, 3] - nominal[:3, 3]) < 1e-3, (joint, t)  # clutch play: < 1 mm
                assert np.degrees(np.linalg.norm(so3_log(nominal[:3, :3].T @ relative[:3, :3]))) < 1.5, (joint, t)
                key = (int(np.searchsorted(change_times, t)), joint)  # rigid while the state holds
                np.testing.assert_allclose(relative, seated.setdefault(key, relative), atol=1e-6,
                                           err_msg=f"{joint} at {t:.2f} s")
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
    # Packets are lost: pooled over the 8 devices (about 24,000 packets), the received share is
    # the config's 98% to within a few tenths of a per cent (no loss would read 100%).
    received = sum(len(t.timestamp) for t in tables.values()) / (len(tables) * performance.duration * CONFIG.imu_rate_hz)
    assert abs(received - (1 - CONFIG.imu_drop_rate)) < 0.005, received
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


def test_packet_losses_come_in_bursts_at_the_stated_rate() -> None:
    """The radio's two-state chain: stationary loss rate and P(loss | loss) as configured (a
    chain that loses nothing, or loses independently, fails)."""
    from factorasm.twins.blocks.imu import _bursty_losses

    lost = _bursty_losses(400_000, CONFIG.imu_drop_rate, CONFIG.imu_drop_burst, np.random.default_rng(2))
    after_loss = lost[1:][lost[:-1]]
    assert abs(lost.mean() - CONFIG.imu_drop_rate) < 0.002 and abs(after_loss.mean() - CONFIG.imu_drop_burst) < 0.03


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
    twin = simulate_twin("duplo-blocks", root, seed=7, knobs={"videos": "2", "keyframed_videos": "1"}, small=True, workers=1,
                         bar=False)
    assert (twin.root, twin.videos) == (root, 2)
    return root


@pytest.fixture(scope="module")
def resimulated(small_twin):
    """The small twin's keyframed video as loaded, and the same video simulated again in memory
    (frames rendered as they are consumed)."""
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
    renderer = SceneRenderer(RGBDCamera())
    yield loaded, simulate_video(loaded.name, target, np.random.default_rng([7, index]),
                                 BlocksTwinConfig(videos=2, keyframed_videos=1), True, renderer)
    renderer.close()


def test_simulate_load_round_trip_gives_identical_arrays(resimulated) -> None:
    """The written and loaded video equals the same seed's video simulated in memory: RGB,
    depth, IMU and labels, bit for bit (so generation is also deterministic)."""
    loaded, video = resimulated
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


def test_keyframes_are_least_occluded_and_inside_their_segments(small_twin, resimulated) -> None:
    """Each segment's keyframe, as written, is inside it and shows the largest share of the
    model (blocks with a joint) of the searched frames in it: the shares recomputed here from
    the scene, rendered with and without the hands, not read from the generator's counts."""
    from factorasm.data.format.streams import state_segments
    from factorasm.twins.blocks.rgbd import RGBDCamera, SceneRenderer, visible_without_hands
    from factorasm.twins.blocks.twin import SceneTrack

    loaded, video = resimulated
    segments = state_segments(loaded.labels, last=float(video.stamps[-1]))
    assert [k.segment for k in loaded.keyframes] == list(range(len(segments)))  # one per segment
    performance = video.performance
    track = SceneTrack(performance, video.capture[video.search], {p: (0.5, 0.5, 0.5) for p in MODEL.part_names})
    states = performance.states_at(video.capture[video.search])
    frame_of = dict(zip(loaded.rgbd.timestamps.tolist(), loaded.rgbd.frames.tolist()))
    compared = 0
    with SceneRenderer(RGBDCamera()) as renderer:
        def share(i: int) -> float:
            joined = {MODEL.part_names.index(p) for j in states[i].joints for p in (j.part_a, j.part_b)}
            scene = track.scene(i)
            seen, whole = renderer.instance_counts(scene), visible_without_hands(renderer, scene)
            total = sum(whole[k] for k in joined)
            return sum(seen[k] for k in joined) / total if total else 0.0

        for keyframe in loaded.keyframes:
            start, end = segments[keyframe.segment]
            assert start <= keyframe.timestamp <= end
            inside = [i for i, f in enumerate(video.search) if start <= video.stamps[f] <= end]
            chosen = inside.index(list(video.search).index(frame_of[keyframe.timestamp]))
            shares = [share(i) for i in inside]
            assert shares[chosen] >= max(shares) - 1e-12, (keyframe, shares[chosen], max(shares))
            compared += len(set(np.round(shares, 6))) > 1
    assert compared >= 3  # segments whose searched frames differ, so a wrong choice would show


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


def _held_out_accuracy(feature: np.ndarray, targets: np.ndarray, rng: np.random.Generator) -> float:
    """Accuracy on a random half of the videos of the majority target per feature value, learned
    on the other half (a video whose value the training half lacks gets the overall majority)."""
    order = rng.permutation(len(targets))
    train, test = order[: len(order) // 2], order[len(order) // 2:]
    overall = max(set(targets[train]), key=list(targets[train]).count)
    guess = {}
    for value in set(feature[train]):
        seen = list(targets[train][feature[train] == value])
        guess[value] = max(set(seen), key=seen.count)
    return float(np.mean([guess.get(feature[i], overall) == targets[i] for i in test]))


def test_video_names_and_order_do_not_say_the_target() -> None:
    """Over the default twin's 145 videos, the majority target per value of the index modulo m
    (m = 2..12) or of a digit of the name ``vNNN`` predicts held-out videos' targets at chance
    (1/6, within three binomial standard deviations); cycling the six targets would read them
    off the index modulo 6 exactly."""
    from factorasm.twins.blocks.twin import draw_targets

    videos = BlocksTwinConfig().videos
    rng = np.random.default_rng(0)
    for seed in (0, 7):
        targets = np.array(draw_targets(seed, videos))
        assert sorted(set(np.unique(targets, return_counts=True)[1])) in ([24, 25], [25, 24])  # balanced
        names = [f"v{k:03d}" for k in range(videos)]
        features = [np.arange(videos) % m for m in range(2, 13)] + [np.array([n[-d] for n in names]) for d in (1, 2)]
        bound = 1 / 6 + 3 * np.sqrt(1 / 6 * 5 / 6 / (videos - videos // 2))
        for feature in features:
            assert _held_out_accuracy(feature, targets, rng) < bound
    cycled = np.array([sorted(set(targets))[k % 6] for k in range(videos)])
    assert _held_out_accuracy(np.arange(videos) % 6, cycled, rng) == 1.0  # the control: the old twin's order


@pytest.mark.parametrize("k", [2, 3, 6])
@pytest.mark.parametrize("fold_seed", [None, 0])
def test_every_test_fold_has_its_targets_in_training(k: int, fold_seed: int | None) -> None:
    """With the drawn targets, k = 2, 3 and 6 folds, round-robin or dealt by a seed, leave every
    test video's target among its training videos' (the cycled targets left none, k = 6)."""
    from factorasm.experiments.crossval import fold_groups
    from factorasm.twins.blocks.twin import draw_targets

    videos = BlocksTwinConfig().videos
    names = [f"v{i:03d}" for i in range(videos)]
    target = dict(zip(names, draw_targets(0, videos)))
    groups = fold_groups(names, str(k), fold_seed)
    assert sorted(n for g in groups for n in g) == names
    for group in groups:
        training = {target[n] for n in names if n not in group}
        assert {target[n] for n in group} <= training
    if fold_seed is not None:
        assert groups != fold_groups(names, str(k))  # dealt otherwise than round-robin
        assert groups == fold_groups(names, str(k), fold_seed)  # and reproducibly


def test_joined_bricks_sit_off_the_nominal_by_the_clutch_play(performances) -> None:
    """Against the twin's own nominal (LDraw's lattice), joined bricks sit off by the clutch
    play: per horizontal axis a spread of about sqrt(2) x 0.1 mm (each brick's play), yaw about
    sqrt(2) x 0.25 deg; against the part model's nominal (what a factor using
    models/duplo_blocks.toml assumes) they are further off, by 0.1 mm per stud step more."""
    shifts, yaws, model_errors, play_errors = [], [], [], []
    for performance in performances:
        state = performance.changes[-1][1]
        frame = performance.poses(np.array([performance.duration - 0.1]))[0]
        for joint in {(j.part_a, j.part_b) for j in state.joints}:
            a, b = (MODEL.part_names.index(p) for p in joint)
            relative = np.linalg.inv(frame[a]) @ frame[b]
            model = state.relative_pose(*joint)
            nominal = _twin_nominal(model)
            offset = nominal[:3, :3].T @ (relative[:3, 3] - nominal[:3, 3])
            shifts += list(offset[:2] * 1e3)
            yaws.append(np.degrees(so3_log(nominal[:3, :3].T @ relative[:3, :3])[2]))
            play_errors.append(np.linalg.norm(relative[:3, 3] - nominal[:3, 3]) * 1e3)
            model_errors.append(np.linalg.norm(relative[:3, 3] - model[:3, 3]) * 1e3)
    assert len(yaws) >= 15
    assert 0.08 < np.std(shifts) < 0.25 and 0.2 < np.std(yaws) < 0.6
    assert np.median(model_errors) > np.median(play_errors) + 0.05


def test_the_snap_audit_reads_the_lag_and_its_control_reads_snaps_on_label_ends(small_twin, tmp_path) -> None:
    """The twin audit (truth beside labels): the twin's snaps are almost never within a frame of
    their label's end and the lag spreads; the control, the same twin relabelled so that every
    action ends at its snap, reads 100%."""
    import shutil

    from factorasm.twins.blocks.snap_audit import audit_snap_timing, relabel_ends_at_snaps

    report = audit_snap_timing(small_twin)
    assert report["all"]["actions"] > 10 and report["connect"]["snap_within_one_frame_of_end"] <= 0.1
    assert report["all"]["snap_outside_its_label"] == 0.0 and report["all"]["end_minus_snap_s_iqr"] >= 0.5
    control = shutil.copytree(small_twin, tmp_path / "control")
    assert relabel_ends_at_snaps(control) == report["all"]["actions"]
    relabelled = audit_snap_timing(control)
    assert relabelled["all"]["snap_within_one_frame_of_end"] == 1.0
    assert relabelled["all"]["end_minus_snap_s_iqr"] < 0.01


def test_the_snap_audit_names_a_truth_file_it_cannot_read(small_twin, tmp_path) -> None:
    import shutil

    from factorasm.errors import DatasetFormatError
    from factorasm.twins.blocks.snap_audit import audit_snap_timing

    broken = shutil.copytree(small_twin, tmp_path / "broken")
    path = next((broken / "truth").glob("v*.npz"))
    with np.load(path) as truth:
        kept = {k: truth[k] for k in truth.files if k != "changes_stamp_s"}
    np.savez_compressed(path, **kept)
    with pytest.raises(DatasetFormatError, match=rf"{path.name}, field 'changes_stamp_s': missing"):
        audit_snap_timing(broken)


def test_the_files_do_not_depend_on_the_number_of_workers(small_twin, tmp_path) -> None:
    """The small twin written by two spawned workers is the one written in this process, file for
    file (each video from its own seed)."""
    import filecmp

    from factorasm.experiments.simulate import simulate_twin

    other = simulate_twin("duplo-blocks", tmp_path / "twin", seed=7, knobs={"videos": "2", "keyframed_videos": "1"},
                          small=True, workers=2, bar=False).root
    names = sorted(str(p.relative_to(small_twin)) for p in small_twin.rglob("*") if p.is_file())
    assert names == sorted(str(p.relative_to(other)) for p in other.rglob("*") if p.is_file()) and len(names) > 50
    _, mismatch, errors = filecmp.cmpfiles(small_twin, other, names, shallow=False)
    assert not mismatch and not errors, mismatch[:3]
