"""The pose-graph route of the image factor on a blocks dataset, beside the template route.

**Detection** (:func:`detect_videos`): in every keyframe of every keyframed video, the bricks
are found one by one (:class:`~factorasm.factors.image.detections.BlockDetector`), each with a
world pose and a covariance. The ``pose_graph`` factor then scores every candidate state from
those poses: each state's stud joints give the between-factors, and each detected frame is
turned within its brick's own symmetry to fit (``symmetry = "turns"``). The model file's
``[factors.pose_graph]`` gives the factor's settings; without one, :data:`ROUTE_FACTOR`'s.
The factor is linear in ``log V`` (the prior volume of a free body), so each video stores the
parts that do not depend on it: ``offset`` (K, S), the evidence at ``V = 1 m^3``, and
``components`` (K, S), the number of components with a part seen. The score is
``offset - components * log V``. One task per video on the executors, written to
``OUT/pose_graph/detections/VIDEO.npz``; resume and failures as for the template route.

**Rows** (:func:`pose_graph_rows`), the protocol of :mod:`.state_selection`. ``log V`` is
chosen per fold on the training videos only: the value of :data:`PRIOR_VOLUMES_M3` under
which the truth scores best most often (ties shared), over their keyframes. Pose errors come
from the simulation's truth, as for the template route: each detected brick of a true
component that shows (``min_visible`` pixels at half resolution), its centre distance and its
angle modulo its own symmetry. ``detected_share`` is the share of such bricks found.

:func:`route_table` sets both routes' figures side by side (``OUT/routes.json``).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel
from factorasm.data.format.dataset import load_dataset
from factorasm.errors import FactorConfigError
from factorasm.executors import Executor
from factorasm.experiments.image_assembly import (ImageRunError, keyframed_vocabulary, quantiles, read_run,
                                                  rotation_error_deg, run_per_video)
from factorasm.experiments.state_selection import hidden_by_hands, selection_figures, tie_shared_hit
from factorasm.factors.base import factors_from_model, make_factor
from factorasm.factors.image import ImageCamera, brick_shapes, render
from factorasm.factors.image.blocks import DetectionSettings
from factorasm.factors.image.detections import BlockDetector
from factorasm.factors.image.scenes import ImageScoreSettings
from factorasm.factors.image.templates import state_key
from factorasm.factors.pose_graph import PoseGraphFactor
from factorasm.files import atomic_write, csv_text, library_versions

Array = NDArray[np.float64]
ROUTE_FACTOR = {"symmetry": "turns", "robust": "cauchy"}
"""The ``pose_graph`` settings of the route where the model file names none: detected frames
turned to each hypothesis, and a Cauchy loss, since a brick registered at the wrong place
(half hidden, on the wrong patch) must not outweigh every other detection. Chosen on the
calibration seed 2 (``benchmarks/results/image_assembly/README.md``)."""
PRIOR_VOLUMES_M3 = tuple(10.0 ** k for k in range(-12, 2))
"""The grid of the prior volume ``V`` (m^3) each fold chooses from on its training videos."""


@dataclass(frozen=True)
class DetectionPlan:
    """A pose-graph route run: the dataset, the frames' reading and registration (the template
    route's ``settings``), and the ``detection`` settings."""

    data: str
    settings: ImageScoreSettings = field(default_factory=ImageScoreSettings)
    detection: DetectionSettings = field(default_factory=DetectionSettings)

    def config(self, factor: PoseGraphFactor) -> dict[str, object]:
        return {"data": str(Path(self.data).resolve()), "settings": asdict(self.settings),
                "detection": asdict(self.detection), "pose_graph": factor.parameters(), "versions": library_versions()}


def route_factor(model: AssemblyModel) -> PoseGraphFactor:
    """The model file's ``pose_graph`` factor, or :data:`ROUTE_FACTOR`'s; one whose ``symmetry``
    is not ``"turns"`` is refused: detections name their bricks by colour (no swaps) and give
    each frame only up to its brick's own turns (the stored labelling alone misfits them)."""
    factor = factors_from_model(model).get("pose_graph") or make_factor("pose_graph", ROUTE_FACTOR)
    if factor.symmetry != "turns":
        raise FactorConfigError(f"model {model.name!r}: the pose-graph route needs [factors.pose_graph] symmetry = "
                                f"'turns' (detections tell bricks apart by colour), got {factor.symmetry!r}",
                                "symmetry")
    return factor  # type: ignore[return-value]


@lru_cache(maxsize=2)
def _prepared(data: str, plan: DetectionPlan) -> tuple[dict[str, object], list, BlockDetector, PoseGraphFactor]:
    """The keyframed videos by name, the candidate states, the detector and the factor, once per process."""
    dataset = load_dataset(data)
    videos, _, states = keyframed_vocabulary(dataset)
    settings = plan.settings
    detector = BlockDetector(dataset.model, dataset.rgbd, settings.weights, settings.search, plan.detection,
                             settings.static_share, settings.static_stride)
    return {v.name: v for v in videos}, states, detector, route_factor(dataset.model)


def detect_video_task(data: str, name: str, plan: DetectionPlan) -> dict[str, Array]:
    """One video's detections and the pose graph's linear parts of every candidate state's score."""
    videos, states, detector, factor = _prepared(data, plan)
    detections = detector.detect_video(videos[name])
    started = time.perf_counter()
    terms = factor.linear_terms(detections.observations(detector.parts), states)
    pose_graph_s = time.perf_counter() - started
    return {**asdict(detections), "offset": terms.offset[:, :, 0],
            "components": -terms.terms["log_prior_volume_m3"][:, :, 0], "pose_graph_s": np.array(pose_graph_s)}


def detect_videos(plan: DetectionPlan, out: str | Path, executor: Executor | None = None, resume: bool = False,
                  progress=lambda message: None) -> Path:  # noqa: ANN001 - a message callback
    """Detect and score every keyframed video of ``plan.data`` into ``out/pose_graph/detections/``
    (module docstring); returns that folder."""
    return run_per_video(str(plan.data), Path(out) / "pose_graph", "detections",
                         lambda model: plan.config(route_factor(model)), "a pose-graph route run", detect_video_task,
                         plan, executor or Executor(), resume, progress)


def _fitted_volume(stored: dict[str, dict[str, Array]], training: list[str], sequences, states, keys) -> float:  # noqa: ANN001
    """The ``V`` of :data:`PRIOR_VOLUMES_M3` under which the truth scores best most often
    over the ``training`` videos' keyframes (ties shared; the smaller volume on a tie)."""
    first: dict[object, int] = {}
    canonical = np.array([first.setdefault(key, s) for s, key in enumerate(keys)], dtype=np.int64)
    index = {state: s for s, state in enumerate(states)}
    seen = {keys[index[s]] for name in training for s in sequences[name]}
    columns = np.array([s for s in range(len(states)) if keys[s] in seen], dtype=np.intp)
    rates = []
    for volume in PRIOR_VOLUMES_M3:
        hits = 0.0
        for name in training:
            scores = stored[name]["offset"] - stored[name]["components"] * np.log(volume)
            hits += sum(tie_shared_hit(scores[k], int(canonical[index[s]]), columns, canonical)
                        for k, s in enumerate(sequences[name]))
        rates.append(hits)
    return PRIOR_VOLUMES_M3[int(np.argmax(rates))]


def pose_graph_rows(data: str | Path, out: str | Path, min_visible: int = 10) -> dict[str, object]:
    """The route's figures (module docstring) from a :func:`detect_videos` run in ``out``;
    writes ``out/pose_graph/summary.json`` and ``out/pose_graph/detections.csv``."""
    route = Path(out) / "pose_graph"
    run = read_run(data, route, "detections", "detections")
    dataset, videos, sequences, states, stored = run.dataset, run.videos, run.sequences, run.states, run.arrays
    shapes = brick_shapes(dataset.model)
    keys = [state_key(state, shapes) for state in states]
    chosen: dict[str, float] = {}

    def scores_of(name: str, training) -> Array:  # noqa: ANN001
        chosen[name] = _fitted_volume(stored, list(training), sequences, states, keys)
        return stored[name]["offset"] - stored[name]["components"] * np.log(chosen[name])

    hidden = {v.name: hidden_by_hands(dataset.root / "truth" / f"{v.name}.npz",
                                      [v.rgbd.frames[f] for f in stored[v.name]["frames"]]) for v in videos}
    figures = selection_figures([v.name for v in videos], sequences, states, keys, scores_of, hidden)
    rows, shown = [], 0
    half = ImageCamera.from_settings(dataset.rgbd, 2)
    for video in videos:
        found, visible = _detection_errors(dataset.root / "truth" / f"{video.name}.npz", video, sequences[video.name],
                                           stored[video.name], dataset.model, shapes, half, min_visible)
        rows.extend(found)
        shown += visible
    millimetres, degrees = np.array([r[5] for r in rows]), np.array([r[6] for r in rows])
    seconds = np.concatenate([stored[v.name]["seconds"] + float(stored[v.name]["pose_graph_s"]) / len(
        stored[v.name]["seconds"]) for v in videos])
    summary = {
        **figures, "keyframes": int(sum(len(v.keyframes) for v in videos)), "states": len(states),
        "prior_volume_m3_chosen": sorted(set(chosen.values())),
        "pose_error_mm": quantiles(millimetres), "pose_error_deg": quantiles(degrees),
        "detected_parts": len(rows), "visible_parts": shown, "detected_share": len(rows) / max(shown, 1),
        "detections_per_keyframe": float(np.mean(np.concatenate([stored[v.name]["observed"].sum(axis=1)
                                                                 for v in videos]))),
        "keyframe_s": quantiles(seconds),
    }
    atomic_write(route / "summary.json", json.dumps(summary, indent=1))
    header = ["video", "segment", "frame", "part", "visible_px", "error_mm", "error_deg"]
    atomic_write(route / "detections.csv", csv_text([header] + [list(r) for r in rows]))
    return summary


def _detection_errors(truth_path: Path, video, truth, arrays: dict[str, Array], model: AssemblyModel,  # noqa: ANN001
                      shapes, half: ImageCamera, min_visible: int) -> tuple[list[tuple], int]:  # noqa: ANN001
    """Rows (video, segment, frame, part, visible pixels, mm, degrees) of the detected bricks of
    the true components that show, and how many such bricks show (module docstring)."""
    if not truth_path.is_file():
        return [], 0
    with np.load(truth_path) as stored:
        true_frames, true_poses = stored["frames"], stored["poses"]
    names = list(model.part_names)
    rows, shown = [], 0
    for k, state in enumerate(truth):
        frame = int(arrays["frames"][k])
        where = np.flatnonzero(true_frames == video.rgbd.frames[frame])
        if len(where) == 0:
            continue
        poses = true_poses[where[0]]
        joined = [p for component in state.components if len(component) > 1 for p in component]
        rendered = render(half, [(shapes[model.part_type_of[p]], poses[names.index(p)]) for p in joined]).brick
        for j, part in enumerate(joined):
            visible = int((rendered == j).sum())
            if visible < min_visible:
                continue
            shown += 1
            n = names.index(part)
            if not arrays["observed"][k, n]:
                continue
            shape, estimate, true_pose = shapes[model.part_type_of[part]], arrays["poses"][k, n], poses[n]
            centre = np.array([0.0, 0.0, shape.height / 2, 1.0])
            millimetres = 1000 * float(np.linalg.norm((estimate @ centre)[:3] - (true_pose @ centre)[:3]))
            turn = 90.0 if np.isclose(shape.half_x, shape.half_y) else 180.0
            rows.append((video.name, video.keyframes[k].segment, frame, part, visible, round(millimetres, 3),
                         round(rotation_error_deg(estimate, true_pose, turn), 3)))
    return rows, shown


ROUTE_FIGURES = ("video_only_edit", "true_state_best", "true_state_best_shared", "tied_share", "stud_offset_precision",
                 "by_hands", "pose_error_mm", "pose_error_deg", "keyframe_s")


def route_table(out: str | Path) -> dict[str, dict[str, object]]:
    """Both routes' figures (:data:`ROUTE_FIGURES`) side by side, from a run ``out`` holding
    both summaries; written to ``out/routes.json``."""
    out = Path(out)
    paths = {"template_registration": out / "summary.json", "pose_graph": out / "pose_graph" / "summary.json"}
    missing = [str(path) for path in paths.values() if not path.is_file()]
    if missing:
        raise ImageRunError(f"{out}: the route comparison needs both routes' summaries; missing {missing[0]}")
    table = {route: {key: json.loads(path.read_text()).get(key) for key in ROUTE_FIGURES}
             for route, path in paths.items()}
    atomic_write(out / "routes.json", json.dumps(table, indent=1))
    return table
