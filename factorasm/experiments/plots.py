"""Figures (matplotlib, PNG, headless): one video's streams with its true segments."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from factorasm.assembly.labels import state_sequence
from factorasm.data.dataset import Dataset, Video


def plot_video(dataset: Dataset, video: Video, out: str | Path) -> Path:
    """Write a PNG of one video: the fused position (x, y, z) of every part over time, one line
    per part, the number of marker detections per frame, and the true assembly segments shaded
    and numbered (segment k holds the state after the k-th labelled action)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    times, observations = dataset.part_observations(video)
    states = state_sequence(video.labels, dataset.model)
    ends = sorted({row.end for row in video.labels})
    boundaries = [0.0, *ends, float(times[-1]) if len(times) else 0.0]
    detections = np.zeros(len(times))
    for table in video.markers.values():
        np.add.at(detections, np.searchsorted(times, table.timestamp), 1)
    figure, axes = pyplot.subplots(4, 1, figsize=(11, 8), sharex=True, height_ratios=[3, 3, 3, 1.5])
    for axis_index, (axis, name) in enumerate(zip(axes[:3], "xyz")):
        for k, part in enumerate(observations.parts):
            seen = observations.observed[:, k]
            values = np.where(seen, observations.poses[:, k, axis_index, 3], np.nan)
            axis.plot(times, values, lw=1.2, label=part)
        axis.set_ylabel(f"{name} (m)")
    axes[3].bar(times, detections, width=0.45, color="0.4")
    axes[3].set_ylabel("detections")
    axes[3].set_xlabel("time (s)")
    for axis in axes:
        for k, (a, b) in enumerate(itertools.pairwise(boundaries)):
            if k % 2:
                axis.axvspan(a, b, color="0.92", zorder=0)
    for k, (a, b) in enumerate(itertools.pairwise(boundaries)):
        axes[0].text((a + b) / 2, 1.02, f"s{k}\n{len(states[k].joints)}j", transform=axes[0].get_xaxis_transform(),
                     ha="center", va="bottom", fontsize=7)
    axes[0].legend(loc="upper left", fontsize=7, ncol=3)
    figure.suptitle(f"{dataset.name} / {video.name}: fused part positions and true segments (s_k, joints)", y=0.995)
    figure.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)
    pyplot.close(figure)
    return out
