"""The blocks twin's performance: a build's steps turned into continuous motion and labels.

The table is the plane z = 0 (metres); the overhead camera looks down on it from 0.606 m, the
builder sits at the image's bottom edge (world -y), the basket of blocks is on the left
(world -x) and the reference model stands in the lower right, as in the paper's study
(Sec. V-B). Items moved by the :class:`~factorasm.twins.common.motion.Choreography` are the
N blocks (the model's part order) and the two hands (N: right, N + 1: left).

What a connect looks like: the hand hovers over the model (working out where the brick goes),
reaches for the brick (in the basket, on the table, or the whole model for a brick going
under), dwells (finding it, a log-normal time), grasps, lifts it clear, carries it at hand
speed to 3 cm above its slot, aligns it (another log-normal time), presses it down; the
**snap** (the physical state change) is the end of the press, the brick seated off its nominal
seat by the clutch play (:meth:`_Stage.play`); the hand lingers on it (a log-normal time),
sometimes presses a second time (a jolt, no state change), opens and withdraws. The other hand
may steady the model meanwhile. A disconnect grasps, pulls (the state change is the unsnap at
the start of the pull), carries the brick to a free spot on the table and lets go.

What the annotator marks (:func:`annotate`): an action from when they see the hand set off to
when they see it leave the brick, the end after the hand opens by the annotator's habit (drawn
once per video), every boundary off by a bounded few frames. Nothing places a boundary from the
state change: it falls inside its label because the hand is on the brick from before the snap
until after it opens (a test reads this off the written dataset). Between actions builders pause, slide or turn the model, or pick it up,
turn it in hand and put it down. Held things shake with physiological tremor (a sum of
sinusoids at 8-12 Hz, so every pose is a smooth function of time); nothing teleports.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import Action, AssemblyModel, AssemblyState
from factorasm.assembly.labels import LabelRow, rows_for_action
from factorasm.twins.blocks.bricks import HEIGHT_M, Slot, stack_joints
from factorasm.twins.blocks.annotator import annotate
from factorasm.twins.blocks.builder import Step
from factorasm.twins.blocks.config import BlocksTwinConfig
from factorasm.twins.common.motion import MIN_JERK_PEAK, Choreography, yaw_pose
from factorasm.twins.blocks.setting import (
    BASKET_CENTRE,
    PALM_DOWN,
    READY,
    REST,
    WORK_PLACE,
    initial_poses,
    reference_poses,
    skin_colour,
)
from factorasm.geometry.lie import se3_exp, so3_exp, so3_log
from factorasm.geometry.se3 import make_pose

Array = NDArray[np.float64]
GRASP_CLEARANCE_M = 0.015
APPROACH_M = 0.03
LIFT_M = 0.1
MAX_TURN_RAD_S = 4.0
"""Peak angular speed of a hand turning what it holds (a brisk wrist turn)."""


@dataclass
class Performance:
    """One simulated video, as only the simulator knows it (true time, seconds):

    ``labels`` the annotation rows (true time; the recorder shifts them by the camera's
    latency), ``changes`` (time, state after) of every physical state change, ``snaps``
    (time, moving blocks, the blocks they snap onto or off) of every snap or unsnap
    (block indices), ``duration``, and the motion:
    ``choreography`` (N + 2 items), ``grips`` per hand [(time, grip)], ``holds`` (items, start,
    end) of things in a hand (tremor), ``tremor`` (K, 3, 3) amplitude (rad), frequency (Hz) and
    phase of each hold's three sinusoids per axis, ``basket`` (4, 4), ``reference`` the
    reference model's brick poses by part, and ``skin`` the builder's sRGB skin colour."""

    model: AssemblyModel
    target: str
    labels: list[LabelRow]
    changes: list[tuple[float, AssemblyState]]
    snaps: list[tuple[float, tuple[int, ...], tuple[int, ...]]]
    duration: float
    choreography: Choreography
    grips: dict[str, list[tuple[float, float]]]
    holds: list[tuple[tuple[int, ...], float, float]]
    tremor: Array
    basket: Array
    reference: dict[str, Array]
    skin: tuple[float, float, float]

    @property
    def hands(self) -> dict[str, int]:
        return hand_items(self.model)

    def poses(self, times: Array) -> Array:
        """(T, N + 2, 4, 4) true world poses of the blocks and the hands at ``times``."""
        poses = self.choreography.poses(times)
        for (items, start, end), (amplitude, frequency, phase) in zip(self.holds, self.tremor):
            inside = (times > start) & (times < end)
            if not inside.any():
                continue
            t = times[inside]
            ramp = np.clip(np.minimum(t - start, end - t) / 0.2, 0.0, 1.0)[:, None]
            angles = ramp * (amplitude * np.sin(2 * np.pi * frequency * t[:, None] + phase))  # (K, 3)
            pivot = poses[inside][:, items[-1], :3, 3]  # about the hand (the last item)
            shake = np.tile(np.eye(4), (len(t), 1, 1))
            shake[:, :3, :3] = so3_exp(angles)
            shake[:, :3, 3] = pivot - np.einsum("kij,kj->ki", shake[:, :3, :3], pivot)
            poses[np.ix_(inside, list(items))] = shake[:, None] @ poses[np.ix_(inside, list(items))]
        return poses

    def grip(self, hand: str, times: Array) -> Array:
        """(T,) the hand's grip (0 open .. 1 closed), linear between its keyframes."""
        keys = self.grips[hand]
        return np.interp(times, [k[0] for k in keys], [k[1] for k in keys])

    def states_at(self, times: Array) -> list[AssemblyState]:
        """The true (physical) state at each time."""
        change_times = np.array([c[0] for c in self.changes])
        index = np.searchsorted(change_times, times, side="right")
        empty = AssemblyState.empty(self.model)
        return [self.changes[i - 1][1] if i else empty for i in index]


def hand_items(model: AssemblyModel) -> dict[str, int]:
    """The choreography's item index of each hand: after the N blocks."""
    n = len(model.part_names)
    return {"right": n, "left": n + 1}


@dataclass
class _Stage:
    """The planner's scene: where the lattice is, what is placed, who holds what, and when."""

    model: AssemblyModel
    config: BlocksTwinConfig
    rng: np.random.Generator
    chore: Choreography
    frame: Array | None = None  # T_world_lattice of the work area's stack
    stack: dict[str, Slot] = field(default_factory=dict)
    in_hand: dict[str, Slot] = field(default_factory=dict)
    grips: dict[str, list[tuple[float, float]]] = field(default_factory=lambda: {"right": [(0.0, 0.2)], "left": [(0.0, 0.2)]})
    holds: list[tuple[tuple[int, ...], float, float]] = field(default_factory=list)
    snaps: list[tuple[float, tuple[int, ...], tuple[int, ...]]] = field(default_factory=list)
    busy_hand: dict[str, float] = field(default_factory=lambda: {"right": 0.0, "left": 0.0})
    repressed: list[float] = field(default_factory=list)

    @property
    def hand(self) -> dict[str, int]:
        return hand_items(self.model)

    def grasp(self, hand: str, parts: Sequence[str], t: float) -> tuple[int, ...]:
        """From ``t`` the hand holds ``parts`` (ending what it held before); returns the held
        items (the parts, then the hand)."""
        self.release(hand, t)
        items = (*self.index(parts), self.hand[hand])
        self.holds.append((items, t, np.inf))
        return items

    def release(self, hand: str, t: float) -> None:
        """The hand lets go of whatever it holds at ``t``."""
        h = self.hand[hand]
        self.holds = [(items, start, t if end == np.inf and h in items else end) for items, start, end in self.holds]

    def snap(self, t: float, moving: Sequence[str], onto: Sequence[str]) -> None:
        """A snap (or unsnap) at ``t`` of the bricks ``moving`` onto (or off) ``onto``, and the
        jolts of the second presses :meth:`place` made since the last snap (same bricks)."""
        onto_items = self.index([p for p in onto if p not in moving])
        for when in (t, *self.repressed):
            self.snaps.append((when, self.index(moving), onto_items))
        self.repressed.clear()

    def index(self, parts: Sequence[str]) -> tuple[int, ...]:
        return tuple(self.model.part_names.index(p) for p in parts)

    def state(self) -> AssemblyState:
        return AssemblyState.from_joints(self.model, stack_joints(self.model, self.stack) | stack_joints(self.model, self.in_hand))

    def travel(self, items: tuple[int, ...], transform: Array, start: float, minimum: float = 0.3) -> float:
        """Move ``items`` by ``transform`` at hand speed, turning at most ``MAX_TURN_RAD_S``."""
        turn = float(np.linalg.norm(so3_log(transform[:3, :3])))
        minimum = max(minimum, MIN_JERK_PEAK * turn / MAX_TURN_RAD_S)
        seconds = self.chore.travel_time(items, transform, self.config.hand_speed_m_per_s, minimum)
        self.chore.move(items, start, start + seconds, transform)
        return start + seconds

    def move_to(self, items: tuple[int, ...], lead: int, target: Array, start: float, minimum: float = 0.3) -> float:
        return self.travel(items, target @ np.linalg.inv(self.chore.current[lead]), start, minimum)

    def set_grip(self, hand: str, start: float, value: float, seconds: float = 0.25) -> float:
        self.grips[hand] += [(start, self.grips[hand][-1][1]), (start + seconds, value)]
        return start + seconds

    def log_normal(self, median: float, log_sd: float | None = None) -> float:
        """A log-normal time of this median and log-sd (default the config's ``action_log_sd``),
        at most 5 medians."""
        log_sd = self.config.action_log_sd if log_sd is None else log_sd
        return float(median * min(np.exp(log_sd * self.rng.normal()), 5.0))

    def play(self) -> Array:
        """(4, 4) where a joined brick sits against its nominal seat: clutch play, ``N(0,
        clutch_play_mm^2)`` per horizontal axis, an exponential seat gap of mean
        ``seat_gap_mm`` above a full press, yaw ``N(0, clutch_yaw_deg^2)`` and tilts ``N(0,
        clutch_tilt_deg^2)`` about the horizontal axes (knobs of
        :class:`~factorasm.twins.blocks.config.BlocksTwinConfig`)."""
        config, rng = self.config, self.rng
        shift = [*(rng.normal(size=2) * config.clutch_play_mm * 1e-3), rng.exponential(config.seat_gap_mm * 1e-3)]
        turn = np.radians([*(rng.normal(size=2) * config.clutch_tilt_deg), rng.normal() * config.clutch_yaw_deg])
        return make_pose(translation=shift) @ se3_exp([*turn, 0.0, 0.0, 0.0])

    def hover(self, hand: str, start: float) -> float:
        """Before fetching, the hand hovers 3-6 cm over the model's top for a log-normal time of
        median ``hover_median_s`` (the builder works out where the next brick goes); returns when
        it sets off for the brick. No model yet: nothing to hover over."""
        if not self.stack or self.config.hover_median_s <= 0:
            return start
        h, rng = self.hand[hand], self.rng
        items = list(self.index(list(self.stack)))
        centre, top = self.chore.current[items, :3, 3].mean(axis=0), self.chore.current[items, 2, 3].max()
        over = make_pose(translation=[*(centre[:2] + rng.normal(size=2) * 0.01), top + HEIGHT_M + rng.uniform(0.03, 0.06)])
        t = self.move_to((h,), h, over @ yaw_pose(np.pi / 2 + rng.normal() * 0.3) @ PALM_DOWN, start, minimum=0.3)
        return t + self.log_normal(self.config.hover_median_s)

    def grasp_pose(self, pose: Array, height: float = HEIGHT_M) -> Array:
        """A palm-down hand over a brick's top at ``pose``, fingers turned as near world +y as
        a quarter turn of the brick allows."""
        best = None
        for quarter in range(4):
            hand = pose @ make_pose(translation=[0, 0, height + GRASP_CLEARANCE_M]) @ yaw_pose(quarter * np.pi / 2) \
                @ PALM_DOWN
            score = hand[1, 0]
            if best is None or score > best[0]:
                best = (score, hand)
        return best[1]

    def fetch(self, hand: str, parts: Sequence[str], top: str, start: float, dwell: float) -> tuple[float, float]:
        """Reach for ``parts`` (grasped at ``top``), dwell, grasp, lift clear; returns the
        times the grasp closed and the lift ended."""
        h = self.hand[hand]
        t = self.move_to((h,), h, self.grasp_pose(self.chore.current[self.index([top])[0]], self._top_height(parts, top)), start)
        t = self.set_grip(hand, t + dwell, 1.0)
        lifted = self.travel(self.grasp(hand, parts, t), make_pose(translation=[0, 0, LIFT_M]), t, minimum=0.4)
        return t, lifted

    def _top_height(self, parts: Sequence[str], top: str) -> float:
        """Height of the highest of ``parts`` over ``top``'s frame (where the palm goes)."""
        base = self.chore.current[self.index([top])[0]]
        heights = [(np.linalg.inv(base) @ self.chore.current[i])[2, 3] for i in self.index(parts)]
        return max(heights) + HEIGHT_M

    def place(self, hand: str, parts: Sequence[str], lead: str, target: Array, start: float, align: float,
              press: bool) -> tuple[float, float]:
        """Carry ``parts`` so that ``lead`` ends at ``target``: above it, align, press (or set
        down); hold, open, withdraw. Returns (contact time, time the hand is open)."""
        h = self.hand[hand]
        group = (*self.index(parts), h)
        i = self.index([lead])[0]
        t = self.move_to(group, i, make_pose(translation=[0, 0, APPROACH_M]) @ target, start)
        t = self.move_to(group, i, make_pose(translation=[0, 0, 0.004]) @ target, t, minimum=align)
        contact = self.move_to(group, i, target, t, minimum=0.12 if press else 0.25)
        self.release(hand, contact)
        if not press:
            return contact, self.set_grip(hand, contact + self.rng.uniform(0.15, 0.5), 0.2)
        held = contact + self.log_normal(self.config.linger_median_s, self.config.linger_log_sd)
        if self.rng.random() < self.config.repress_rate:  # lifts the palm a few mm and presses again
            lifted = self.travel((h,), make_pose(translation=[0.0, 0.0, 0.006]), held, minimum=0.12)
            again = self.travel((h,), make_pose(translation=[0.0, 0.0, -0.006]), lifted, minimum=0.12)
            self.repressed.append(again)
            held = again + self.log_normal(self.config.linger_median_s / 2, self.config.linger_log_sd)
        return contact, self.set_grip(hand, held, 0.2)

    def withdraw(self, hand: str, start: float, rest: bool = False) -> float:
        """Take the hand back to where it waits (off the table when ``rest``)."""
        h = self.hand[hand]
        rest = make_pose(translation=(REST if rest else READY)[hand]) @ yaw_pose(np.pi / 2) @ PALM_DOWN
        end = self.move_to((h,), h, rest, start)
        self.busy_hand[hand] = end
        return end

    def lattice_pose(self, slot: Slot) -> Array:
        return self.frame @ slot.pose()

    def steady_pose(self, parts: Sequence[str]) -> Array:
        """Where the left hand holds ``parts`` (the model as it stands): palm down on its top, at
        a corner towards the builder."""
        centre = self.chore.current[list(self.index(parts)), :3, 3].mean(axis=0)
        top = max(self.chore.current[i, 2, 3] for i in self.index(parts))
        return make_pose(translation=[centre[0] - 0.03, centre[1] - 0.035, top + HEIGHT_M + 0.015]) \
            @ yaw_pose(np.pi / 2 + 0.4) @ PALM_DOWN

    def cover_pose(self, parts: Sequence[str]) -> Array:
        """Where the left hand holds ``parts`` while the right fetches a brick: palm down over
        the model's middle, resting on its top, fingers away from the builder."""
        centre = self.chore.current[list(self.index(parts)), :3, 3].mean(axis=0)
        top = max(self.chore.current[i, 2, 3] for i in self.index(parts))
        return make_pose(translation=[centre[0], centre[1] - 0.01, top + HEIGHT_M + 0.015]) @ yaw_pose(np.pi / 2) \
            @ PALM_DOWN

    def steady(self, pose: Array, start: float, until: float, cover: tuple[Array, float] | None = None) -> None:
        """The left hand goes to ``pose`` from ``start`` (as soon as it is free), grips until
        ``until``, opens and goes back; if it cannot be there before ``until``, it goes back.
        With ``cover`` (a pose and a time), it first holds the model at that pose until that
        time (while the right hand fetches), then moves aside to ``pose``."""
        h = self.hand["left"]
        begin = max(start, self.busy_hand["left"])
        if cover is not None:
            begin = max(self.set_grip("left", self.move_to((h,), h, cover[0], begin, minimum=0.4), 0.3), cover[1])
        reach = self.move_to((h,), h, pose, begin, minimum=0.3 if cover is not None else 0.4)
        if reach < until:
            gripped = self.set_grip("left", reach, 0.5)
            self.withdraw("left", self.set_grip("left", max(until, gripped), 0.2) + 0.1)
        else:
            self.withdraw("left", reach)


def perform(model: AssemblyModel, target: str, target_stack: dict[str, Slot], steps: Sequence[Step],
            config: BlocksTwinConfig, rng: np.random.Generator) -> Performance:
    """Turn a build into motion, labels and state changes (module docstring)."""
    basket = make_pose(translation=BASKET_CENTRE) @ yaw_pose(rng.uniform(-0.1, 0.1))
    stage = _Stage(model, config, rng, Choreography(initial_poses(model, basket, rng)))
    labels: list[LabelRow] = []
    changes: list[tuple[float, AssemblyState]] = []
    t, previous_end = 0.5 + rng.exponential(1.0), 0.0
    habit = rng.uniform(0.0, config.annotator_habit_s)  # this video's annotator
    for step in steps:
        t += stage.log_normal(config.gap_median_s)
        if not stage.in_hand:  # a brick held up waits in the hand: no pause, no moving the model
            if rng.random() < config.pause_rate:
                t = stage.withdraw("right", max(t, stage.busy_hand["right"]), rest=True) + stage.log_normal(config.pause_median_s)
            t = _between(stage, t)
        before = stage.state()
        start, change, end = _do(stage, step, max(t, stage.busy_hand["right"]))
        after, t = stage.state(), end
        if after == before:
            continue
        changes.append((change, after))
        label_start, label_end = annotate(start, end, previous_end, habit, config.annotator_jitter_s, rng)
        action = Action(model, added=after.joints - before.joints, removed=before.joints - after.joints)
        labels += rows_for_action(action, label_start, label_end)
        previous_end = label_end
    duration = max(t, previous_end, stage.busy_hand["left"], stage.busy_hand["right"]) + 1.0 + rng.exponential(2.0)
    if any(end == np.inf for _, _, end in stage.holds):
        raise RuntimeError("a hand still holds something at the end of the video")
    tremor = np.array([[np.radians(config.tremor_deg) * rng.uniform(0.5, 1.5, 3), rng.uniform(8.0, 12.0, 3),
                        rng.uniform(0, 2 * np.pi, 3)] for _ in stage.holds]).reshape(-1, 3, 3)
    for hand in stage.grips:
        stage.grips[hand].append((duration, stage.grips[hand][-1][1]))
    return Performance(model, target, labels, changes, stage.snaps, duration, stage.chore, stage.grips, stage.holds,
                       tremor, basket, reference_poses(target_stack, rng), skin_colour(rng))


def _do(stage: _Stage, step: Step, start: float) -> tuple[float, float, float]:
    """Perform one step from ``start``: (label start, state-change or contact time, the time
    the hand is open again)."""
    config, rng = stage.config, stage.rng
    dwell = stage.log_normal(config.attach_median_s / 2)
    align = stage.log_normal(config.attach_median_s / 2)
    if step.kind == "disconnect":
        return _pull(stage, step, start, stage.log_normal(config.attach_median_s * config.detach_ratio))
    if step.in_hand and step.kind == "position":  # hold a brick up in the right hand
        _, t = stage.fetch("right", [step.part], step.part, start, dwell)
        air = make_pose(translation=WORK_PLACE + [0.09, -0.09, 0.12]) @ yaw_pose(rng.uniform(-0.5, 0.5))
        t = stage.move_to((*stage.index([step.part]), stage.hand["right"]), stage.index([step.part])[0], air, t)
        stage.in_hand[step.part] = step.slot
        stage.busy_hand["right"] = t
        return start, t, t
    if step.in_hand:  # the left hand presses a brick onto the one held up
        held = list(stage.in_hand)
        pose = stage.chore.current[stage.index(held[:1])[0]] @ np.linalg.inv(stage.in_hand[held[0]].pose()) \
            @ step.slot.pose() @ stage.play()
        begin = max(start, stage.busy_hand["left"])
        _, t = stage.fetch("left", [step.part], step.part, begin, dwell)
        change, opened = stage.place("left", [step.part], step.part, pose, t, align, press=True)
        stage.in_hand[step.part] = step.slot
        stage.grasp("right", [*held, step.part], change)  # the right hand now holds the pair
        stage.snap(change, [step.part], held)
        stage.withdraw("left", opened)
        return begin, change, opened
    if step.kind == "position":
        if stage.frame is None:
            stage.frame = make_pose(translation=WORK_PLACE + [*(rng.normal(size=2) * 0.03), -step.slot.level * HEIGHT_M]) \
                @ yaw_pose(rng.uniform(-np.pi, np.pi))
        _, t = stage.fetch("right", [step.part], step.part, start, dwell)
        contact, opened = stage.place("right", [step.part], step.part, stage.lattice_pose(step.slot), t, 0.3, press=False)
        stage.stack[step.part] = step.slot
        stage.withdraw("right", opened)
        return start, contact, opened
    if min(s.level for s in stage.stack.values()) >= step.slot.level and not step.carried:
        return _under(stage, step, start, dwell, align)
    slots = {step.part: step.slot, **{p: stage.in_hand[p] for p in step.carried}}
    model_parts = list(stage.stack)
    hold = (stage.steady_pose(model_parts), stage.cover_pose(model_parts)) if rng.random() < config.steady_rate else None
    if step.carried:
        t = start  # the pair is already in the right hand
        stage.in_hand.clear()
    else:
        _, t = stage.fetch("right", [step.part], step.part, stage.hover("right", start), dwell)
    stage.stack.update(slots)
    seat = stage.lattice_pose(step.slot) @ stage.play()
    change, opened = stage.place("right", list(slots), step.part, seat, t, align, press=True)
    if hold is not None:  # holds the model while the right hand fetches, moves aside as the brick comes
        stage.steady(hold[0], start, change + 0.2, cover=(hold[1], t))
    stage.snap(change, list(slots), stage.state().component_of(step.part))
    stage.withdraw("right", opened)
    return start, change, opened


def _under(stage: _Stage, step: Step, start: float, dwell: float, align: float) -> tuple[float, float, float]:
    """Put the brick on the table beside the model (unlabelled), then lift the model (one
    component, the builder's rule) onto it."""
    model_parts = list(stage.stack)
    centre = stage.chore.current[list(stage.index(model_parts)), :3, 3].mean(axis=0)
    yaw = np.arctan2(stage.frame[1, 0], stage.frame[0, 0]) + step.slot.quarter * np.pi / 2
    beside = make_pose(translation=[centre[0] + 0.11, centre[1] + stage.rng.normal() * 0.02, 0.0]) @ yaw_pose(yaw)
    _, t = stage.fetch("right", [step.part], step.part, start, dwell * 0.5)
    _, opened = stage.place("right", [step.part], step.part, beside, t, 0.3, press=False)
    label_start = stage.withdraw("right", opened) + stage.rng.uniform(0.2, 1.0)
    top = max(model_parts, key=lambda p: stage.chore.current[stage.index([p])[0], 2, 3])
    _, t = stage.fetch("right", model_parts, top, label_start, dwell * 0.5)
    new_frame = stage.chore.current[stage.index([step.part])[0]] @ np.linalg.inv(step.slot.pose() @ stage.play())
    anchor = model_parts[0]
    change, opened = stage.place("right", model_parts, anchor, new_frame @ stage.stack[anchor].pose(), t, align, press=True)
    stage.frame = new_frame
    stage.stack[step.part] = step.slot
    stage.snap(change, model_parts, [step.part])
    stage.withdraw("right", opened)
    return label_start, change, opened


def _pull(stage: _Stage, step: Step, start: float, dwell: float) -> tuple[float, float, float]:
    """Grasp an uncovered brick, pull it off (the unsnap), set it down on a free spot."""
    side = [p for p in stage.state().component_of(step.part) if p != step.part]
    rest = [p for p in stage.stack if p != step.part]
    hold = stage.steady_pose(rest) if rest and stage.rng.random() < stage.config.steady_rate else None
    grasped, t = stage.fetch("right", [step.part], step.part, stage.hover("right", start), dwell)
    if hold is not None:
        stage.steady(hold, start, grasped + 0.2)
    change = grasped  # the unsnap: the pull starts as the grasp closes; until then nothing moves
    stage.snap(change, [step.part], side)
    del stage.stack[step.part]
    _, opened = stage.place("right", [step.part], step.part, _free_spot(stage), t, 0.3, press=False)
    stage.withdraw("right", opened)
    return start, change, opened


def _between(stage: _Stage, t: float) -> float:
    """Between actions: slide and turn the model, or pick it up, turn it in hand, put it down."""
    config, rng = stage.config, stage.rng
    parts = list(stage.stack)
    if len(parts) < 2 or len(stage.state().component_of(parts[0])) != len(parts):
        return t
    lift = rng.random() < config.lift_rate
    if not lift and rng.random() >= config.reposition_rate:
        return t
    t = max(t, stage.busy_hand["right"])
    top = max(parts, key=lambda p: stage.chore.current[stage.index([p])[0], 2, 3])
    anchor = stage.index([parts[0]])[0]
    before = stage.chore.current[anchor].copy()
    _, t = stage.fetch("right", parts, top, t, 0.2)
    group = (*stage.index(parts), stage.hand["right"])
    if lift:  # turn it over in hand and back
        tilt = se3_exp([*(rng.normal(size=2) * 0.5), 0.0, 0.0, 0.0, 0.0])
        pivot = stage.chore.current[anchor, :3, 3]
        turn = make_pose(translation=pivot) @ tilt @ make_pose(translation=-pivot)
        t = stage.travel(group, turn, t, minimum=0.8) + rng.uniform(0.5, 2.0)
        t = stage.travel(group, np.linalg.inv(turn), t, minimum=0.8)
    shift = make_pose(translation=[*(rng.normal(size=2) * 0.03), 0.0])
    centre = before[:3, 3]
    target = shift @ make_pose(translation=centre) @ yaw_pose(rng.uniform(-1.2, 1.2)) @ make_pose(translation=-centre) @ before
    _, opened = stage.place("right", parts, parts[0], target, t, 0.3, press=False)
    stage.frame = target @ np.linalg.inv(before) @ stage.frame
    return stage.withdraw("right", opened)


def _free_spot(stage: _Stage) -> Array:
    """A pose on the table 10-16 cm from the work place, clear of the basket and the reference."""
    centre = stage.chore.current[list(stage.index(list(stage.stack))), :3, 3].mean(axis=0) if stage.stack else WORK_PLACE
    for _ in range(100):
        angle = stage.rng.uniform(-np.pi / 2, np.pi / 2)
        spot = centre[:2] + stage.rng.uniform(0.10, 0.16) * np.array([np.sin(angle), np.cos(angle)])
        taken = np.linalg.norm(stage.chore.current[: len(stage.model.part_names), :2, 3] - spot, axis=1).min()
        if taken > 0.07 and abs(spot[0]) < 0.3 and abs(spot[1]) < 0.22:
            break
    return make_pose(translation=[*spot, 0.0]) @ yaw_pose(stage.rng.uniform(-np.pi, np.pi))


