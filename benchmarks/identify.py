"""``factorasm bench identify``: how often a factor ranks a twin frame's true state first.

Frames come from the IKEA twin's nuisance model, not from a factor's generative model: the
twin (``TwinConfig`` defaults: marker noise, correlated noise, flips, occlusion by hands and
parts, marker and camera calibration errors, joint slack, continuous motion) is written to a
scratch folder, loaded, and each video's fused part observations are taken with the true
per-frame states from its labels (:mod:`benchmarks.twin`). The videos are split by
participant: the first third (at least one participant) are **tuning** videos, the rest
**evaluation** videos. ``frames`` evaluation frames and ``tuning_frames`` tuning frames are
drawn at random (seeded) from all frames of those videos.

Each factor's free parameters are chosen on the tuning frames, as the paper fits its ``lambda``
and ``alpha`` on training videos: the pairwise feature's over :data:`PAIRWISE_GRID`, the pose
graph's prior volume over :data:`POSE_GRAPH_GRID` (its noise sigmas stay the model file's),
each by the highest expected top-1 rate over the reachable vocabulary.

Every evaluation frame is then scored against two hypothesis sets:

* ``reachable``: every state reachable from the empty one (or within ``max_actions``);
* ``attested``: the states the tuning videos' labels attest (the rest of the twin, disjoint
  from the evaluation videos); a frame whose true state they lack is counted in
  ``truth_absent`` and left out of the rates.

For each factor and set, over all frames and over frames outside every labelled action
interval (where the label's state is physically settled), the fraction of frames whose true
state is the **unique best**, **tied** for best (within ``1e-6 max(1, |best|)``: states the
observations cannot tell apart, e.g. joints of unseen parts), or **beaten**; the
``expected_top1`` rate (a tie of k states counts 1/k: the accuracy of an argmax that breaks ties
at random); and the median and largest margin of beaten frames (score units).
"""

from __future__ import annotations

import itertools
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from benchmarks.twin import VideoFrames, simulate_twin, video_frames
from factorasm.assembly import AssemblyState, StateVocabulary, load_model, reachable_states
from factorasm.assembly.labels import state_sequence
from factorasm.data.format.observations import PoseObservations
from factorasm.twins import TwinConfig
from factorasm.factors import Factor, PairwiseTranslationFactor, PoseGraphFactor, factors_from_model

CHAIR_MODEL = Path(__file__).resolve().parents[1] / "models" / "ikea_chair.toml"
PAIRWISE_GRID = {"lam": (1.0, 3.0, 10.0, 30.0, 100.0), "alpha": (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)}
POSE_GRAPH_GRID = {"prior_volume_m3": (0.001, 0.01, 0.1, 1.0, 8.0, 100.0, 1000.0)}
TIE_TOLERANCE = 1e-6
"""Scores within ``TIE_TOLERANCE * max(1, |best|)`` of a frame's best tie with it."""


def rank_outcomes(scores: NDArray[np.float64], truth: NDArray[np.intp]) -> dict[str, float | int]:
    """Rank outcomes of (T, S) ``scores`` for true columns ``truth`` (T,) (module docstring)."""
    if truth.size == 0:
        return {"frames": 0}
    frames = np.arange(len(truth))
    best = scores.max(axis=1)
    top = scores >= (best - TIE_TOLERANCE * np.maximum(1.0, np.abs(best)))[:, None]
    on_top = top[frames, truth]
    ties = top.sum(axis=1)
    unique = on_top & (ties == 1)
    margins = (best - scores[frames, truth])[~on_top]
    return {"frames": len(truth), "unique_best": float(unique.mean()), "tied": float((on_top & ~unique).mean()),
            "beaten": float((~on_top).mean()), "expected_top1": float(np.mean(on_top / ties)),
            "tied_states_median": float(np.median(ties[on_top])) if on_top.any() else 0.0,
            "beaten_margin_median": float(np.median(margins)) if margins.size else 0.0,
            "beaten_margin_max": float(margins.max()) if margins.size else 0.0}


def identification_report(model_path: str | Path = CHAIR_MODEL, seed: int = 0, frames: int = 600,
                          tuning_frames: int = 200, config: TwinConfig | None = None,
                          max_actions: int | None = None) -> dict[str, object]:
    """The figures of the module docstring as one JSON-ready dict (``config``: the twin's,
    default ``TwinConfig()``; it needs at least two participants)."""
    model = load_model(model_path)
    config = config or TwinConfig()
    if config.participants < 2:
        raise ValueError("bench identify needs a twin of at least 2 participants (tuning and evaluation videos)")
    with tempfile.TemporaryDirectory() as scratch:
        dataset = simulate_twin(scratch, seed, config)
        videos = [video_frames(dataset, v) for v in dataset.videos]
        labels = {v.name: v.labels for v in dataset.videos}
    tuning_participants = max(1, int(config.participants) // 3)
    is_tuning = [int(v.video[1:3]) <= tuning_participants for v in videos]
    tuning = [v for v, t in zip(videos, is_tuning) if t]
    evaluation = [v for v, t in zip(videos, is_tuning) if not t]
    rng = np.random.default_rng(seed)
    tune_obs, tune_truth, _ = _sample(tuning, tuning_frames, rng)
    eval_obs, eval_truth, in_action = _sample(evaluation, frames, rng)

    reachable = StateVocabulary(model, reachable_states(model, max_actions=max_actions))
    attested = StateVocabulary.from_sequences(model, (state_sequence(labels[v.video], model) for v in tuning))
    base = factors_from_model(model)
    pose_graph = _tune(base.get("pose_graph", PoseGraphFactor()), POSE_GRAPH_GRID, tune_obs, tune_truth, reachable)
    pairwise = _tune(base.get("pairwise_translation", PairwiseTranslationFactor()), PAIRWISE_GRID,
                     tune_obs, tune_truth, reachable)
    factors: dict[str, Factor] = {"pose_graph": pose_graph, "pairwise": pairwise}
    report: dict[str, object] = {
        "benchmark": "identify", "model": model.name, "seed": seed,
        "twin": {"participants": int(config.participants), "tuning_videos": [v.video for v in tuning],
                 "evaluation_videos": [v.video for v in evaluation]},
        "frames": int(eval_obs.num_frames), "tuning_frames": int(tune_obs.num_frames),
        "frames_in_action_fraction": round(float(in_action.mean()), 3),
        "observed_part_fraction": round(float(eval_obs.observed.mean()), 3),
        "tie_tolerance": f"{TIE_TOLERANCE} * max(1, |best|)",
        "parameters": {"pose_graph": {"prior_volume_m3": pose_graph.prior_volume_m3},
                       "pairwise": {"lam": pairwise.lam, "alpha": pairwise.alpha},
                       "grids": {"pose_graph": POSE_GRAPH_GRID, "pairwise": PAIRWISE_GRID},
                       "chosen_by": "highest expected_top1 on the tuning frames over the reachable states"},
    }
    hypotheses: dict[str, object] = {}
    for name, vocab in (("reachable", reachable), ("attested", attested)):
        states = list(vocab)
        truth = np.array([vocab.index(s) if s in vocab else -1 for s in eval_truth], dtype=np.intp)
        present = truth >= 0
        entry: dict[str, object] = {"states": len(states), "truth_absent": round(float(np.mean(~present)), 4)}
        for factor_name, factor in factors.items():
            scores = factor.score(eval_obs, states)
            entry[factor_name] = {
                "all_frames": rank_outcomes(scores[present], truth[present]),
                "outside_actions": rank_outcomes(scores[present & ~in_action], truth[present & ~in_action]),
            }
        hypotheses[name] = entry
    hypotheses["attested"]["what"] = "states the tuning videos' labels attest (disjoint from the evaluation videos)"
    hypotheses["reachable"]["what"] = "every state reachable from the empty one" + (
        f" within {max_actions} actions" if max_actions is not None else "")
    report["hypotheses"] = hypotheses
    return report


def _sample(videos: Sequence[VideoFrames], count: int, rng: np.random.Generator
            ) -> tuple[PoseObservations, list[AssemblyState], NDArray[np.bool_]]:
    """``count`` frames drawn without replacement from all frames of ``videos`` (all of them
    if fewer), in video and time order: observations, true states, in-action flags."""
    pool = [(v, t) for v in videos for t in range(v.observations.num_frames)]
    chosen = np.sort(rng.choice(len(pool), size=min(count, len(pool)), replace=False))
    picks = [pool[i] for i in chosen]
    parts = videos[0].observations.parts
    poses = np.stack([v.observations.poses[t] for v, t in picks])
    observed = np.stack([v.observations.observed[t] for v, t in picks])
    return (PoseObservations.create(parts, poses, observed), [v.truth[t] for v, t in picks],
            np.array([v.in_action[t] for v, t in picks]))


def _tune(factor: Factor, grid: dict[str, Sequence[float]], observations: PoseObservations,
          truth_states: Sequence[AssemblyState], vocab: StateVocabulary) -> Factor:
    """``factor`` with the grid point of highest expected top-1 rate on ``observations``; the
    grid names parameters the factor's score is linear in (or their exponent, for the pose
    graph's prior volume), so the terms are computed once (:mod:`factorasm.factors.terms`)."""
    states = list(vocab)
    truth = np.array([vocab.index(s) if s in vocab else -1 for s in truth_states], dtype=np.intp)
    keep = truth >= 0
    terms = factor.linear_terms(observations, states).select(np.flatnonzero(keep))
    best, best_value = factor, -1.0
    for point in itertools.product(*grid.values()):
        candidate = type(factor)(**{**factor.parameters(), **dict(zip(grid, point))})
        value = rank_outcomes(terms.scores(candidate.linear_values()), truth[keep]).get("expected_top1", 0.0)
        if value > best_value:
            best, best_value = candidate, value
    return best
