"""The training-free connection detector on a blocks dataset: the paper's connection metrics.

For every video of ``DATA``: its IMU tables on one clock
(:func:`factorasm.factors.imu.common_clock`), the connection truth of every pair of blocks from
the labels (:func:`~factorasm.factors.imu.connections.connection_truth`), and the detector's
decisions (:func:`~factorasm.factors.imu.connections.speed_agreement`, its defaults). Prints
as JSON the accuracy, precision, recall and F1 of the connected class pooled over every valid
sample of every pair of every video, the same as mean +/- std over videos, and the connected
share of the samples.

    python benchmarks/imu_baseline.py DATA [--videos N]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from tqdm import tqdm

from factorasm.data.format.dataset import load_dataset
from factorasm.factors.imu import common_clock
from factorasm.factors.imu.connections import (
    block_pairs,
    connection_metrics,
    connection_truth,
    labelled_states,
    speed_agreement,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", help="a blocks dataset folder (IMUs and labels)")
    parser.add_argument("--videos", type=int, default=None, help="only the first N videos")
    args = parser.parse_args()
    dataset = load_dataset(args.data)
    if dataset.imu is None:
        raise SystemExit(f"{args.data}: the manifest has no IMUs")
    pooled: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    per_video = []
    for video in tqdm(dataset.videos[: args.videos], desc="videos"):
        signals = common_clock(video.imus, dataset.imu.rate_hz, dataset.imu.parts)
        pairs = block_pairs(signals.parts)
        truth = connection_truth(labelled_states(video.labels, dataset.model, signals.times), pairs)
        valid = np.array([signals.valid[signals.index(a)] & signals.valid[signals.index(b)] for a, b in pairs])
        decided = speed_agreement(signals, pairs)
        per_video.append(connection_metrics(decided, truth, valid))
        pooled.append((decided[valid], truth[valid], np.ones(int(valid.sum()), dtype=bool)))
    decided, truth, _ = (np.concatenate(column) for column in zip(*pooled))
    print(json.dumps({"data": str(args.data), "videos": len(per_video),
                      "pooled": {k: round(float(v), 1) for k, v in connection_metrics(decided, truth).items()},
                      "over_videos": {k: f"{np.nanmean([m[k] for m in per_video]):.1f}+/-{np.nanstd([m[k] for m in per_video]):.1f}"
                                      for k in per_video[0]},
                      "connected_share": round(float(truth.mean()), 4)}, indent=1))


if __name__ == "__main__":
    main()
