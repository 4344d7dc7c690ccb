"""The DUPLO blocks twin: the paper's block-building study (Sec. V-B) in the dataset format.

The real recordings (145 videos of builders copying six abstract DUPLO models from 8 blocks,
an overhead PrimeSense Carmine RGB-D camera at 240x320 and 30 Hz, an IMU in every block at
50 Hz, every sample stamped when the recording computer received it, keyframes for 61 videos)
are private. The twin behaves like them from stated assumptions
(:class:`~factorasm.twins.blocks.config.BlocksTwinConfig`):

- **builders** (:mod:`~.builder`) copy one of six targets (:mod:`~.targets`) in varied orders,
  with mistakes they undo, partial disassembly and pairs joined in hand;
- **the performance** (:mod:`~.scene`): continuous motion of blocks and hands, the state
  changes (snaps) strictly inside the labelled actions;
- **IMUs** (:mod:`~.imu`) from the true motion, through sensor, clock and radio;
- **RGB-D** rendered by the twin's own OpenGL scene renderer with structured-light and camera
  effects (:mod:`factorasm.twins.blocks.rgbd`; the image factor registers with another);
  frames are stored at ``stored_rate_hz`` plus every keyframe, stamped with the capture time
  plus the camera's delay and jitter. Labels are in that same receive-time base.
- **keyframes**: for each state segment, the least-occluded of the frames searched
  (``search_rate_hz``): the most of the model's pixels visible with the hands in view, against
  the same frame rendered without them.

What only the simulator knows goes to ``truth/VIDEO.npz`` beside the videos (never read by the
loaders or the factors; video names do not say the target either): the target, per stored frame its true capture time, the blocks' true poses and the
index of the true state (``states`` holds each state's joints as label text), the physical
state-change times, and per searched frame (``search_frames``, ``search_stamps_s``) the
model's visible and unoccluded pixel counts (at half resolution).
"""

from __future__ import annotations

import json
import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState, load_model
from factorasm.assembly.actions import Action
from factorasm.assembly.labels import LabelRow, rows_for_action
from factorasm.data.format.dataset import write_manifest, write_video
from factorasm.data.format.streams import (
    ImuSettings,
    Keyframe,
    RGBDFrame,
    RGBDSettings,
    VideoStreams,
    state_segments,
)
from factorasm.twins.blocks.bricks import BLOCKS_MODEL
from factorasm.twins.blocks.builder import BuildHabits, plan_build
from factorasm.twins.blocks.config import BlocksTwinConfig
from factorasm.twins.blocks.imu import imu_tables
from factorasm.twins.blocks.scene import Performance, perform
from factorasm.twins.blocks.targets import target_stacks
from factorasm.twins.common.knobs import config_dict
from factorasm.twins.blocks.hands import Hand
from factorasm.twins.blocks.rgbd import Brick, RGBDCamera, Scene, SceneRenderer, visible_without_hands
from factorasm.twins.blocks.structured_light import SensorEffects, sense
from factorasm.errors import FactorasmError
from factorasm.processes import check_main_guard, exit_with_parent

Array = NDArray[np.float64]
CAMERA_NAME = "overhead"
SHOULDERS = {"right": np.array([0.2, -0.55, 0.35]), "left": np.array([-0.2, -0.55, 0.35])}
FOREARM_M = 0.27
BLUR_S = 1.0 / 90.0
"""Half the exposure over which a frame's motion blur is averaged (3 sub-frames)."""


@dataclass(frozen=True)
class VideoSummary:
    """What the statistics need from one generated video: its name and target, whether it is keyframed,
    the canonical keys of its labelled states, and the per searched frame during actions the
    model's visible and unoccluded pixel counts."""

    name: str
    target: str
    keyframed: bool
    states: tuple[str, ...]
    visible: tuple[int, ...]
    unoccluded: tuple[int, ...]


def simulate_duplo_blocks(out: str | Path, seed: int = 0, config: BlocksTwinConfig | None = None,
                          workers: int = 1, progress: Callable[[Iterator[VideoSummary], int], Iterator[VideoSummary]]
                          = lambda summaries, total: summaries) -> Path:
    """Write the twin to ``out`` and return its root (module docstring). Videos are generated
    ``workers`` at a time in spawned processes, each from its own seed ``(seed, video index)``,
    so the dataset does not depend on ``workers``. ``progress`` wraps the stream of finished
    videos (e.g. a tqdm bar). Each finished video is complete on disk with its
    ``truth/NAME.json``; run again into the same folder with the same seed and knobs, only the
    videos not finished are generated (a crashed run keeps what it finished). A folder holding a
    twin of another seed or knobs is refused."""
    config = config or BlocksTwinConfig()
    root = Path(out)
    (root / "truth").mkdir(parents=True, exist_ok=True)
    _claim(root, seed, config)
    names = [f"v{k:03d}" for k in range(int(config.videos))]
    camera = RGBDCamera()
    rgbd = RGBDSettings(CAMERA_NAME, camera.width, camera.height, camera.matrix(), np.array(camera.distortion),
                        0.001, config.rgbd_rate_hz, camera.T_world_camera)
    model = load_model(BLOCKS_MODEL)
    write_manifest(root, "duplo_blocks_twin", BLOCKS_MODEL, config.rgbd_rate_hz, {CAMERA_NAME: camera.T_world_camera}, {},
                   names, rgbd=rgbd, imu=ImuSettings(config.imu_rate_hz, tuple(model.part_names)))
    keyframed = set(np.random.default_rng([seed, 1 << 20]).choice(len(names), int(config.keyframed_videos), replace=False).tolist())
    targets = draw_targets(seed, int(config.videos))
    tasks = [(str(root), name, targets[k], seed, k, config, k in keyframed) for k, name in enumerate(names)
             if not (root / "truth" / f"{name}.json").exists()]
    if workers > 1 and len(tasks) > 1:
        check_main_guard()
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init) as pool:
            list(progress(pool.map(_generate_task, tasks), len(tasks)))
    else:
        list(progress(map(_generate_task, tasks), len(tasks)))
    summaries = [json.loads((root / "truth" / f"{name}.json").read_text()) for name in names]
    (root / "truth" / "summary.json").write_text(json.dumps(summaries, indent=0))
    return root


def _claim(root: Path, seed: int, config: BlocksTwinConfig) -> None:
    """Record the seed and knobs in ``truth/config.json``, or check them against a run's there."""
    path = root / "truth" / "config.json"
    wanted = {"seed": seed, "knobs": config_dict(config)}
    if path.exists():
        found = json.loads(path.read_text())
        if found != wanted:
            changed = sorted(k for k in wanted["knobs"] if found.get("knobs", {}).get(k) != wanted["knobs"][k])
            raise FactorasmError(f"{root} holds a twin of another configuration (seed {found.get('seed')} against "
                                 f"{seed}; knobs that differ: {', '.join(changed) or 'none'}); pass --overwrite to "
                                 f"replace it, or choose another --out")
    else:
        path.write_text(json.dumps(wanted, indent=1))


def draw_targets(seed: int, videos: int) -> list[str]:
    """The target of each of ``videos`` videos, drawn by ``seed``: each of the six about equally
    often (a seeded shuffle of the six repeated), in an order that neither the index nor the name
    (``vNNN``) says anything about; only ``truth/`` does."""
    names = list(_TARGET_NAMES)
    repeated = [names[k % len(names)] for k in range(videos)]
    return [repeated[k] for k in np.random.default_rng([seed, 1 << 21]).permutation(videos)]


_TARGET_NAMES = ("crossed_tower", "bridge", "staircase", "pyramid", "wall", "twin_towers")
_RENDERER: SceneRenderer | None = None


def _worker_init() -> None:
    """A pool worker: ends with its parent, and renders on one thread (Mesa's llvmpipe would
    start a thread per core in every worker, and the workers already fill the cores)."""
    exit_with_parent()
    os.environ.setdefault("LP_NUM_THREADS", "1")


def _generate_task(task: tuple[str, str, str, int, int, BlocksTwinConfig, bool]) -> VideoSummary:
    global _RENDERER
    if _RENDERER is None:
        _RENDERER = SceneRenderer(RGBDCamera())
    root, name, target, seed, index, config, keyframed = task
    return generate_video(Path(root), name, target, np.random.default_rng([seed, index]), config, keyframed, _RENDERER)


@dataclass
class SimulatedVideo:
    """One simulated video before it is written: its ``labels`` (receive time) and ``streams``
    (RGB-D frames rendered lazily as they are consumed, IMU tables, keyframes), and what only the
    simulator knows: the ``performance``, the frames' true ``capture`` times (F,) and receive
    ``stamps`` (F,) at the camera's rate, the ``stored`` frame indices, and the ``search`` ed
    frames with the model's ``visible`` and ``unoccluded`` pixel counts, and the camera's
    ``delay_s`` (receive time minus capture time, before jitter; the labels are shifted by it)."""

    name: str
    keyframed: bool
    labels: list[LabelRow]
    streams: VideoStreams
    performance: Performance
    capture: Array
    stamps: Array
    stored: list[int]
    search: NDArray[np.intp]
    visible: NDArray[np.int64]
    unoccluded: NDArray[np.int64]
    delay_s: float

    def summary(self) -> VideoSummary:
        during = _during_actions(self.labels, self.stamps[self.search])
        states = {str(s.canonical_key()) for s in _label_states(self.performance.model, self.performance)}
        return VideoSummary(self.name, self.performance.target, self.keyframed, tuple(sorted(states)),
                            tuple(int(v) for v in self.visible[during]), tuple(int(u) for u in self.unoccluded[during]))


def simulate_video(name: str, target: str, rng: np.random.Generator, config: BlocksTwinConfig, keyframed: bool,
                   renderer: SceneRenderer) -> SimulatedVideo:
    """Simulate one video (module docstring) of a builder copying ``target`` (a name of
    :data:`~factorasm.twins.blocks.targets.TARGETS`)."""
    model = load_model(BLOCKS_MODEL)
    stacks = target_stacks(model)
    habits = BuildHabits(config.error_rate, config.wrong_slot_share, config.disassembly_rate, config.level_bias,
                         config.under_weight, config.subassembly_rate, config.late_notice)
    performance = perform(model, target, stacks[target], plan_build(model, stacks[target], habits, rng), config, rng)
    imus = imu_tables(performance, config, rng)
    period = 1.0 / config.rgbd_rate_hz
    capture = rng.uniform(0, period) + np.arange(int(performance.duration / period) - 1) * period
    delay = config.camera_latency_ms * 1e-3
    stamps = _strictly_increasing(np.round(capture + delay + rng.exponential(0.003, len(capture)), 6))
    labels = [_shifted(row, delay) for row in performance.labels]
    colors = _brick_colors(model, rng)
    grid = np.arange(0, len(capture), max(1, round(config.rgbd_rate_hz / config.search_rate_hz)))
    if keyframed:  # every segment's frames, its middle one included (short segments hold no grid frame)
        middles = [int(np.argmin(np.abs(stamps - (a + min(b, stamps[-1])) / 2)))
                   for a, b in state_segments(labels, last=float(stamps[-1]))]
        search = np.union1d(grid, middles)
    else:  # occlusion during actions only
        search = grid[_during_actions(labels, stamps[grid])]
    visible, unoccluded = _occlusion(renderer, performance, capture[search], colors)
    keys = _keyframes(labels, stamps, search, visible, unoccluded) if keyframed else {}
    every = max(1, round(config.rgbd_rate_hz / config.stored_rate_hz))
    stored = sorted(set(range(0, len(capture), every)) | set(keys.values()))
    frames = _frames(renderer, performance, capture, stamps, stored, colors, SensorEffects(), rng)
    keyframes = [Keyframe(segment, float(stamps[k])) for segment, k in sorted(keys.items())]
    return SimulatedVideo(name, keyframed, labels, VideoStreams(rgbd=frames, imus=imus, keyframes=keyframes), performance,
                          capture, stamps, stored, search, visible, unoccluded, delay)


def generate_video(root: Path, name: str, target: str, rng: np.random.Generator, config: BlocksTwinConfig,
                   keyframed: bool, renderer: SceneRenderer) -> VideoSummary:
    """Simulate one video and write it: its folder, ``truth/NAME.npz`` and, last (it marks the
    video finished), ``truth/NAME.json``, its summary, which is returned."""
    video = simulate_video(name, target, rng, config, keyframed, renderer)
    write_video(root, name, {}, video.labels, video.streams)
    _write_truth(root, video)
    summary = video.summary()
    staging = root / "truth" / f".{name}.json"
    staging.write_text(json.dumps(summary.__dict__))
    os.replace(staging, root / "truth" / f"{name}.json")
    return summary


def _strictly_increasing(stamps: Array) -> Array:
    """Receive stamps in arrival order, each at least a microsecond after the one before."""
    out = stamps.copy()
    for k in range(1, len(out)):
        out[k] = max(out[k], round(out[k - 1] + 1e-6, 6))
    return out


def _shifted(row: LabelRow, delay: float) -> LabelRow:
    """A label row moved by the camera's delay (annotators label the received video)."""
    return replace(row, start=round(row.start + delay, 3), end=round(row.end + delay, 3))


def _label_states(model: AssemblyModel, performance: Performance) -> list[AssemblyState]:
    return [AssemblyState.empty(model), *(state for _, state in performance.changes)]


def _brick_colors(model: AssemblyModel, rng: np.random.Generator) -> dict[str, tuple[float, float, float]]:
    """Each block's colour: its model colour with a small brick-to-brick variation (moulding
    batches, fading), fixed per video."""
    return {p: tuple(float(v) for v in np.clip(np.array(model.part_colors[p]) * rng.uniform(0.94, 1.06, 3), 0, 1))
            for p in model.part_names}


class SceneTrack:
    """The scenes of one performance at given true times, their poses and grips computed in one
    vectorised pass: ``scene(i)`` is the scene at ``times[i]`` (the blocks, the reference model,
    the basket and, with ``hands``, the hands with their forearms)."""

    def __init__(self, performance: Performance, times: Array, colors: dict[str, tuple[float, float, float]]) -> None:
        self.performance, self.times, self.colors = performance, np.asarray(times, dtype=np.float64), colors
        self.poses = performance.poses(self.times)
        self.grips = {hand: performance.grip(hand, self.times) for hand in performance.hands}
        model = performance.model
        self._reference = [Brick(model.part_type_of[p], pose, colors[p], 1000 + k)
                           for k, (p, pose) in enumerate(performance.reference.items())]

    def scene(self, i: int, hands: bool = True) -> Scene:
        performance, poses = self.performance, self.poses[i]
        model = performance.model
        bricks = [Brick(model.part_type_of[p], poses[k], self.colors[p], k) for k, p in enumerate(model.part_names)]
        drawn = []
        for hand, item in performance.hands.items() if hands else ():
            towards = SHOULDERS[hand] - poses[item, :3, 3]
            elbow = poses[item, :3, 3] + FOREARM_M * towards / np.linalg.norm(towards)
            drawn.append(Hand(poses[item], elbow, float(self.grips[hand][i]), performance.skin, right=hand == "right"))
        return Scene(bricks + self._reference, drawn, performance.basket)


def _frames(renderer: SceneRenderer, performance: Performance, capture: Array, stamps: Array, stored: list[int], colors,
            effects: SensorEffects, rng: np.random.Generator) -> Iterator[RGBDFrame]:
    """The stored frames, each the mean of three sub-frame renders over its exposure, sensed."""
    offsets = np.array([-BLUR_S, 0.0, BLUR_S])
    track = SceneTrack(performance, (capture[stored][:, None] + offsets).ravel(), colors)
    for n, k in enumerate(stored):
        rendered = renderer.render_blurred([track.scene(3 * n + j) for j in range(3)])
        rgb, depth = sense(rendered, renderer.camera, effects, rng)
        yield RGBDFrame(k, float(stamps[k]), rgb, depth)


def _occlusion(renderer: SceneRenderer, performance: Performance, times: Array, colors) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Per time, the model's pixels visible with the hands and without them; the model is every
    block with a joint in the true state."""
    visible, unoccluded = np.zeros(len(times), dtype=np.int64), np.zeros(len(times), dtype=np.int64)
    model = performance.model
    track = SceneTrack(performance, times, colors)
    for i, state in enumerate(performance.states_at(times)):
        joined = sorted({model.part_names.index(p) for j in state.joints for p in (j.part_a, j.part_b)})
        if not joined:
            continue
        scene = track.scene(i)
        with_hands, without = renderer.instance_counts(scene), visible_without_hands(renderer, scene)
        visible[i], unoccluded[i] = sum(with_hands[k] for k in joined), sum(without[k] for k in joined)
    return visible, unoccluded


def hidden_during_actions(performance: Performance, renderer: SceneRenderer, rng: np.random.Generator,
                          rate_hz: float = 2.0) -> Array:
    """(K,) the share of the model's pixels hidden by the hands, ``1 - visible / unoccluded``,
    at times ``rate_hz`` apart inside the labelled actions where the model has pixels (brick
    colours drawn from ``rng``): what ``factorasm stats`` reports as occlusion, without writing
    a video (for calibrating the hands' habits)."""
    times = np.arange(0.0, performance.duration, 1.0 / rate_hz)
    times = times[_during_actions(performance.labels, times)]
    visible, unoccluded = _occlusion(renderer, performance, times, _brick_colors(performance.model, rng))
    seen = unoccluded > 0
    return 1.0 - visible[seen] / unoccluded[seen]


def _keyframes(labels, stamps: Array, search: NDArray[np.intp], visible, unoccluded) -> dict[int, int]:
    """Segment index -> frame index of its least-occluded searched frame (the largest visible
    share of the model; where the state has no joints, the first searched frame)."""
    keys = {}
    share = np.where(unoccluded > 0, visible / np.maximum(unoccluded, 1), 0.0)
    for segment, (start, end) in enumerate(state_segments(labels, last=float(stamps[-1]))):
        inside = np.flatnonzero((stamps[search] >= start) & (stamps[search] <= end))
        if inside.size:
            keys[segment] = int(search[inside[np.argmax(share[inside])]])
    return keys


def _during_actions(labels, times: Array) -> NDArray[np.bool_]:
    inside = np.zeros(len(times), dtype=bool)
    for row in labels:
        inside |= (times >= row.start) & (times <= row.end)
    return inside


def _write_truth(root: Path, video: SimulatedVideo) -> None:
    """``truth/NAME.npz`` (module docstring)."""
    folder = root / "truth"
    folder.mkdir(exist_ok=True)
    performance, stored = video.performance, video.stored
    model = performance.model
    states = _label_states(model, performance)
    index = {s: k for k, s in enumerate(states)}
    text = [" ".join(r.paper_form() for r in rows_for_action(Action(model, added=s.joints), 0, 0)) if s.joints else ""
            for s in states]
    np.savez_compressed(folder / f"{video.name}.npz", target=np.array(performance.target), frames=np.array(stored), capture_s=video.capture[stored],
                        stamps_s=video.stamps[stored], poses=performance.poses(video.capture[stored])[:, : len(model.part_names)],
                        state=np.array([index[s] for s in performance.states_at(video.capture[stored])]), states=np.array(text),
                        changes_s=np.array([c[0] for c in performance.changes]),
                        changes_stamp_s=np.array([c[0] for c in performance.changes]) + video.delay_s,
                        search_frames=video.search,
                        search_stamps_s=video.stamps[video.search],
                        visible=video.visible, unoccluded=video.unoccluded)
