"""Figures (matplotlib, PNG, headless): one video's streams with its true segments."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly.labels import state_sequence
from factorasm.data.format.dataset import Dataset, Video
from factorasm.evaluation.calibration import ReliabilityBins
from factorasm.text import counted
from factorasm.segmental.segments import labels_to_segments


def plot_video(dataset: Dataset, video: Video, out: str | Path) -> Path:
    """Write a PNG of one video: the fused position (x, y, z) of every part over time, one line
    per part, the number of marker detections per frame, and the true assembly segments shaded
    and numbered (segment k holds the state after the k-th labelled action)."""
    pyplot = _pyplot()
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
    return _save(figure, out)


def plot_segments(truth: NDArray[np.intp], predicted: NDArray[np.intp], out: str | Path, title: str = "",
                  frame_rate_hz: float | None = None, names: Sequence[str] | None = None) -> Path:
    """Write a PNG of one video's true and predicted assembly segments on a time axis (two
    bars of coloured segments, as the paper's chair figure), each labelled ``s<index>`` with
    ``names[index]`` below it where given, and a caption that says so. Labels are
    candidate-state indices (``predictions/states.csv`` of the run)."""
    legend = "s<k>: state k of predictions/states.csv (one colour per state)"
    if names is not None:
        legend += "; below it: its joints (j) and components (c)"
    return plot_timelines({"true": truth, "predicted": predicted}, out, title, frame_rate_hz, names, legend)


def plot_timelines(rows: Mapping[str, NDArray[np.intp]], out: str | Path, title: str = "",
                   frame_rate_hz: float | None = None, names: Sequence[str] | None = None,
                   legend: str = "s<k>: class k (one colour per class)") -> Path:
    """Write a PNG of labelled timelines of one video, one bar of coloured segments per entry
    of ``rows`` (name: (T,) labels), top to bottom in order, each segment labelled ``s<index>``
    with ``names[index]`` below it where given and wide enough, and ``legend`` as a caption."""
    pyplot = _pyplot()
    scale = 1.0 / frame_rate_hz if frame_rate_hz else 1.0
    states = np.unique(np.concatenate(list(rows.values())))
    palette = "tab20" if len(states) <= 20 else "gist_ncar"  # every state of the figure its own colour
    colours = pyplot.get_cmap(palette)(np.linspace(0, 1, max(len(states), 2), endpoint=palette != "tab20"))
    colour = {int(s): colours[k] for k, s in enumerate(states)}
    figure, axis = pyplot.subplots(figsize=(11, 1.1 + 0.8 * len(rows)))
    length = max(len(labels) for labels in rows.values())
    for row, labels in enumerate(list(rows.values())[::-1]):
        for state, first, last in labels_to_segments(labels):
            start, width = first * scale, (last - first + 1) * scale
            axis.broken_barh([(start, width)], (row - 0.4, 0.8), facecolors=colour[int(state)], edgecolor="white")
            if width >= 0.02 * length * scale:
                label = f"s{int(state)}" + (f"\n{names[int(state)]}" if names is not None else "")
                axis.text(start + width / 2, row, label, ha="center", va="center", fontsize=6)
    axis.set_yticks(range(len(rows)), list(rows)[::-1])
    axis.set_xlabel("time (s)" if frame_rate_hz else "frame")
    axis.set_xlim(0, length * scale)
    axis.set_title(title, fontsize=9)
    figure.text(0.01, 0.01, legend, fontsize=7, color="0.3", ha="left", va="bottom")
    return _save(figure, out)


def plot_confusion(truths: Sequence[NDArray[np.intp]], predictions: Sequence[NDArray[np.intp]], out: str | Path) -> Path:
    """Write a PNG of the per-state confusion matrix over all frames of all videos: row ``i``,
    column ``j`` is the share of frames of true state ``i`` predicted as ``j`` (rows sum to 1)."""
    pyplot = _pyplot()
    truth, predicted = np.concatenate(truths), np.concatenate(predictions)
    states = np.unique(np.concatenate([truth, predicted]))
    index = {int(s): k for k, s in enumerate(states)}
    counts = np.zeros((len(states), len(states)))
    np.add.at(counts, ([index[int(s)] for s in truth], [index[int(s)] for s in predicted]), 1)
    shares = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
    size = min(3 + 0.35 * len(states), 16)
    figure, axis = pyplot.subplots(figsize=(size, size))
    image = axis.imshow(shares, cmap="Blues", vmin=0, vmax=1)
    ticks = np.arange(len(states))
    axis.set_xticks(ticks, [f"s{s}" for s in states], rotation=90, fontsize=7)
    axis.set_yticks(ticks, [f"s{s}" for s in states], fontsize=7)
    axis.set_xlabel("predicted state")
    axis.set_ylabel("true state")
    figure.colorbar(image, ax=axis, fraction=0.046, label="share of the true state's frames")
    axis.set_title(f"confusion over {counted(len(truth), 'frame')}", fontsize=9)
    return _save(figure, out)


def plot_reliability(methods: Mapping[str, tuple[ReliabilityBins, ReliabilityBins]], out: str | Path,
                     title: str = "") -> Path:
    """Write a PNG of reliability diagrams, one panel per method of ``methods`` (name: bins
    before and after the temperature): each bin's accuracy against its mean confidence, the
    diagonal being perfect calibration, with the ECE of each in the legend
    (:mod:`factorasm.evaluation.calibration`)."""
    pyplot = _pyplot()
    figure, axes = pyplot.subplots(1, len(methods), figsize=(2.9 * len(methods) + 0.4, 3.2), squeeze=False)
    for axis, (method, (before, after)) in zip(axes[0], methods.items()):
        axis.plot([0, 1], [0, 1], color="0.7", linewidth=1)
        for bins, name, colour in ((before, "raw", "tab:red"), (after, "tempered", "tab:blue")):
            confidence, accuracy, frames = bins.curve()
            axis.plot(confidence, accuracy, marker="o", markersize=3, color=colour, linewidth=1,
                      label=f"{name}: ECE {bins.ece():.1f}")
        axis.set_xlim(0, 1)
        axis.set_ylim(0, 1)
        axis.set_xlabel("confidence (max marginal)", fontsize=8)
        axis.set_title(method, fontsize=9)
        axis.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("accuracy of the arg-max class", fontsize=8)
    figure.suptitle(title, fontsize=9)
    return _save(figure, out)


def _pyplot():
    """matplotlib's pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    return pyplot


def _save(figure, out: str | Path) -> Path:
    from matplotlib import pyplot

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(out, dpi=100)
    pyplot.close(figure)
    return out
