"""The image factor on a blocks dataset: every keyframe scored for every candidate state, and
the VIDEO-only row of the paper's blocks ablation from those scores.

**Scoring** (:func:`score_images`): the candidate states are every state the labels of the
keyframed videos pass through (:func:`keyframed_vocabulary`; scores do not depend on training, so
one pass serves every fold, each fold then reading its own vocabulary's columns). Each video is
one task on an executor (this process, local processes, Dask): :class:`~factorasm.factors.image.scenes.ImageScorer`
scores its keyframes and the parent writes ``image_scores/VIDEO.npz`` as each finishes; a failed
video is reported after the others, and ``resume`` keeps what is written.
:func:`score_stream_images` scores each video's stream (every stored frame that is not a
keyframe, :meth:`~factorasm.factors.image.scenes.ImageScorer.score_stream`) the same way into
``stream_scores/VIDEO.npz`` of the same run (the same configuration): the evidence of joint
segmentation, which must not see the keyframes.

**Rows** (:func:`image_rows`): the paper's protocol and the selection figures of
:mod:`.state_selection` (leave one video out, ground-truth segments and keyframes, no sequence
model; states compared as the image sees them). Beside them, from the simulation's truth
(``DATA/truth/VIDEO.npz``, read only here), each true component's registration error: for every
part that shows (at least ``min_visible`` pixels at half resolution when the true poses are
rendered), the distance between its body centres (millimetres) and the angle between its
rotations modulo its own symmetry (degrees), over all of them and over those whose component
was refined at that keyframe (the others kept their best start). Parts hidden under others are
left out, since nothing in the frame places them (a 2x2 under a 2x4 can sit at either end).
The pose-graph route's run and rows are :mod:`.pose_graph_route`'s.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.data.format.dataset import Dataset, load_dataset
from factorasm.errors import FactorasmError
from factorasm.executors import Executor
from factorasm.experiments.run_folders import record_run_config
from factorasm.experiments.state_selection import hidden_by_hands, selection_figures
from factorasm.factors.image import ImageCamera, render
from factorasm.factors.image.registration import ResidualWeights, SearchSettings, base_pose
from factorasm.factors.image.scenes import ImageScorer, ImageScoreSettings, StreamImageScores, VideoImageScores
from factorasm.factors.image.templates import component_key, state_key
from factorasm.factors.imu.connections import labelled_intervals
from factorasm.files import atomic_write, csv_text, library_versions

PAPER_VIDEO_ONLY_EDIT = "43.5+/-23.0"


class ImageRunError(FactorasmError):
    """An image scoring run that cannot go on, or one whose videos failed; the message says which."""


@dataclass(frozen=True)
class ImagePlan:
    """An image scoring run: the dataset folder and the scorer's settings."""

    data: str
    settings: ImageScoreSettings = field(default_factory=ImageScoreSettings)

    def config(self) -> dict[str, object]:
        return {"data": str(Path(self.data).resolve()), "settings": asdict(self.settings),
                "versions": library_versions()}


def settings_from_config(recorded: dict) -> ImageScoreSettings:
    """The :class:`ImageScoreSettings` a run's ``config.json`` recorded."""
    rest = {k: v for k, v in recorded.items() if k not in ("weights", "search")}
    search = {k: tuple(v) if isinstance(v, list) else v for k, v in recorded["search"].items()}  # JSON lists
    return ImageScoreSettings(ResidualWeights(**recorded["weights"]), SearchSettings(**search), **rest)


def keyframed_vocabulary(dataset: Dataset, stream: bool = False
                         ) -> tuple[list, dict[str, list[AssemblyState]], list[AssemblyState]]:
    """The videos a run scores, each one's per-segment true states, and every state among them
    in the order first seen: the keyframed videos, or with ``stream`` where no video has
    keyframes, every labelled video with RGB-D frames (joint segmentation needs no keyframes).
    Keyframes not one per segment, or no video to score, are an :class:`ImageRunError`."""
    videos = [v for v in dataset.videos if v.keyframes]
    if not videos and stream:
        videos = [v for v in dataset.videos if v.labelled and v.rgbd is not None]
    if not videos:
        raise ImageRunError(f"{dataset.root}: no video has keyframes (keyframes.csv): the keyframe scores and "
                            f"--segments known need one keyframe per labelled segment (--segments joint and "
                            f"image-assembly --stream need none)" if not stream else
                            f"{dataset.root}: no labelled video has RGB-D frames to score")
    sequences = {v.name: labelled_intervals(v.labels, dataset.model, str(v.folder / "labels.csv"))[0] for v in videos}
    for video in videos:
        if video.keyframes and sorted(k.segment for k in video.keyframes) != list(range(len(sequences[video.name]))):
            raise ImageRunError(f"{video.folder / 'keyframes.csv'}: keyframes of segments "
                                f"{sorted(k.segment for k in video.keyframes)}, the labels have "
                                f"{len(sequences[video.name])} segments; one keyframe per segment")
    states = list(dict.fromkeys(s for v in videos for s in sequences[v.name]))
    return videos, sequences, states


@lru_cache(maxsize=2)
def _prepared(data: str, settings: ImageScoreSettings, stream: bool = False) -> tuple[dict[str, object], ImageScorer]:
    """The videos scored by name and the scorer, once per process (loading a dataset checks
    every file of it, which takes longer than scoring a short video)."""
    dataset = load_dataset(data)
    videos, _, states = keyframed_vocabulary(dataset, stream)
    return {v.name: v for v in videos}, ImageScorer(dataset.model, dataset.rgbd, states, settings)


def score_video_task(data: str, name: str, settings: ImageScoreSettings) -> VideoImageScores:
    """One video's scores (a task: the dataset and the scorer are built once per worker process)."""
    videos, scorer = _prepared(data, settings)
    return scorer.score_video(videos[name])


def score_stream_task(data: str, name: str, settings: ImageScoreSettings) -> StreamImageScores:
    """One video's stream scores (a task, as :func:`score_video_task`)."""
    videos, scorer = _prepared(data, settings, True)
    return scorer.score_stream(videos[name])


def write_arrays(path: Path, arrays: dict[str, object]) -> None:
    """``arrays`` as an npz written beside ``path`` and renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".npz")
    os.close(handle)
    try:
        np.savez(temporary, **arrays)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def run_per_video(data: str, run: Path, folder: str, config: Callable[[AssemblyModel], dict[str, object]], what: str,
                  task, extra: object, executor: Executor, resume: bool,  # noqa: ANN001 - a task function
                  progress=lambda message: None, stream: bool = False) -> Path:  # noqa: ANN001 - a message callback
    """Run ``task(data, name, extra)`` for every video of :func:`keyframed_vocabulary` (with ``stream``) not yet in
    ``run/folder/`` on ``executor``, writing each result's arrays to ``run/folder/NAME.npz`` as it
    finishes, and return that folder. ``run/config.json`` records ``config(model)`` and the
    candidate states (another configuration is refused, ``resume`` keeps what is written). The
    videos that failed are reported after the others as one :class:`ImageRunError`."""
    dataset = load_dataset(data)
    if dataset.rgbd is None:
        raise ImageRunError(f"{data}: the manifest declares no RGB-D camera; the image factor needs frames")
    videos, _, states = keyframed_vocabulary(dataset, stream)
    record_run_config(run, {**config(dataset.model), "states": [str(s) for s in states]}, resume, ImageRunError, what)
    target = run / folder
    pending = [v.name for v in videos if not (target / f"{v.name}.npz").is_file()]
    if len(pending) < len(videos):
        progress(f"{len(videos) - len(pending)} of {len(videos)} videos kept from the earlier run")
    failures = []
    for index, result in tqdm(executor.run(task, [(data, name, extra) for name in pending]), total=len(pending),
                              desc=what, unit="video"):
        if isinstance(result, BaseException):
            failures.append((pending[index], result))
            progress(f"video {pending[index]} FAILED: {result!r}")
            continue
        write_arrays(target / f"{pending[index]}.npz", result if isinstance(result, dict) else asdict(result))
    if failures:
        name, error = failures[0]
        raise ImageRunError(f"{run}: {len(failures)} video(s) failed, first {name}: {error!r}; the finished videos "
                            f"are kept (--resume runs the rest)") from error
    return target


def score_images(plan: ImagePlan, out: str | Path, executor: Executor | None = None, resume: bool = False,
                 progress=lambda message: None) -> Path:  # noqa: ANN001 - a message callback
    """Score every keyframed video of ``plan.data`` into ``out/image_scores/`` (module docstring);
    returns that folder."""
    return run_per_video(str(plan.data), Path(out), "image_scores", lambda model: plan.config(), "an image scoring run",
                         score_video_task, plan.settings, executor or Executor(), resume, progress)


def score_stream_images(plan: ImagePlan, out: str | Path, executor: Executor | None = None, resume: bool = False,
                        progress=lambda message: None) -> Path:  # noqa: ANN001 - a message callback
    """Score every keyframed video's stream into ``out/stream_scores/`` (module docstring);
    returns that folder."""
    return run_per_video(str(plan.data), Path(out), "stream_scores", lambda model: plan.config(),
                         "a stream scoring run", score_stream_task, plan.settings, executor or Executor(), resume,
                         progress, stream=True)


def rotation_error_deg(estimate: NDArray[np.float64], truth: NDArray[np.float64], symmetric_turn: float) -> float:
    """Degrees between two rotations, the least over the truth turned about its own z by every
    multiple of ``symmetric_turn`` degrees (the same brick either way)."""
    angles = []
    for k in range(int(round(360.0 / symmetric_turn))):
        a = np.radians(k * symmetric_turn)
        turned = truth[:3, :3] @ np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        relative = estimate[:3, :3].T @ turned
        angles.append(np.degrees(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1.0, 1.0))))
    return float(min(angles))


@dataclass(frozen=True)
class StoredRun:
    """A finished run read back: its ``dataset``, keyframed ``videos``, true ``sequences``,
    candidate ``states``, ``config`` and each video's stored ``arrays`` by name."""

    dataset: Dataset
    videos: list
    sequences: dict[str, list[AssemblyState]]
    states: list[AssemblyState]
    config: dict
    arrays: dict[str, dict[str, NDArray]]


def read_run(data: str | Path, run: Path, folder: str, what: str) -> StoredRun:
    """The run in ``run`` (its ``config.json`` and ``folder/VIDEO.npz`` of ``what``) on dataset
    ``data``; an :class:`ImageRunError` where it cannot give leave-one-out rows."""
    dataset = load_dataset(data)
    videos, sequences, states = keyframed_vocabulary(dataset)
    if len(videos) < 2:
        raise ImageRunError(f"{data}: leaving one video out needs at least two keyframed videos, found {len(videos)}")
    config = json.loads((run / "config.json").read_text())
    if config.get("states") != [str(s) for s in states]:
        raise ImageRunError(f"{run}: its candidate states are not those of {data}'s labels; run it again")
    arrays = {}
    for video in videos:
        path = run / folder / f"{video.name}.npz"
        if not path.is_file():
            raise ImageRunError(f"{run}: no {what} for video '{video.name}' ({path.name}); run it first")
        with np.load(path) as stored:
            arrays[video.name] = {key: stored[key] for key in stored.files}
    return StoredRun(dataset, videos, sequences, states, config, arrays)


def image_rows(data: str | Path, out: str | Path, min_visible: int = 10) -> dict[str, object]:
    """The VIDEO-only row, the true-state-best rate and the pose errors (module docstring) from a
    :func:`score_images` run ``out``; writes ``out/summary.json`` and ``out/registration.csv``."""
    out = Path(out)
    run = read_run(data, out, "image_scores", "image scores")
    dataset, videos, sequences, states, stored = run.dataset, run.videos, run.sequences, run.states, run.arrays
    scorer = ImageScorer(dataset.model, dataset.rgbd, states, settings_from_config(run.config["settings"]))
    keys = [state_key(state, scorer.shapes) for state in states]
    names = list(dataset.model.part_names)
    half = ImageCamera.from_settings(dataset.rgbd, 2)
    hidden = {v.name: hidden_by_hands(dataset.root / "truth" / f"{v.name}.npz",
                                      [v.rgbd.frames[f] for f in stored[v.name]["frames"]]) for v in videos}
    figures = selection_figures([v.name for v in videos], sequences, states, keys,
                                lambda name, training: stored[name]["scores"], hidden)
    rows, floor_parts = [], 0
    for video in videos:
        arrays = stored[video.name]
        found, lost = _pose_errors(dataset, video, sequences[video.name], scorer, arrays["params"], arrays["refined"],
                                   arrays["floor"], arrays["frames"], arrays["T_camera_table"], names, half,
                                   min_visible)
        rows.extend(found)
        floor_parts += lost
    millimetres = np.array([r[6] for r in rows])
    degrees = np.array([r[7] for r in rows])
    refined = np.array([r[8] for r in rows], dtype=bool)
    summary = {
        **figures, "keyframes": int(sum(len(v.keyframes) for v in videos)), "states": len(states),
        "components": len(scorer.templates), "video_only_edit_paper": PAPER_VIDEO_ONLY_EDIT,
        "pose_error_mm": quantiles(millimetres), "pose_error_deg": quantiles(degrees),
        "visible_parts": len(rows), "visible_parts_out_of_view": floor_parts,
        "refined_share": float(refined.mean()) if len(rows) else 0.0,
        "refined_pose_error_mm": quantiles(millimetres[refined]),
        "refined_pose_error_deg": quantiles(degrees[refined]),
        "keyframe_s": quantiles(np.concatenate([stored[v.name]["seconds"] for v in videos])),
    }
    atomic_write(out / "summary.json", json.dumps(summary, indent=1))
    header = ["video", "segment", "frame", "component", "part", "visible_px", "error_mm", "error_deg", "refined"]
    atomic_write(out / "registration.csv", csv_text([header] + [list(r) for r in rows]))
    return summary


def quantiles(values: NDArray[np.float64]) -> dict[str, float | None]:
    """The median and the 90th percentile (None for no values)."""
    if len(values) == 0:
        return {"median": None, "p90": None}
    return {"median": float(np.median(values)), "p90": float(np.percentile(values, 90))}


def _pose_errors(dataset: Dataset, video, truth: Sequence[AssemblyState], scorer: ImageScorer,  # noqa: ANN001
                 params: NDArray[np.float64], refined: NDArray[np.bool_], floored: NDArray[np.bool_],
                 frames: NDArray[np.int64], tables: NDArray[np.float64], names: list[str], half: ImageCamera,
                 min_visible: int) -> tuple[list[tuple], int]:
    """Rows (video, segment, frame, component, part, visible pixels, mm, degrees, refined) of
    the true components' visible parts (module docstring), and the count of visible parts whose
    component scored its out-of-view floor (no pose to compare)."""

    poses_path = dataset.root / "truth" / f"{video.name}.npz"
    if not poses_path.is_file():
        return [], 0
    with np.load(poses_path) as stored:
        true_frames, true_poses = stored["frames"], stored["poses"]
    keys = {t.key: c for c, t in enumerate(scorer.templates)}
    rows, lost = [], 0
    for k, (keyframe, state) in enumerate(zip(video.keyframes, truth)):
        frame = int(frames[k])
        where = np.flatnonzero(true_frames == video.rgbd.frames[frame])
        if len(where) == 0:
            continue
        poses = true_poses[where[0]]
        T_world_table = scorer.fine.T_world_camera @ tables[k]
        for component in state.components:
            if len(component) < 2:
                continue
            c = keys[component_key(state, component, scorer.shapes)]
            template = scorer.templates[c]
            estimate = T_world_table @ base_pose(params[k, c])
            placed = [(shape, poses[names.index(p)]) for shape, p in zip(template.shapes, template.parts)]
            shown = render(half, placed).brick
            for j, part in enumerate(template.parts):
                visible = int((shown == j).sum())
                if visible < min_visible:
                    continue
                if floored[k, c]:
                    lost += 1
                    continue
                shape, true_pose = template.shapes[j], poses[names.index(part)]
                centre = np.array([0.0, 0.0, shape.height / 2, 1.0])
                part_pose = estimate @ template.T_base_part[j]
                millimetres = 1000 * float(np.linalg.norm((part_pose @ centre)[:3] - (true_pose @ centre)[:3]))
                turn = 90.0 if np.isclose(shape.half_x, shape.half_y) else 180.0
                rows.append((video.name, keyframe.segment, frame, c, part, visible, round(millimetres, 3),
                             round(rotation_error_deg(part_pose, true_pose, turn), 3), bool(refined[k, c])))
    return rows, lost
