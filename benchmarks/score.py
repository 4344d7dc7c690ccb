"""``factorasm bench score``: (frame x hypothesis) scores/s of the pose-graph factor on the chair.

Hypotheses: every state reachable on the chair model (``models/ikea_chair.toml``, 1,779 up to
symmetry), each standing for its labelled symmetric variants (beams swapped or turned: 13,087
variants, each scored, the state taking the best; :mod:`factorasm.factors.pose_graph`).
Frames: one video of the IKEA twin (:mod:`benchmarks.twin`), fused part poses as the
recogniser sees them. Rates are given per state (frames x states / s) and per variant
(frames x variants / s). Paths, all with the model file's noise and prior volume:

* ``fast``: ``PoseGraphFactor(backend="fast")``, the closed form, on the whole video in one
  call (as the cross-validation calls it: per-call set-up, the variants and the distinct
  components, included), and ``fast_subset`` on the subset of frames below;
* ``strong_gtsam``: :class:`benchmarks.component_graphs.ComponentGraphScorer`, one ``Pose3`` per
  rigid component with exactly transported prior factors, default Levenberg-Marquardt, graphs
  reused across frames, on ``frames`` evenly spaced frames of the video; its set-up (variants,
  components, noise models) is timed apart, once, and *not* charged to its rate;
* ``per_part_gtsam``: the library's GTSAM path (``backend="gtsam"``: one ``Pose3`` per part,
  1e-5-sigma between-factors, each distinct component once per frame) on the first
  ``per_part_frames`` of those frames, and ``per_part_gtsam_naive`` (one graph per frame and
  variant, :meth:`PoseGraphFactor.score_per_hypothesis`) on the first ``naive_frames``.

Every path runs once untimed, then ``repeats`` times interleaved (:mod:`benchmarks.timing`):
best and median. The strong formulation's untimed run builds the graphs of the patterns of seen
parts these frames show, so its timed runs only replace factors, as on a long video. ``fast_over_strong_gtsam`` (the fast path on the video, its set-up included,
against the strong formulation's per-frame rate without its set-up) and
``fast_subset_over_strong_gtsam`` (both on the same few frames, where the fast path's set-up
dominates) both favour GTSAM. ``agreement`` compares the strong formulation's scores with the
fast path's on the same frames: they compute the same Laplace log-evidence (the fast path takes
the Procrustes optimum and, far from a fit, a first-order Hessian; GTSAM iterates to its own
optimum), so they agree to the stated tolerance on fitting hypotheses and differ most on
hypotheses that fit badly, thousands of nats below the best.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.component_graphs import ComponentGraphScorer
from benchmarks.timing import Timing, interleaved, rounded, timed
from benchmarks.twin import simulate_twin, video_frames
from factorasm.assembly import AssemblyState, StateVocabulary, load_model, reachable_states
from factorasm.assembly.symmetry import state_variants
from factorasm.twins import TwinConfig
from factorasm.factors import PoseGraphFactor, factors_from_model

CHAIR_MODEL = Path(__file__).resolve().parents[1] / "models" / "ikea_chair.toml"


def bench_score(model_path: str | Path = CHAIR_MODEL, seed: int = 0, frames: int = 8, per_part_frames: int = 1,
                naive_frames: int = 1, repeats: int = 3, parallel_workers: tuple[int, ...] = (1, 2),
                max_actions: int | None = None, config: TwinConfig | None = None) -> dict[str, object]:
    """The figures of the module docstring, as one JSON-ready dict. ``max_actions`` bounds the
    hypotheses (states within that many actions of the empty one; None: all reachable);
    ``config`` is the twin's (default: the default twin with one participant)."""
    model = load_model(model_path)
    factor = factors_from_model(model).get("pose_graph", PoseGraphFactor())
    fast = PoseGraphFactor(**{**factor.parameters(), "backend": "fast"})
    per_part = PoseGraphFactor(**{**factor.parameters(), "backend": "gtsam"})
    states = list(StateVocabulary(model, reachable_states(model, max_actions=max_actions)))
    variants = sum(len(state_variants(s)) for s in states)
    with tempfile.TemporaryDirectory() as scratch:
        dataset = simulate_twin(scratch, seed, config or TwinConfig(participants=1))
        video = video_frames(dataset, dataset.videos[0])
    observations = video.observations
    subset_index = np.unique(np.linspace(0, observations.num_frames - 1, frames).round().astype(np.intp))
    subset = observations.frames(subset_index)
    setup_s, strong = timed(lambda: ComponentGraphScorer(
        states, np.radians(fast.sigma_rot_deg), fast.sigma_trans_m, fast.prior_volume_m3))

    few, fewer = subset.frames(slice(0, per_part_frames)), subset.frames(slice(0, naive_frames))
    calls: dict[str, Callable[[], Any]] = {
        "fast": lambda: fast.score(observations, states),
        "fast_subset": lambda: fast.score(subset, states),
        "strong_gtsam": lambda: strong.score(subset),
        "per_part_gtsam": lambda: per_part.score(few, states),
        "per_part_gtsam_naive": lambda: per_part.score_per_hypothesis(fewer, states),
    }
    warm_up = {"per_part_gtsam": lambda: per_part.score(few, states[:50]),
               "per_part_gtsam_naive": lambda: per_part.score_per_hypothesis(fewer, states[:50])}
    timings, values = interleaved(calls, repeats, warm_up)
    counts = {"fast": observations.num_frames, "fast_subset": len(subset_index), "strong_gtsam": len(subset_index),
              "per_part_gtsam": few.num_frames, "per_part_gtsam_naive": fewer.num_frames}
    paths = {name: _path_figures(timings[name], counts[name], len(states), variants) for name in calls}
    paths["strong_gtsam"]["setup_s_not_charged"] = rounded(setup_s)
    best = {name: paths[name]["scores_per_s_per_state"]["best"] for name in paths}
    truth = np.array([states.index(s) if s in states else -1 for s in video.truth])
    result: dict[str, object] = {
        "benchmark": "score", "model": model.name, "seed": seed, "repeats": repeats,
        "timing": f"wall seconds, best and median of {repeats} interleaved runs after one warm-up run",
        "states": len(states), "variants": variants, "distinct_components": strong.num_components,
        "frames": {"video": video.video, "video_frames": observations.num_frames,
                   "subset": subset_index.tolist(),
                   "observed_part_fraction": round(float(observations.observed.mean()), 3)},
        "paths": paths,
        "ratios": {
            "fast_over_strong_gtsam": rounded(best["fast"] / best["strong_gtsam"], 3),
            "fast_subset_over_strong_gtsam": rounded(best["fast_subset"] / best["strong_gtsam"], 3),
            "strong_gtsam_over_per_part_gtsam": rounded(best["strong_gtsam"] / best["per_part_gtsam"], 3),
            "strong_gtsam_over_per_part_gtsam_naive": rounded(best["strong_gtsam"] / best["per_part_gtsam_naive"], 3),
            "fast_over_per_part_gtsam_naive": rounded(best["fast"] / best["per_part_gtsam_naive"], 3),
        },
        "agreement": {
            "strong_gtsam_vs_fast": agreement(values["strong_gtsam"], values["fast_subset"], truth[subset_index]),
            "per_part_gtsam_naive_vs_fast": agreement(values["per_part_gtsam_naive"],
                                                      values["fast_subset"][:naive_frames], truth[subset_index][:naive_frames]),
        },
    }
    if parallel_workers:
        result["parallel"] = _bench_parallel(fast, observations, states, values["fast"], parallel_workers, repeats)
    return result


def _path_figures(timing: Timing, frames: int, states: int, variants: int) -> dict[str, Any]:
    per_state, per_variant = timing.rate(frames * states), timing.rate(frames * variants)
    return {"frames": frames, "seconds": {"best": rounded(timing.best), "median": rounded(timing.median)},
            "scores_per_s_per_state": {k: rounded(v) for k, v in per_state.items()},
            "scores_per_s_per_variant": {k: rounded(v) for k, v in per_variant.items()}}


NEAR_BEST_NATS = 50.0
"""Hypotheses within this many nats of a frame's best (by the reference) count as fitting."""


def agreement(scores: np.ndarray, reference: np.ndarray, truth: np.ndarray) -> dict[str, object]:
    """How closely (T, S) ``scores`` match (T, S) ``reference``: the largest absolute and relative
    (to ``max(1, |reference|)``) difference on each frame's true state (``truth`` (T,), -1
    where the truth is not a hypothesis), on each frame's best score, over the hypotheses within
    :data:`NEAR_BEST_NATS` of the frame's best, and the median and the largest relative
    difference over every (frame, state)."""
    difference = np.abs(scores - reference)
    relative = difference / np.maximum(1.0, np.abs(reference))
    frames = np.flatnonzero(truth >= 0)
    on_truth = (frames, truth[frames])
    near = reference >= reference.max(axis=1, keepdims=True) - NEAR_BEST_NATS
    return {
        "true_state_frames": int(frames.size),
        "true_state_abs_max": float(difference[on_truth].max()) if frames.size else None,
        "true_state_relative_max": float(relative[on_truth].max()) if frames.size else None,
        "best_score_abs_max": float(np.abs(scores.max(axis=1) - reference.max(axis=1)).max()),
        "near_best_hypotheses": int(near.sum()),
        "near_best_abs_max": float(difference[near].max()),
        "near_best_relative_max": float(relative[near].max()),
        "all_relative_median": float(np.median(relative)),
        "all_relative_max": float(relative.max()),
    }


def _bench_parallel(fast: PoseGraphFactor, observations, states: list[AssemblyState], serial: np.ndarray,
                    workers: tuple[int, ...], repeats: int) -> dict[str, object]:
    """The fast path on the whole video through ``ParallelScorer`` pools (warm) of each size."""
    from factorasm.factors.parallel import ParallelScorer

    pools = {n: ParallelScorer(n) for n in workers}
    try:
        for n, pool in pools.items():
            pool.score(fast, observations.frames(slice(0, n)), states[:2])  # start the workers
        timings, values = interleaved({f"{n}_workers": (lambda p=pool: p.score(fast, observations, states))
                                       for n, pool in pools.items()}, repeats)
    finally:
        for pool in pools.values():
            pool.close()
    out: dict[str, object] = {name: {"best": rounded(t.best), "median": rounded(t.median)} for name, t in timings.items()}
    out["max_abs_difference_from_serial"] = float(max(np.abs(v - serial).max() for v in values.values()))
    if len(workers) > 1:
        out[f"speedup_{workers[-1]}_over_{workers[0]}_workers"] = rounded(
            timings[f"{workers[0]}_workers"].best / timings[f"{workers[-1]}_workers"].best, 3)
    return out
