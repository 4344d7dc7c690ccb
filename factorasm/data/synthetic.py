"""A synthetic twin of the paper's IKEA-chair recordings, written in the dataset format.

The real data (Jones et al., Sec. V-A: 18 videos, 9 participants x 2 conditions, two stacked
head-mounted cameras, AR-tag bundles on every part, marker poses at 2 fps, one label per edge)
is private. The twin behaves like it and is built from stated assumptions:

- **Build orders** follow the chair's contact grammar: each step connects one joint of the
  finished chair that the current state can still take. With probability ``manual_order`` it
  is the manual's next step (the order of ``FINISHED_CHAIR``; the participants had the IKEA
  instructions), and then with probability ``swap_rate`` the step after it instead (two steps
  done in swapped order, as in the paper's example of the two beams on the left side);
  otherwise a step chosen at random. With probability ``error_rate`` per step the builder
  first makes a wrong connection (a feasible joint that is not in the finished chair) and
  undoes it. The paper counts 10 distinct states over its 18 videos: the defaults (manual
  order, swaps at 2% of steps, no mistakes) give 14 on seed 0; uniform random orders gave 98.
- **Durations**: an action lasts a log-normal time with median 11 s (the median action of the
  real Assembly101 logs in ../shared/data: 334 frames at 30 fps) and a spread of a factor
  ``exp(0.4)``. The gap before it is log-normal with median 2 s. The "youtuber" condition
  ("demonstrate like a YouTuber") is ``youtuber_slowdown`` times slower and adds pauses in which
  a part is held up to the camera.
- **Motion**: parts lie on a table until used. A part being connected travels to its place
  during the action. The growing chair drifts and turns (``motion_m_per_s``,
  ``motion_deg_per_s``), and the builder's head (the two cameras, 6 cm apart) sways.
- **Markers**: six per part, one on each face of its bounding box. A marker is seen by a camera
  when its face points to it. It is then missed with probability ``dropout`` (hands, blur), and
  otherwise measured with Gaussian noise (``marker_noise_*``). With probability ``outlier_rate``
  the measurement is an outlier, off by up to 30 cm and 180 degrees.

Everything is drawn from one seeded generator, so a seed gives the same dataset bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import Action, AssemblyModel, AssemblyState, Joint, feasible_connections, load_model
from factorasm.assembly.labels import (
    LabelRow,
    actions_from_labels,
    parse_paper_label,
    rows_for_action,
    state_sequence,
)
from factorasm.data.dataset import MarkerTable, write_dataset
from factorasm.geometry.lie import inverse, se3_exp, se3_log

Array = NDArray[np.float64]
CHAIR_MODEL = Path(__file__).resolve().parents[2] / "models" / "ikea_chair.toml"
FINISHED_CHAIR = (
    "connect(left_side, front_beam, hole_1-hole_1)", "connect(left_side, back_beam, hole_2-hole_1)",
    "connect(right_side, front_beam, hole_1-hole_2)", "connect(right_side, back_beam, hole_2-hole_2)",
    "connect(front_beam, seat, hole_3-hole_1)", "connect(back_beam, seat, hole_3-hole_2)",
    "connect(left_side, backrest, hole_3-hole_1)", "connect(right_side, backrest, hole_3-hole_2)",
)
CONDITIONS = ("efficient", "youtuber")


@dataclass(frozen=True)
class TwinConfig:
    """Difficulty knobs of the twin (see the module docstring for what each does)."""

    participants: int = 9
    frame_rate_hz: float = 2.0
    action_median_s: float = 11.0
    gap_median_s: float = 2.0
    youtuber_slowdown: float = 1.6
    manual_order: float = 1.0
    swap_rate: float = 0.02
    error_rate: float = 0.0
    marker_noise_rot_deg: float = 1.0
    marker_noise_trans_m: float = 0.01
    dropout: float = 0.3
    outlier_rate: float = 0.01
    motion_m_per_s: float = 0.01
    motion_deg_per_s: float = 3.0
    marker_length_m: float = 0.08

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ValueError(f"twin knob {name} must be a finite number, got {value!r}")
        for name in ("error_rate", "dropout", "outlier_rate"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"twin knob {name} must be in [0, 1), got {getattr(self, name)}")
        for name in ("manual_order", "swap_rate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"twin knob {name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("frame_rate_hz", "action_median_s", "gap_median_s", "youtuber_slowdown", "marker_length_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"twin knob {name} must be > 0, got {getattr(self, name)}")
        if self.participants < 1 or int(self.participants) != self.participants:
            raise ValueError(f"twin knob participants must be a whole number >= 1, got {self.participants}")

    @classmethod
    def with_knobs(cls, knobs: dict[str, str]) -> TwinConfig:
        """The defaults with some knobs set from text (``{"dropout": "0.3"}``)."""
        fields = asdict(cls())
        unknown = sorted(set(knobs) - set(fields))
        if unknown:
            raise ValueError(f"unknown twin knob {unknown[0]!r}; knobs: {', '.join(fields)}")
        try:
            return cls(**{k: type(fields[k])(float(v)) for k, v in knobs.items()})
        except ValueError as error:
            raise ValueError(f"bad twin knob value in {knobs}: {error}") from None


def twin_videos(seed: int = 0, config: TwinConfig = TwinConfig()) -> dict[str, object]:
    """The twin in memory: ``{"model", "cameras", "bundles", "videos"}``, where ``videos`` maps
    ``pNN_CONDITION`` to (marker tables per camera, label rows), as :func:`write_dataset` takes."""
    rng = np.random.default_rng(seed)
    model = load_model(CHAIR_MODEL)
    bundles = marker_bundles(model)
    cameras = {"top": np.eye(4), "bottom": _offset([0.0, 0.06, 0.0])}  # T_head_camera: stacked
    goal = state_sequence([parse_paper_label(t) for t in FINISHED_CHAIR], model)[-1]
    videos = {}
    for participant in range(1, int(config.participants) + 1):
        for condition in CONDITIONS:
            videos[f"p{participant:02d}_{condition}"] = _video(model, goal, bundles, cameras, condition, config, rng)
    return {"model": model, "cameras": cameras, "bundles": bundles, "videos": videos}


def simulate_ikea_chair(out: str | Path, seed: int = 0, config: TwinConfig = TwinConfig()) -> Path:
    """Write the twin (``participants`` x 2 videos) to ``out`` and return its root. The
    cameras' manifest poses are ``T_head_camera``: the world frame is the head's."""
    twin = twin_videos(seed, config)
    return write_dataset(out, "ikea_chair_twin", CHAIR_MODEL, config.frame_rate_hz, twin["cameras"],
                         twin["bundles"], twin["videos"])


def marker_bundles(model: AssemblyModel) -> dict[str, dict[int, Array]]:
    """Six markers per part, ids ``6k .. 6k+5`` for the k-th part: at the centres of the faces
    of the box around its contact points (2 cm margin), each facing outwards (marker z)."""
    bundles = {}
    for k, part in enumerate(model.part_names):
        points = np.array([c.pose[:3, 3] for c in model.type_of(part).contacts])
        low, high = points.min(axis=0) - 0.02, points.max(axis=0) + 0.02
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


def build_actions(goal: AssemblyState, error_rate: float, rng: np.random.Generator,
                  manual: Sequence[Joint] = (), manual_order: float = 0.0, swap_rate: float = 0.0) -> list[Action]:
    """A build of ``goal`` from the empty state, one joint edge per action: with probability
    ``manual_order`` the feasible step that makes the earliest joint of ``manual`` not yet made
    (or, with probability ``swap_rate``, the second earliest), else a random feasible one;
    wrong connections are made and undone at once (probability ``error_rate`` before each step)."""
    state, actions = AssemblyState.empty(goal.model), []
    while state.joints != goal.joints:
        options = [(a, s) for a, s in feasible_connections(state) if a.added <= goal.joints]
        wrong = [(a, s) for a, s in feasible_connections(state) if not a.added <= goal.joints]
        if wrong and rng.random() < error_rate:
            mistake, _ = wrong[rng.integers(len(wrong))]
            actions += [mistake, mistake.inverse()]
        pick = int(rng.integers(len(options)))
        if manual and rng.random() < manual_order:
            rank = [min((manual.index(j) for j in a.added if j in manual), default=len(manual)) for a, _ in options]
            order = np.argsort(rank, kind="stable")
            swap = len(order) > 1 and rank[order[1]] > rank[order[0]] and rng.random() < swap_rate
            pick = int(order[1] if swap else order[0])
        action, state = options[pick]
        actions.append(action)
    return actions


def _video(model: AssemblyModel, goal: AssemblyState, bundles: dict[str, dict[int, Array]],
           cameras: dict[str, Array], condition: str, config: TwinConfig,
           rng: np.random.Generator) -> tuple[dict[str, MarkerTable], list[LabelRow]]:
    slow = config.youtuber_slowdown if condition == "youtuber" else 1.0
    manual = [j for step in actions_from_labels([parse_paper_label(t) for t in FINISHED_CHAIR], model)
              for j in sorted(step.action.added)]
    actions = build_actions(goal, config.error_rate, rng, manual, config.manual_order, config.swap_rate)
    # Timeline: (start, end) of each action, in seconds.
    intervals, t = [], 0.0
    for _ in actions:
        t += slow * config.gap_median_s * np.exp(0.5 * rng.normal())
        if condition == "youtuber" and rng.random() < 0.3:
            t += rng.uniform(3.0, 8.0)  # a pause to show a part to the camera
        duration = slow * config.action_median_s * np.exp(0.4 * rng.normal())
        intervals.append((round(t, 3), round(t + duration, 3)))
        t += duration
    total = t + config.gap_median_s
    times = np.arange(0.0, total, 1.0 / config.frame_rate_hz)
    labels = [row for action, (a, b) in zip(actions, intervals) for row in rows_for_action(action, a, b)]
    poses = _part_poses(model, actions, intervals, times, condition, config, rng)
    tables = _detections(model, bundles, cameras, poses, times, config, rng)
    return tables, labels


def _part_poses(model: AssemblyModel, actions: Sequence[Action], intervals: Sequence[tuple[float, float]],
                times: Array, condition: str, config: TwinConfig, rng: np.random.Generator) -> Array:
    """(T, N, 4, 4) world poses of every part over time."""
    parts = model.part_names
    rest = {p: _table_pose(rng) for p in parts}  # where loose parts lie
    chair = _offset([0.0, 0.0, 0.0])  # the pose of the growing assembly's first part
    states = [AssemblyState.empty(model)]
    for action in actions:
        states.append(action.apply(states[-1]))
    poses = np.zeros((len(times), len(parts), 4, 4))
    drift = np.concatenate([rng.normal(size=3) * np.radians(config.motion_deg_per_s), rng.normal(size=3) * config.motion_m_per_s])
    layouts = [{members[0]: s.component_poses(members[0]) for members in s.components if len(members) > 1} for s in states]
    chair_path = chair @ se3_exp(drift[None] * times[:, None] * np.array([0, 0, 1, 1, 1, 0]))  # turns about z, slides
    finished = np.searchsorted(np.array([end for _, end in intervals]), times, side="right")  # actions done by then
    for f, now in enumerate(times):
        step = int(finished[f])
        state = states[step]
        chair_now = chair_path[f]
        placed = {}
        for members in state.components:
            anchor = members[0]
            base = chair_now if len(members) > 1 else rest[anchor]
            offsets = layouts[step][anchor] if len(members) > 1 else {anchor: np.eye(4)}
            for part in members:
                placed[part] = base @ offsets[part]
        if step < len(actions):  # a part on its way to the next joint
            start, end = intervals[step]
            if start <= now < end:
                after = states[step + 1]
                mover = next(iter(sorted(actions[step].edges)))[1]
                members = next(c for c in after.components if mover in c)
                if len(members) > 1:
                    target = chair_now @ layouts[step + 1][members[0]][mover]
                    share = (now - start) / (end - start)
                    placed[mover] = placed[mover] @ se3_exp(share * se3_log(inverse(placed[mover]) @ target))
        for k, part in enumerate(parts):
            poses[f, k] = placed[part]
    if condition == "youtuber":  # lift a part towards the camera now and then
        for k in rng.choice(len(parts), size=2, replace=False):
            lift = rng.integers(len(times))
            poses[lift:lift + 4, k, 2, 3] += 0.25
    return poses


def _detections(model: AssemblyModel, bundles: dict[str, dict[int, Array]], cameras: dict[str, Array],
                poses: Array, times: Array, config: TwinConfig, rng: np.random.Generator) -> dict[str, MarkerTable]:
    """Marker detections per camera: ``T_camera_marker`` with noise, dropouts and outliers."""
    num_frames = len(times)
    ids = np.array([m for part in model.part_names for m in bundles[part]])
    part_markers = np.array([bundles[part][m] for part in model.part_names for m in bundles[part]])  # (M, 4, 4)
    owner = np.repeat(np.arange(len(model.part_names)), [len(bundles[p]) for p in model.part_names])
    markers_world = poses[:, owner] @ part_markers[None]  # (T, M, 4, 4)
    sway = np.cumsum(rng.normal(size=(num_frames, 6)) * [0.01, 0.01, 0.01, 0.003, 0.003, 0.003], axis=0)
    heads = _look_down()[None] @ se3_exp(sway)  # (T, 4, 4)
    sigma = np.array([np.radians(config.marker_noise_rot_deg)] * 3 + [config.marker_noise_trans_m] * 3)
    tables = {}
    for camera, head_camera in cameras.items():
        in_camera = inverse(heads @ head_camera)[:, None] @ markers_world  # (T, M, 4, 4)
        position = in_camera[..., :3, 3]
        facing = -(in_camera[..., :3, 2] * position).sum(axis=-1) / np.linalg.norm(position, axis=-1)
        seen = (position[..., 2] > 0.1) & (facing > 0.2) & (rng.random(facing.shape) >= config.dropout)
        outlier = rng.random(facing.shape) < config.outlier_rate
        noise = rng.normal(size=(*facing.shape, 6)) * sigma
        wild = np.concatenate([rng.uniform(-np.pi, np.pi, (*facing.shape, 3)), rng.uniform(-0.3, 0.3, (*facing.shape, 3))], axis=-1)
        measured = in_camera @ se3_exp(np.where(outlier[..., None], wild, noise))
        frame, marker = np.nonzero(seen)  # row-major: time order, then marker order
        tables[camera] = MarkerTable.from_poses(times[frame], ids[marker], measured[frame, marker])
    return tables


def _offset(translation: Sequence[float]) -> Array:
    pose = np.eye(4)
    pose[:3, 3] = translation
    return pose


def _table_pose(rng: np.random.Generator) -> Array:
    """A loose part on the table: turned about the vertical, within a 1.2 m x 0.8 m area."""
    pose = se3_exp([0.0, 0.0, rng.uniform(-np.pi, np.pi), 0.0, 0.0, 0.0])
    pose[:3, 3] = [rng.uniform(-0.6, 0.6), rng.uniform(0.3, 1.1), 0.0]
    return pose


def _look_down() -> Array:
    """The head 1.6 m above the floor, 0.9 m behind the work area, looking down at it
    (OpenCV camera axes: z forward, y down)."""
    eye, target = np.array([0.0, -0.9, 1.6]), np.array([0.0, 0.4, 0.3])
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = eye
    return pose


def config_dict(config: TwinConfig) -> dict[str, float]:
    """The knobs as a plain dict (for manifests and reports)."""
    return asdict(config)


def cached_twin(seed: int = 0, config: TwinConfig = TwinConfig(), cache: str | Path | None = None,
                progress: Callable[[str], None] = lambda message: None) -> Path:
    """The twin for ``seed`` and ``config``, generated once into the cache folder (``cache``,
    else ``$FACTORASM_CACHE``, else ``~/.cache/factorasm``) and reused. The folder name carries
    a digest of the knobs, the library version and this checkout's model file, so another
    configuration, release or clone never reads a stale twin. Written to a temporary folder
    and renamed into place: an interrupted generation leaves nothing half-written."""
    from factorasm import __version__

    key = json.dumps({"knobs": config_dict(config), "version": __version__, "model": str(CHAIR_MODEL)}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    root = Path(cache or os.environ.get("FACTORASM_CACHE") or Path.home() / ".cache" / "factorasm")
    target = root / f"ikea_chair_twin-seed{seed}-{digest}"
    if not (target / "dataset.json").exists():
        progress(f"generating the synthetic twin into {target}")
        root.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=root, prefix=".twin-"))
        simulate_ikea_chair(staging, seed, config)
        try:
            os.replace(staging, target)
        except OSError:  # another run finished it first
            shutil.rmtree(staging, ignore_errors=True)
    return target
