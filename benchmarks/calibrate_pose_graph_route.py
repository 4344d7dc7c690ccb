"""Calibrate the pose-graph route's detection covariance floors and robust loss on a twin no
reported figure comes from.

A detection's covariance comes from the curvature of its registration cost
(:mod:`factorasm.factors.image.blocks`); its standard deviations never go below ``floor_m`` and
``floor_deg``. The ``pose_graph`` factor weighs the detections by them, with or without a robust
loss (``robust``). For each pair of floors of a grid this detects the bricks in the keyframes of
``--videos`` of the seed-2 twin. For each loss it scores every candidate state and prints how
often the true state (as the image sees it) scores best, ties shared (a keyframe whose best
score ``n`` states share, the truth among them, counts ``1/n``). It prints that rate at each
prior volume of the route's grid, and at the best one.

    python -m benchmarks.calibrate_pose_graph_route --data BLOCKS2 [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from benchmarks.calibrate_image_unseen import VIDEOS
from factorasm.data.format.dataset import load_dataset
from factorasm.experiments.image_assembly import keyframed_vocabulary
from factorasm.experiments.pose_graph_route import PRIOR_VOLUMES_M3
from factorasm.experiments.state_selection import tie_shared_hit
from factorasm.factors import PoseGraphFactor
from factorasm.factors.image import brick_shapes
from factorasm.factors.image.blocks import DetectionSettings
from factorasm.factors.image.detections import BlockDetector
from factorasm.factors.image.templates import state_key
from factorasm.files import atomic_write

FLOORS = ((0.0003, 0.3), (0.001, 1.0), (0.002, 2.0))
"""(floor_m, floor_deg) pairs of the grid."""
LOSSES = ("none", "cauchy")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="the seed-2 blocks twin")
    parser.add_argument("--videos", default=VIDEOS, help=f"comma-separated (default {VIDEOS})")
    parser.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    args = parser.parse_args()
    dataset = load_dataset(args.data)
    keyframed, sequences, states = keyframed_vocabulary(dataset)
    by_name = {v.name: v for v in keyframed}
    shapes = brick_shapes(dataset.model)
    keys = [state_key(state, shapes) for state in states]
    first: dict[object, int] = {}
    canonical = np.array([first.setdefault(key, s) for s, key in enumerate(keys)], dtype=np.int64)
    index = {state: s for s, state in enumerate(states)}
    columns = np.arange(len(states))
    names = args.videos.split(",")
    rows = []
    for floor_m, floor_deg in FLOORS:
        detector = BlockDetector(dataset.model, dataset.rgbd, settings=DetectionSettings(floor_m=floor_m,
                                                                                        floor_deg=floor_deg))
        detections = {name: detector.detect_video(by_name[name]) for name in names}
        for robust in LOSSES:
            factor = PoseGraphFactor(symmetry="turns", robust=robust)
            terms = {name: factor.linear_terms(d.observations(detector.parts), states) for name, d in detections.items()}
            rates = []
            for volume in PRIOR_VOLUMES_M3:
                hits = [tie_shared_hit(terms[name].scores({"log_prior_volume_m3": float(np.log(volume))})[k],
                                       int(canonical[index[state]]), columns, canonical)
                        for name in names for k, state in enumerate(sequences[name])]
                rates.append(float(np.mean(hits)))
            rows.append({"floor_m": floor_m, "floor_deg": floor_deg, "robust": robust,
                         "true_best_by_volume": dict(zip((f"{v:g}" for v in PRIOR_VOLUMES_M3), rates)),
                         "true_best": max(rates), "keyframes": len(hits)})
            print(json.dumps(rows[-1]), flush=True)
    if args.out is not None:
        atomic_write(args.out, json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
