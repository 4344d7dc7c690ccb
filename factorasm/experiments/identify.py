"""How often an observation factor ranks the true assembly state first, frame by frame.

On frames simulated from known states (:mod:`factorasm.data.simulated_poses`) with every state
of a vocabulary as a hypothesis, each frame's true state is either the **unique best**, **tied**
for best (within ``1e-6 * max(1, |best|)``: states the observations cannot tell apart, such as
a joint that closes a rigid cycle, or joints of unseen parts), or **beaten**; a beaten frame
is also scored without its observation noise, to tell a state that nearly shares the truth's
geometry (the noise decided) from a real error. The pairwise
baseline's ``lam`` and ``alpha`` are first chosen by grid search on separate training frames
(most frames with the true state at the top), as the paper fits them on training videos.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState, StateVocabulary, load_model, reachable_states
from factorasm.data.simulated_poses import simulate_pose_observations
from factorasm.factors import Factor, PairwiseTranslationFactor, PoseGraphFactor, factors_from_model

PAIRWISE_GRID = {"lam": (1.0, 3.0, 10.0, 30.0, 100.0), "alpha": (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)}


def rank_outcomes(scores: NDArray[np.float64], truth: NDArray[np.intp],
                  noise_free: NDArray[np.float64] | None = None) -> dict[str, float]:
    """Fractions of frames whose true state (column ``truth[t]`` of the (T, S) ``scores``) is
    the unique best, tied for best, or beaten; for beaten frames the median and largest margin
    (score units), and, given the scores of the same frames without observation noise, the
    fraction of beaten frames where the true state is on top without the noise (beaten only by
    the noise, by a state whose geometry nearly equals the truth's)."""
    frames = np.arange(len(truth))
    best = scores.max(axis=1)
    top = scores >= (best - 1e-6 * np.maximum(1.0, np.abs(best)))[:, None]
    on_top = top[frames, truth]
    unique = on_top & (top.sum(axis=1) == 1)
    margins = (best - scores[frames, truth])[~on_top]
    outcome = {"unique_best": float(unique.mean()), "tied": float((on_top & ~unique).mean()),
               "beaten": float((~on_top).mean()),
               "beaten_margin_median": float(np.median(margins)) if margins.size else 0.0,
               "beaten_margin_max": float(margins.max()) if margins.size else 0.0}
    if noise_free is not None and margins.size:
        winners = scores.argmax(axis=1)[~on_top]
        clean_truth, clean_winner = noise_free[frames, truth][~on_top], noise_free[frames[~on_top], winners]
        outcome["beaten_only_by_noise"] = float(np.mean(clean_truth >= clean_winner - 1e-6 * np.maximum(1.0, np.abs(clean_winner))))
    return outcome


def tune_pairwise(states: Sequence[AssemblyState], seed: int, frames: int, missing: float) -> PairwiseTranslationFactor:
    """The grid point of :data:`PAIRWISE_GRID` with the most true states on top (unique or tied)."""
    truth, observations = _frames(states, seed, frames, missing)
    best, best_value = None, -1.0
    for lam, alpha in itertools.product(PAIRWISE_GRID["lam"], PAIRWISE_GRID["alpha"]):
        factor = PairwiseTranslationFactor(lam=lam, alpha=alpha)
        outcome = rank_outcomes(factor.score(observations, states), truth)
        value = outcome["unique_best"] + outcome["tied"]
        if value > best_value:
            best, best_value = factor, value
    return best


def identification_report(model_path: str | Path, seed: int = 0, frames: int = 200,
                          missing_rates: Sequence[float] = (0.0, 0.3), max_actions: int | None = None) -> dict[str, object]:
    """Rank outcomes of the model file's pose-graph factor and of the tuned pairwise baseline,
    over every reachable state (or those within ``max_actions``), per missing-part rate."""
    model = load_model(model_path)
    states = list(StateVocabulary(model, reachable_states(model, max_actions=max_actions)))
    pose_graph = factors_from_model(model).get("pose_graph", PoseGraphFactor())
    report: dict[str, object] = {"benchmark": "identify", "model": model.name, "states": len(states),
                                 "frames": frames, "seed": seed}
    for missing in missing_rates:
        pairwise = tune_pairwise(states, seed + 1000, max(20, frames // 4), missing)
        truth, observations = _frames(states, seed, frames, missing)
        _, clean = _frames(states, seed, frames, missing, noise=False)
        tag = f"missing_{round(missing * 100)}pct"
        factors: dict[str, Factor] = {"pose_graph": pose_graph, "pairwise": pairwise}
        report[f"{tag}_pairwise_parameters"] = {"lam": pairwise.lam, "alpha": pairwise.alpha}
        for name, factor in factors.items():
            report[f"{tag}_{name}"] = rank_outcomes(factor.score(observations, states), truth,
                                                    factor.score(clean, states))
    return report


def _frames(states: Sequence[AssemblyState], seed: int, frames: int, missing: float, noise: bool = True):
    """Random true states and their simulated frames; ``noise=False`` gives the same frames
    (same component poses and missing parts) without observation noise."""
    rng = np.random.default_rng(seed)
    truth = rng.integers(len(states), size=frames)
    scale = 1.0 if noise else 0.0
    return truth, simulate_pose_observations([states[i] for i in truth], seed=seed + 1, missing=missing,
                                             sigma_rot_deg=2.0 * scale, sigma_trans_m=0.01 * scale)
