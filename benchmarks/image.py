"""``factorasm bench image``: the image factor's costs on a blocks dataset.

On ``data`` (a blocks dataset folder; default the cached default twin of ``seed``), at the
middle keyframe of the first keyframed video, with its true state's largest component
registered there first (the pose every timing renders at):

- ``renders_per_s``: the registration renderer (:mod:`factorasm.factors.image.splats`) at
  240x320 and 120x160, beside the exact ray caster (:func:`~factorasm.factors.image.render`,
  every pixel against every brick) at the same scales, and their ratios;
- ``registration_s``: one (keyframe, component) registration screened (its best start scored,
  no refinement) and refined (the whole search);
- ``keyframe_s``: every candidate state of the dataset scored at one keyframe (the scorer's
  screening and refinement of every distinct component), over the first video's keyframes;
- ``pose_graph_route_s``: the pose-graph route on the same video: detecting the bricks of one
  keyframe (mean over the video's keyframes) and scoring every candidate state from the
  video's detections with the ``pose_graph`` factor, per keyframe; ``route_ratio`` is the
  template route's seconds per keyframe over the pose-graph route's (same video, same run);
- with ``full``: the whole scoring run (every keyframe of every keyframed video, every candidate
  state) into a scratch folder on ``workers`` local processes, ``full_run_wall_s``.

Target (issue 23): the full run under 20 minutes on the 2-core machine.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from benchmarks.timing import interleaved, rounded
from factorasm.data.format.dataset import load_dataset
from factorasm.experiments.image_assembly import ImagePlan, keyframed_vocabulary, score_images
from factorasm.experiments.pose_graph_route import route_factor
from factorasm.factors.image import ImageCamera, render
from factorasm.factors.image.detections import BlockDetector
from factorasm.factors.image.registration import register
from factorasm.factors.image.scenes import ImageScorer
from factorasm.factors.image.templates import component_key
from factorasm.factors.image.splats import splat


def bench_image(seed: int = 0, data: str | Path | None = None, repeats: int = 3, full: bool = False,
                workers: int = 2) -> dict[str, object]:
    """The figures of the module docstring as one JSON-ready dict."""
    if data is None:
        from factorasm.twins import cached_blocks_twin

        data = cached_blocks_twin(seed)
    dataset = load_dataset(data)
    videos, sequences, states = keyframed_vocabulary(dataset)
    scorer = ImageScorer(dataset.model, dataset.rgbd, states)
    video = videos[0]
    k = len(video.keyframes) // 2
    state = sequences[video.name][k]
    joined = [c for c in state.components if len(c) > 1] or [max(state.components, key=len)]
    component = max(joined, key=len)
    keys = {t.key: c for c, t in enumerate(scorer.templates)}
    c = keys.get(component_key(state, component, scorer.shapes))
    if c is None:
        raise ValueError(f"{data}: the benchmark's keyframe ({video.name}, segment {k}) shows no joined component")
    template, colours = scorer.templates[c], scorer.part_colours[c]
    view = scorer.reader.keyframe(video, k, scorer.reader.static_masks(video))
    coarse, fine, patches = view.coarse, view.fine, view.patches
    found = register(coarse, fine, template, colours, patches)
    pose = fine.T_camera_table @ found.T_table_base
    spacing = scorer.settings.search.spacing_m
    world = scorer.fine.T_world_camera
    calls = {
        "splat_240x320": lambda: splat(scorer.fine, template.surface(spacing), pose),
        "splat_120x160": lambda: splat(scorer.coarse, template.surface(2 * spacing), pose),
        "exact_240x320": lambda: render(ImageCamera.from_settings(dataset.rgbd, 1), template.placed(world @ pose)),
        "exact_120x160": lambda: render(ImageCamera.from_settings(dataset.rgbd, 2), template.placed(world @ pose)),
        "screened": lambda: register(coarse, fine, template, colours, patches, refine=False),
        "refined": lambda: register(coarse, fine, template, colours, patches),
    }
    timings, _ = interleaved(calls, repeats)
    rates = {name: rounded(1 / timings[name].best) for name in calls if name.startswith(("splat", "exact"))}
    started = time.perf_counter()
    scored = scorer.score_video(video)
    video_s = time.perf_counter() - started
    detector = BlockDetector(dataset.model, dataset.rgbd)
    detections = detector.detect_video(video)
    started = time.perf_counter()
    route_factor(dataset.model).linear_terms(detections.observations(detector.parts), states)
    pose_graph_s = (time.perf_counter() - started) / len(video.keyframes)
    detect_s = float(detections.seconds.mean())
    result: dict[str, object] = {
        "data": str(data), "video": video.name, "keyframe": k, "component": list(component),
        "candidate_states": len(states), "distinct_components": len(scorer.templates),
        "renders_per_s": rates,
        "splat_over_exact": {size: rounded(rates[f"splat_{size}"] / rates[f"exact_{size}"])
                             for size in ("240x320", "120x160")},
        "registration_s": {name: rounded(timings[name].best) for name in ("screened", "refined")},
        "registration_evaluations": found.evaluations,
        "keyframe_s": {"mean": rounded(float(scored.seconds.mean())), "max": rounded(float(scored.seconds.max())),
                       "keyframes": len(scored.seconds), "video_s": rounded(video_s)},
        "keyframes_in_dataset": int(sum(len(v.keyframes) for v in videos)),
        "pose_graph_route_s": {"detect_per_keyframe": rounded(detect_s), "score_per_keyframe": rounded(pose_graph_s),
                               "bricks_found_per_keyframe": rounded(float(detections.observed.sum(axis=1).mean()))},
        "route_ratio": rounded(float(scored.seconds.mean()) / (detect_s + pose_graph_s)),
    }
    if full:
        from factorasm.executors import Executor, make_executor

        with tempfile.TemporaryDirectory() as scratch:
            started = time.perf_counter()
            plan = ImagePlan(str(data), scorer.settings)
            if workers == 1:
                score_images(plan, Path(scratch) / "run", Executor())
            else:
                with make_executor("local", workers) as executor:
                    score_images(plan, Path(scratch) / "run", executor)
            result["full_run_wall_s"] = rounded(time.perf_counter() - started)
            result["full_run_workers"] = workers
    return result
