"""The blocks half's video figure: keyframes with their states, and the IMUs' gyro magnitudes
with the true "same rigid body" intervals shaded."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from scipy.special import expit

from factorasm.assembly import AssemblyState
from factorasm.assembly.labels import state_sequence
from factorasm.data.format.dataset import Dataset, Video
from factorasm.data.format.streams import state_segments
from factorasm.errors import FactorasmError
from factorasm.experiments.plots import _pyplot, _save

MAX_KEYFRAMES = 6
DEPTH_RANGE_M = (0.40, 0.62)
"""Depth shown in the keyframes' colour scale: from a hand above the table to the table."""


def plot_blocks_video(dataset: Dataset, video: Video, out: str | Path) -> Path:
    """Write a PNG of one blocks video: up to six keyframes (spread over the video) with the
    state of their segment, their depth images under them; below, one row per block of its gyroscope magnitude ``|w|``
    (rad/s, receive time), its background shaded where the true state joins it to other blocks
    (the shade names the component by its first block's colour); action intervals in grey."""
    pyplot = _pyplot()
    model = dataset.model
    states = state_sequence(video.labels, model)
    segments = state_segments(video.labels, last=float(video.rgbd.timestamps[-1]) if video.rgbd is not None and len(video.rgbd)
                              else np.inf)
    if not video.imus and (video.rgbd is None or not len(video.rgbd)):
        raise FactorasmError(f"{video.folder}: no IMU samples and no RGB-D frames to plot")
    keyframes = list(video.keyframes)
    if len(keyframes) > MAX_KEYFRAMES:
        keyframes = [keyframes[int(i)] for i in np.linspace(0, len(keyframes) - 1, MAX_KEYFRAMES).round()]
    parts = [p for p in model.part_names if p in video.imus and len(video.imus[p].timestamp)]
    columns = max(len(keyframes), 1)
    figure = pyplot.figure(figsize=(2.3 * max(columns, 5), 4.6 + 0.55 * len(parts)))
    grid = figure.add_gridspec(3, columns, height_ratios=[2.3, 1.9, 0.55 * max(len(parts), 1)])
    for k, keyframe in enumerate(keyframes):
        row = int(np.flatnonzero(video.rgbd.timestamps == keyframe.timestamp)[0])
        axis = figure.add_subplot(grid[0, k])
        axis.imshow(video.rgbd.rgb(row))
        axis.set_axis_off()
        axis.set_title(f"s{keyframe.segment} at {keyframe.timestamp:.1f} s\n{_describe(states[keyframe.segment])}",
                       fontsize=6)
        depth = video.rgbd.depth_m(row)
        axis = figure.add_subplot(grid[1, k])
        axis.imshow(np.where(depth > 0, depth, np.nan), cmap="viridis_r", vmin=DEPTH_RANGE_M[0], vmax=DEPTH_RANGE_M[1])
        axis.set_axis_off()
        axis.set_title(f"depth {DEPTH_RANGE_M[0]:.2f}-{DEPTH_RANGE_M[1]:.2f} m (white: no reading)", fontsize=6)
    axes = figure.add_subplot(grid[2, :])
    end = max([float(video.imus[p].timestamp[-1]) for p in parts] + [segments[-1][0], 1.0]
              + ([float(video.rgbd.timestamps[-1])] if video.rgbd is not None and len(video.rgbd) else []))
    for row, part in enumerate(parts):
        table = video.imus[part]
        speed = np.linalg.norm(table.gyro, axis=1)
        base = len(parts) - 1 - row
        axes.plot(table.timestamp, base + np.clip(speed / 4.0, 0, 0.95), lw=0.6, color="k")
        for (start, stop), state in zip(segments, states):
            component = state.component_of(part)
            if len(component) > 1:
                colour = model.part_colors.get(component[0], (0.6, 0.6, 0.6))
                axes.axhspan(base, base + 1, xmin=start / end, xmax=min(stop, end) / end, color=colour, alpha=0.25, lw=0)
    for start, stop in sorted({(r.start, r.end) for r in video.labels}):
        axes.axvspan(start, stop, color="0.85", zorder=0)
    axes.set_xlim(0, end)
    axes.set_ylim(0, len(parts))
    axes.set_yticks(np.arange(len(parts)) + 0.5, parts[::-1], fontsize=7)
    axes.set_xlabel("receive time (s); |gyro| per block (0-4 rad/s per row); shaded: joined to others in the true state; "
                    "grey: labelled actions", fontsize=7)
    figure.suptitle(f"{dataset.name} / {video.name}: keyframes, IMU gyro magnitudes, true rigid bodies", fontsize=9)
    return _save(figure, out)


def _describe(state: AssemblyState) -> str:
    """Short text of a state: its multi-block components, e.g. ``red_2x4+blue_2x2``."""
    groups = ["+".join(p.replace("_2x", ":") for p in c) for c in state.components if len(c) > 1]
    return "\n".join(textwrap.fill(g, 28) for g in groups) if groups else "(nothing joined)"


def plot_connections(log_odds_file: str | Path, out: str | Path, max_pairs: int = 28) -> Path:
    """Write a PNG of a video's connection classifier output (a ``train-imu`` run's
    ``log_odds/VIDEO.npz``): one row per pair (up to ``max_pairs``), the calibrated probability
    ``sigmoid(z')`` as a line over the true "same rigid body" intervals (shaded), invalid samples
    left blank."""
    pyplot = _pyplot()
    with np.load(log_odds_file) as stored:
        times, pairs, z = stored["times"], stored["pairs"], stored["log_odds"]
        valid, truth = stored["valid"], stored["truth"]
    shown = min(len(pairs), max_pairs)
    figure, axes = pyplot.subplots(shown, 1, figsize=(12, 0.45 * shown + 1), sharex=True, squeeze=False)
    for p, axis in enumerate(axes[:, 0]):
        axis.fill_between(times, 0, 1, where=truth[p], color="#b8d8b8", step="mid", linewidth=0)
        axis.plot(times, np.where(valid[p], expit(z[p]), np.nan), color="#1f4e9e", linewidth=0.8)
        axis.set_ylim(-0.05, 1.05)
        axis.set_yticks([])
        axis.set_ylabel(f"{pairs[p][0]}\n{pairs[p][1]}", rotation=0, ha="right", va="center", fontsize=6)
    axes[-1, 0].set_xlabel("time (s); line: predicted P(same rigid body); shade: true")
    figure.suptitle(f"{Path(log_odds_file).stem}: connection classifier against the labels")
    return _save(figure, out)
