"""Calibrate the image factor's cost of unseen template pixels (``kappa``) on a twin no reported
figure comes from.

``kappa`` (:class:`~factorasm.factors.image.registration.ResidualWeights`' ``unseen_cost``) is
what a template pixel costs where the frame shows nothing to compare (skin, no depth reading,
the basket, beyond the image). The paper ignores such pixels (``kappa = 0``); then a component
the frame does not show can hide under a hand or outside the image for free, and ties the true
state. For each ``kappa`` of a grid this scores the keyframes of ``--videos`` of the seed-2
twin for every candidate state of its keyframed videos and prints how often the true state (as
the image sees it: :func:`~factorasm.factors.image.templates.state_key`) scores best, with ties
broken at random (a keyframe where the truth ties with ``n`` others counts ``1 / (n + 1)``:
ties are what ``kappa = 0`` makes), and how often no more than two others score above it.

    python benchmarks/calibrate_image_unseen.py --data BLOCKS2 [--kappas 0,0.25,1,3] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from factorasm.data.format.dataset import load_dataset
from factorasm.experiments.image_assembly import keyframed_vocabulary
from factorasm.factors.image.registration import ResidualWeights
from factorasm.factors.image.scenes import ImageScorer, ImageScoreSettings
from factorasm.factors.image.templates import state_key
from factorasm.files import atomic_write

VIDEOS = "v003,v005,v009,v010,v011,v015,v020"
"""Seven short keyframed videos of the seed-2 twin (81 keyframes)."""


def true_state_ranks(data: str | Path, videos: list[str], kappa: float) -> list[tuple[int, int]]:
    """Per keyframe of ``videos``, how many candidate states the image tells apart from the true
    one score above it, and how many tie with it."""
    dataset = load_dataset(data)
    keyframed, sequences, states = keyframed_vocabulary(dataset)
    settings = replace(ImageScoreSettings(), weights=ResidualWeights(unseen_cost=kappa))
    scorer = ImageScorer(dataset.model, dataset.rgbd, states, settings)
    keys = [state_key(state, scorer.shapes) for state in states]
    index = {state: s for s, state in enumerate(states)}
    by_name = {v.name: v for v in keyframed}
    ranks = []
    for name in videos:
        scores = scorer.score_video(by_name[name]).scores
        for k, state in enumerate(sequences[name]):
            true = keys[index[state]]
            apart = np.array([key != true for key in keys])
            others, own = scores[k][apart], scores[k, index[state]]
            ranks.append((int((others > own).sum()), int((others == own).sum())))
    return ranks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="the seed-2 blocks twin")
    parser.add_argument("--videos", default=VIDEOS, help=f"comma-separated (default {VIDEOS})")
    parser.add_argument("--kappas", default="0,0.25,1,3", help="comma-separated grid (default %(default)s)")
    parser.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    args = parser.parse_args()
    rows = []
    for kappa in (float(k) for k in args.kappas.split(",")):
        ranks = np.array(true_state_ranks(args.data, args.videos.split(","), kappa))
        above, tied = ranks[:, 0], ranks[:, 1]
        rows.append({"kappa": kappa, "true_best": float(np.mean(np.where(above == 0, 1 / (tied + 1), 0.0))),
                     "true_in_top3": float(np.mean(above < 3)), "tied_keyframes": int((tied > 0).sum()),
                     "keyframes": len(ranks)})
        print(json.dumps(rows[-1]), flush=True)
    if args.out is not None:
        atomic_write(args.out, json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
