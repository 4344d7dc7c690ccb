"""A synthetic twin of the paper's IKEA-chair recordings, written in the dataset format.

The real data (Jones et al., Sec. V-A: 18 videos, 9 participants x 2 conditions, two stacked
head-mounted cameras, AR-tag bundles on every part, marker poses at 2 fps, one label per edge)
is private. The twin behaves like it, from stated assumptions (the knobs and their sources are
in :class:`~factorasm.twins.chair.config.TwinConfig`), and shares nothing with the
observation factors it is used to evaluate:

- **Build orders** follow the manual's steps, in the order of ``FINISHED_CHAIR``
  (:mod:`~factorasm.twins.chair.builds`), with swapped steps and undone mistakes.
- **Physical events inside the labels.** An action is physically: find and pick up the part
  (for the first action, carry both parts to the work place), carry the moving part to a pose
  12 cm off its joint, align it, *mate* (the physical state change, at about ``mate_fraction``
  of the action), then fasten for the rest of the action while the joint's slack is
  tightened. The mate falls inside the action; the annotator's
  start and end are the physical ones plus jitter (``annotator_jitter_s``), so no state change
  sits on a label boundary.
- **Motion** is continuous (:mod:`~factorasm.twins.common.motion`): minimum-jerk carries at
  hand speeds up to ``hand_speed_m_per_s``; whole components are turned between actions
  (``reposition_rate``) and, in the "youtuber" condition, lifted rigidly towards the camera to
  show them. The head (the two cameras, 6 cm apart) sways smoothly.
- **Joints are not nominal:** a mated joint is off by a slack (``joint_slack_*``), tightened
  during fastening to ``slack_residual`` of it.
- **Sensors** (:mod:`~factorasm.twins.chair.sensors`): six markers per part whose true
  placement differs from the manifest's by a per-video calibration error, an extrinsic error
  of each camera of the head-mounted pair fixed for the whole dataset (their relative pose is
  what it corrupts: a common error of both would move every part alike), field of view and size limits, part-on-part occlusion,
  hands that hide the parts they handle, range-dependent AR(1) noise and two-fold pose flips
  where weak perspective makes a marker's two planar solutions alike (small, distant markers).

Everything is drawn from one seeded generator, so a seed gives the same dataset bit for bit.
``twin_videos`` also returns what only a simulator knows (the physical state-change times and
true part poses) for audits; the dataset on disk has only what a recording would.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import Action, AssemblyModel, AssemblyState, load_model
from factorasm.assembly.labels import LabelRow, parse_paper_label, rows_for_action, state_sequence
from factorasm.assembly.modelfile import BUILTIN_MODELS
from factorasm.data.format.dataset import MarkerTable, write_dataset
from factorasm.twins.chair.builds import build_actions, manual_steps
from factorasm.twins.chair.config import TwinConfig
from factorasm.twins.common.motion import Choreography, ornstein_uhlenbeck, yaw_pose
from factorasm.twins.chair.sensors import (
    MarkerCamera,
    MarkerLayout,
    MarkerNoise,
    detect_markers,
    persistent_bernoulli,
)
from factorasm.geometry.lie import se3_exp
from factorasm.geometry.se3 import make_pose

Array = NDArray[np.float64]
CHAIR_MODEL = BUILTIN_MODELS / "ikea_chair.toml"
FINISHED_CHAIR = (
    "connect(left_side, front_beam, hole_1-hole_1)", "connect(left_side, back_beam, hole_2-hole_1)",
    "connect(right_side, front_beam, hole_1-hole_2)", "connect(right_side, back_beam, hole_2-hole_2)",
    "connect(front_beam, seat, hole_3-hole_1)", "connect(back_beam, seat, hole_3-hole_2)",
    "connect(left_side, backrest, hole_3-hole_1)", "connect(right_side, backrest, hole_3-hole_2)",
)
"""The manual's steps, in order: sides and rails, the seat on the rails, the backrest."""
CONDITIONS = ("efficient", "youtuber")
CAMERA_BASELINE_M = 0.06
WORK_PLACE = np.array([0.0, 0.15, 0.0])
APPROACH_OFFSET_M = 0.12
BOX_MARGIN_M = 0.02
HEAD_SWAY_TIME_S = 5.0
SHOW_LIFT_M = (0.0, -0.1, 0.23)


@dataclass
class PhysicalEvents:
    """What happened in one video, as only the simulator knows: ``changes`` (time, state
    after) of every physical state change, the true part poses (T, N, 4, 4) at ``times`` (T,),
    ``handled`` (T, N), the parts in the builder's hands, and ``rig`` (T, 4, 4), the head's true
    world pose (the frame the dataset's part poses come out in), once recorded."""

    times: Array
    poses: Array
    handled: NDArray[np.bool_]
    changes: list[tuple[float, AssemblyState]]
    rig: Array | None = None


def twin_videos(seed: int = 0, config: TwinConfig | None = None) -> dict[str, object]:
    """The twin in memory: ``{"model", "cameras", "bundles", "videos", "physical"}``, where
    ``videos`` maps ``pNN_CONDITION`` to (marker tables per camera, label rows), as
    :func:`write_dataset` takes, and ``physical`` maps it to its :class:`PhysicalEvents`.
    ``config`` defaults to :class:`TwinConfig`'s defaults."""
    config = config or TwinConfig()
    rng = np.random.default_rng(seed)
    model = load_model(CHAIR_MODEL)
    bundles = marker_bundles(model)
    cameras = {"top": np.eye(4), "bottom": make_pose(translation=[0.0, CAMERA_BASELINE_M, 0.0])}  # T_head_camera (manifest)
    true_cameras = {name: pose @ _small_pose(config.camera_calibration_deg, config.camera_calibration_m, rng)
                    for name, pose in cameras.items()}
    manual_rows = [parse_paper_label(text) for text in FINISHED_CHAIR]
    goal = state_sequence(manual_rows, model)[-1]
    manual = manual_steps(manual_rows)
    videos, physical = {}, {}
    for participant in range(1, int(config.participants) + 1):
        for condition in CONDITIONS:
            name = f"p{participant:02d}_{condition}"
            actions = build_actions(goal, config.error_rate, rng, manual, config.manual_order, config.swap_rate)
            labels, events = _perform(model, actions, condition, config, rng)
            tables = _record(model, bundles, true_cameras, events, config, rng)
            videos[name], physical[name] = (tables, labels), events
    return {"model": model, "cameras": cameras, "bundles": bundles, "videos": videos, "physical": physical}


def simulate_ikea_chair(out: str | Path, seed: int = 0, config: TwinConfig | None = None) -> Path:
    """Write the twin (``participants`` x 2 videos) to ``out`` and return its root. The
    cameras' manifest poses are ``T_head_camera``: the world frame is the head's."""
    config = config or TwinConfig()
    twin = twin_videos(seed, config)
    return write_dataset(out, "ikea_chair_twin", CHAIR_MODEL, config.frame_rate_hz, twin["cameras"],
                         twin["bundles"], twin["videos"])


def part_boxes(model: AssemblyModel) -> Array:
    """(N, 2, 3) each part's box in its frame: its contact points' bounds, 2 cm margin."""
    boxes = []
    for part in model.part_names:
        points = np.array([c.pose[:3, 3] for c in model.type_of(part).contacts])
        boxes.append([points.min(axis=0) - BOX_MARGIN_M, points.max(axis=0) + BOX_MARGIN_M])
    return np.array(boxes)


def marker_bundles(model: AssemblyModel) -> dict[str, dict[int, Array]]:
    """Six markers per part, ids ``6k .. 6k+5`` for the k-th part: at the centres of the faces
    of its box (:func:`part_boxes`), each facing outwards (marker z)."""
    bundles = {}
    for k, (part, (low, high)) in enumerate(zip(model.part_names, part_boxes(model))):
        centre = (low + high) / 2
        bundle = {}
        for face, (axis, sign) in enumerate([(a, s) for a in range(3) for s in (1.0, -1.0)]):
            normal = np.zeros(3)
            normal[axis] = sign
            position = centre.copy()
            position[axis] = high[axis] if sign > 0 else low[axis]
            helper = np.eye(3)[(axis + 1) % 3]
            x_axis = np.cross(helper, normal)
            pose = np.eye(4)
            pose[:3, :3] = np.column_stack([x_axis, np.cross(normal, x_axis), normal])
            pose[:3, 3] = position
            bundle[6 * k + face] = pose
        bundles[part] = bundle
    return bundles


# ------------------------------------------------------------------------ the builder's actions
@dataclass
class _Stage:
    """The builder's scene while actions are planned: parts' motions, who holds what, when."""

    model: AssemblyModel
    config: TwinConfig
    rng: np.random.Generator
    slow: float
    choreography: Choreography
    at_work: set[str] = field(default_factory=set)
    handled: list[tuple[tuple[int, ...], float, float]] = field(default_factory=list)

    def index(self, parts: Sequence[str]) -> tuple[int, ...]:
        return tuple(self.model.part_names.index(p) for p in parts)

    def travel(self, group: tuple[int, ...], transform: Array, start: float, minimum: float = 1.0) -> float:
        """Move ``group`` by ``transform`` from ``start`` at hand speed; returns the end time."""
        seconds = self.choreography.travel_time(group, transform, self.config.hand_speed_m_per_s, minimum)
        self.choreography.move(group, start, start + seconds, transform)
        self.handled.append((group, start, start + seconds))
        return start + seconds

    def turn(self, parts: Sequence[str], start: float, yaw: float, shift: Array) -> float:
        """Turn a component about the vertical through its centre and slide it; returns the end."""
        group = self.index(parts)
        centre = self.choreography.current[list(group), :3, 3].mean(axis=0)
        transform = make_pose(translation=centre + shift) @ yaw_pose(yaw) @ make_pose(translation=-centre)
        return self.travel(group, transform, start, minimum=1.5)

    def show(self, parts: Sequence[str], start: float) -> float:
        """Lift a component rigidly 25 cm towards the camera, hold it up for 2-5 s (in the
        hands all along), put it back; returns the end time."""
        group = self.index(parts)
        up = make_pose(translation=SHOW_LIFT_M)
        lifted = self.travel(group, up, start, minimum=1.2)
        held = lifted + self.rng.uniform(2.0, 5.0)
        self.handled.append((group, lifted, held))
        return self.travel(group, np.linalg.inv(up), held, minimum=1.2)


def _perform(model: AssemblyModel, actions: Sequence[Action], condition: str, config: TwinConfig,
             rng: np.random.Generator) -> tuple[list[LabelRow], PhysicalEvents]:
    """Plan the recording: the label rows (as an annotator would write them) and the physics."""
    slow = config.youtuber_slowdown if condition == "youtuber" else 1.0
    rest = np.stack([_table_pose(rng) for _ in model.part_names])
    stage = _Stage(model, config, rng, slow, Choreography(rest))
    state, t, labels, changes, previous_end = AssemblyState.empty(model), 0.0, [], [], 0.0
    for action in actions:
        after = action.apply(state)
        t += slow * config.gap_median_s * np.exp(0.5 * rng.normal())
        t = _between_actions(stage, state, action, condition, t)
        start = t
        duration = slow * config.action_median_s * np.exp(0.4 * rng.normal())
        change, end = _act(stage, state, after, action, start, duration)
        changes.append((change, after))
        jitter = np.clip(rng.normal(size=2) * config.annotator_jitter_s, -2 * config.annotator_jitter_s,
                         2 * config.annotator_jitter_s)
        label_start = min(max(start + jitter[0], previous_end + 0.05), change - 0.5)
        label_end = max(end + jitter[1], change + 1.0)
        labels += rows_for_action(action, round(label_start, 3), round(label_end, 3))
        previous_end, t, state = round(label_end, 3), max(end, label_end), after
    total = t + slow * config.final_gap_median_s * np.exp(0.5 * rng.normal())
    times = np.arange(0.0, total, 1.0 / config.frame_rate_hz)
    handled = _handled_mask(stage.handled, times, len(model.part_names))
    return labels, PhysicalEvents(times, stage.choreography.poses(times), handled, changes)


def _between_actions(stage: _Stage, state: AssemblyState, action: Action, condition: str, t: float) -> float:
    """Things builders do between actions: turn the chair, show a part (youtubers)."""
    work = [c for c in state.components if len(c) > 1 and set(c) <= stage.at_work]
    if work and stage.rng.random() < stage.config.reposition_rate:
        t = stage.turn(max(work, key=len), t, stage.rng.uniform(-np.pi / 4, np.pi / 4), np.r_[stage.rng.normal(size=2) * 0.03, 0.0])
    if condition == "youtuber" and stage.rng.random() < 0.3:
        part = action.edges[0][stage.rng.integers(2)]
        t = stage.show(state.component_of(part), t) + 0.3
    return t


def _act(stage: _Stage, before: AssemblyState, after: AssemblyState, action: Action, start: float,
         duration: float) -> tuple[float, float]:
    """Perform one action from ``start``; returns (physical state-change time, physical end)."""
    config, rng, chore = stage.config, stage.rng, stage.choreography
    a, b = min(action.edges)
    fasten = max(config.fasten_min_s * stage.slow, 0.0)
    if action.kind == "disconnect":
        side_a, side_b = after.component_of(a), after.component_of(b)
        change = start + rng.uniform(0.4, 0.7) * duration
        stage.handled.append((stage.index([a, b]), start, change))
        if side_a == side_b:  # a loop opened: nothing moves
            return change, start + duration
        mover = min(side_a, side_b, key=len)
        away = chore.current[list(stage.index(mover)), :3, 3].mean(axis=0) - \
            chore.current[list(stage.index(max(side_a, side_b, key=len))), :3, 3].mean(axis=0)
        away[2] = 0.0
        away = APPROACH_OFFSET_M * 1.5 * away / max(np.linalg.norm(away), 1e-9) + [0.0, 0.0, 0.05]
        end = stage.travel(stage.index(mover), make_pose(translation=away), change)
        stage.at_work -= set(mover)
        return change, max(end + 0.5, start + duration)
    comp_a, comp_b = before.component_of(a), before.component_of(b)
    planned = start + np.clip(config.mate_fraction + 0.1 * rng.normal(), 0.2, 0.9) * duration
    if comp_a == comp_b:  # closing a loop: the parts are in place; screw
        change = planned
        end = max(start + duration, change + fasten)
        stage.handled.append((stage.index([a, b]), start, end))
        return change, end
    a_at_work, b_at_work = bool(set(comp_a) & stage.at_work), bool(set(comp_b) & stage.at_work)
    if (b_at_work and not a_at_work) or (not a_at_work and not b_at_work and len(comp_b) > len(comp_a)):
        (a, comp_a), (b, comp_b) = (b, comp_b), (a, comp_a)  # the anchor: at the work place, else the larger
    anchor, mover = stage.index(comp_a), stage.index(comp_b)
    t = start
    if not set(comp_a) & stage.at_work:  # bring the first part to the work place
        centre = chore.current[list(anchor), :3, 3].mean(axis=0)
        place = make_pose(translation=WORK_PLACE + [*(rng.normal(size=2) * 0.05), 0.0]) @ \
            yaw_pose(rng.uniform(-0.3, 0.3)) @ make_pose(translation=-centre)
        t = stage.travel(anchor, place, t)
        stage.at_work |= set(comp_a)
    ia, ib = stage.index([a, b])
    slack = _small_pose(config.joint_slack_deg, config.joint_slack_m, rng, log=True)
    nominal = chore.current[ia] @ after.relative_pose(a, b)
    mated = nominal @ se3_exp(slack)
    direction = mated[:3, 3] - chore.current[list(anchor), :3, 3].mean(axis=0)
    direction[2] = 0.0
    approach = make_pose(translation=APPROACH_OFFSET_M * direction / max(np.linalg.norm(direction), 1e-9)
                         + [0.0, 0.0, 0.06]) @ mated
    carry = approach @ np.linalg.inv(chore.current[ib])
    align = rng.uniform(1.0, 2.5) * stage.slow
    carry_time = chore.travel_time(mover, carry, config.hand_speed_m_per_s, 1.0)
    t = max(t, planned - align - carry_time)  # until then: finding, picking up, orienting the part
    stage.handled.append((mover, start, t))
    t = stage.travel(mover, carry, t)
    chore.move_to(mover, t, t + align, ib, mated)
    change = t + align
    end = max(start + duration, change + fasten)
    tight_from, tight_to = change + 0.25 * (end - change), change + 0.85 * (end - change)
    chore.move_to(mover, tight_from, tight_to, ib, nominal @ se3_exp(config.slack_residual * slack))
    stage.handled.append((stage.index([a, b]), start, end))
    stage.at_work |= set(comp_b)
    return change, end


def _handled_mask(handled: Sequence[tuple[tuple[int, ...], float, float]], times: Array, num_parts: int) -> NDArray[np.bool_]:
    """(T, N) parts in the builder's hands at each time."""
    mask = np.zeros((len(times), num_parts), dtype=bool)
    for group, start, end in handled:
        inside = (times >= start) & (times <= end)
        mask[np.ix_(inside, list(group))] = True
    return mask


# ------------------------------------------------------------------------------ the recording
REPORTED_DECIMALS = 5
"""Decimals of a detection as the detector reports it: ``x, y, z`` to 10 micrometres and the
quaternion to 1e-5 (0.001 degrees), far below the detections' noise (millimetres, a degree).
Rounded so, the twin's files do not depend on the last bits of the floating-point environment
(numpy's SIMD kernels and the BLAS differ by CPU, by about 1e-14 here; a value then lands on
the other side of a rounding step with a chance of about 1e-9): unrounded, two machines wrote
values 1e-14 apart, and decoding them gave a main-job assembly accuracy of 76.4 on one and
77.0 on the other."""


def _record(model: AssemblyModel, bundles: dict[str, dict[int, Array]], true_cameras: dict[str, Array],
            events: PhysicalEvents, config: TwinConfig, rng: np.random.Generator) -> dict[str, MarkerTable]:
    """Marker detections per camera (:mod:`~factorasm.twins.chair.sensors`)."""
    parts = model.part_names
    ids = np.array([m for part in parts for m in bundles[part]])
    owner = np.repeat(np.arange(len(parts)), [len(bundles[p]) for p in parts])
    glued = np.array([bundles[p][m] @ _small_pose(config.marker_calibration_deg, config.marker_calibration_m, rng)
                      for p in parts for m in bundles[p]])
    layout = MarkerLayout(owner, glued, ids, part_boxes(model))
    camera = MarkerCamera(focal_px=config.focal_px)
    noise = MarkerNoise(config.marker_length_m, config.marker_noise_px, config.noise_correlation, config.flip_rate,
                        config.dropout, config.hand_occlusion, config.occlusion_persistence)
    times = events.times
    dt = 1.0 / config.frame_rate_hz
    sway = ornstein_uhlenbeck(len(times), dt, np.r_[[np.radians(config.head_sway_deg)] * 3, [config.head_sway_m] * 3], HEAD_SWAY_TIME_S, rng)
    heads = _look_down()[None] @ se3_exp(sway)
    events.rig = heads
    handled = events.handled
    hand_hidden = persistent_bernoulli(handled[:, owner], config.hand_occlusion, config.occlusion_persistence, rng)
    tables = {}
    for name, head_camera in true_cameras.items():
        seen, measured = detect_markers(events.poses, heads @ head_camera, handled, layout, camera, noise, hand_hidden, rng)
        frame, marker = np.nonzero(seen)  # row-major: time order, then marker order
        table = MarkerTable.from_poses(times[frame], ids[marker], measured[frame, marker])
        tables[name] = MarkerTable(table.timestamp, table.marker, np.round(table.values, REPORTED_DECIMALS))
    return tables


def _small_pose(sigma_deg: float, sigma_m: float, rng: np.random.Generator, log: bool = False) -> Array:
    """A random small rigid error ``Exp(xi)``, ``xi ~ N(0, diag(sigma_deg^2 I, sigma_m^2 I))``
    (its tangent ``xi`` (6,) when ``log``)."""
    xi = rng.normal(size=6) * np.r_[[np.radians(sigma_deg)] * 3, [sigma_m] * 3]
    return xi if log else se3_exp(xi)


def _table_pose(rng: np.random.Generator) -> Array:
    """A loose part on the table around the work place: turned about the vertical, in a band
    0.45-0.8 m further away or to the sides."""
    pose = yaw_pose(rng.uniform(-np.pi, np.pi))
    angle = rng.uniform(-0.45 * np.pi, 0.45 * np.pi)
    reach = rng.uniform(0.45, 0.8)
    pose[:3, 3] = WORK_PLACE + [reach * np.sin(angle), 0.6 * reach * np.cos(angle), 0.0]
    return pose


def _look_down() -> Array:
    """The head 1.6 m above the floor, 0.9 m behind the work area, looking down at it
    (OpenCV camera axes: z forward, y down)."""
    eye, target = np.array([0.0, -0.9, 1.6]), np.array([0.0, 0.35, 0.2])
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = eye
    return pose
