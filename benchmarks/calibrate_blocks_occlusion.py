"""Calibrate the blocks twin's hand habits against the paper's occlusion statement.

The paper (Sec. V-B) says the model is "usually completely occluded" by the hands during
actions. Two knobs of :class:`~factorasm.twins.blocks.config.BlocksTwinConfig` set how much
the hands cover it: ``hover_median_s`` (the hand hovering over the model before it fetches a
brick) and ``steady_rate`` (the other hand holding the model, palm over it, while a brick is
fetched). For each pair of a small grid this simulates the performances (no video written) of
``--videos`` videos on each calibration seed (100-102: seeds no reported figure uses), renders
the hands' occlusion at 2 Hz during the labelled actions
(:func:`~factorasm.twins.blocks.twin.hidden_during_actions`) and prints, per pair, the share
of action frames with the model at least half hidden and fully hidden (at least 95%), as
``factorasm stats`` counts them. The defaults are the smallest pair reaching a fully-hidden
share above one half, the grid read in order (hover first).

    python benchmarks/calibrate_blocks_occlusion.py [--videos 8] [--out FILE.csv]
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from factorasm.assembly import load_model
from factorasm.files import atomic_write, csv_text
from factorasm.twins.blocks.bricks import BLOCKS_MODEL
from factorasm.twins.blocks.builder import BuildHabits, plan_build
from factorasm.twins.blocks.config import BlocksTwinConfig
from factorasm.twins.blocks.rgbd import RGBDCamera, SceneRenderer
from factorasm.twins.blocks.scene import perform
from factorasm.twins.blocks.targets import target_stacks
from factorasm.twins.blocks.twin import draw_targets, hidden_during_actions

SEEDS = (100, 101, 102)
GRID = {"hover_median_s": (0.8, 1.2, 1.6), "steady_rate": (0.7, 0.85)}


def occlusion_shares(config: BlocksTwinConfig, videos: int, renderer: SceneRenderer) -> tuple[float, float, int]:
    """(at least half hidden, fully hidden, frames) over ``videos`` videos of every calibration seed."""
    model = load_model(BLOCKS_MODEL)
    stacks = target_stacks(model)
    habits = BuildHabits(config.error_rate, config.wrong_slot_share, config.disassembly_rate, config.level_bias,
                         config.under_weight, config.subassembly_rate, config.late_notice)
    hidden = []
    for seed in SEEDS:
        for k, target in enumerate(draw_targets(seed, videos)):
            rng = np.random.default_rng([seed, k])
            performance = perform(model, target, stacks[target], plan_build(model, stacks[target], habits, rng), config, rng)
            hidden.append(hidden_during_actions(performance, renderer, rng))
    shares = np.concatenate(hidden)
    return float((shares >= 0.5).mean()), float((shares >= 0.95).mean()), len(shares)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", type=int, default=8, help="videos per calibration seed (default 8)")
    parser.add_argument("--out", default=None, help="write the grid as CSV here")
    args = parser.parse_args()
    rows = [["hover_median_s", "steady_rate", "half_hidden", "fully_hidden", "frames", "seconds"]]
    with SceneRenderer(RGBDCamera()) as renderer:
        for hover, steady in tqdm(list(itertools.product(*GRID.values())), desc="grid"):
            start = time.perf_counter()
            half, full, frames = occlusion_shares(replace(BlocksTwinConfig(), hover_median_s=hover, steady_rate=steady),
                                                  args.videos, renderer)
            rows.append([f"{hover}", f"{steady}", f"{half:.3f}", f"{full:.3f}", f"{frames}",
                         f"{time.perf_counter() - start:.0f}"])
            print(",".join(rows[-1]), flush=True)
    if args.out:
        atomic_write(Path(args.out), csv_text(rows))


if __name__ == "__main__":
    main()
