"""The blocks twin's audit of its own timing: where the true snaps fall against the labels.

A model that finds the snap in the IMUs (a click) or in the images (a brick seated) knows the
physical state change; if the labelled boundaries sat at a regular lag from it, the model
would know the boundaries too, which no real annotator allows. This audit may read what only
the simulator knows (``truth/VIDEO.npz``: ``changes_stamp_s``, every physical state change in
the labels' receive-time base) beside the labels, so it applies to twins only; the
recording-only audit (:mod:`factorasm.twins.common.imu_audit`) applies to any dataset but can
only guess where the clicks are.

Per labelled action ``[start, end]`` (the k-th distinct interval of a video, which holds its
k-th state change ``c``), by kind (connect, disconnect) and over all: the share of actions whose
snap lies within one frame (``1 / frame_rate_hz``) of the end, and of either boundary; the
quartiles of ``end - c`` and their interquartile range; the share of snaps outside their label.
Over all actions also ``recording_click_within_0_1_s_of_the_snap``: how often the
recording-only audit's click (the largest jolt inside the label) is the true snap, within
0.1 s: the limit of that audit, which cannot tell a snap from a second press, a set-down or a
grasp.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from factorasm.assembly.labels import write_labels
from factorasm.data.format.dataset import Dataset, load_dataset
from factorasm.errors import DatasetFormatError, FactorasmError
from factorasm.twins.common.imu_audit import action_clicks

KINDS = ("connect", "disconnect")


def audit_snap_timing(root: str | Path, dataset: Dataset | None = None) -> dict[str, object]:
    """The figures of the module docstring for the twin folder ``root`` (JSON-ready; keys
    ``all``, ``connect``, ``disconnect``, each a dict of figures, and ``frame_s``).
    :class:`DatasetFormatError` names a truth file that lacks what it needs or whose changes do
    not match its video's labels."""
    root = Path(root)
    dataset = dataset or load_dataset(root)
    frame = 1.0 / dataset.frame_rate_hz
    lags: dict[str, list[float]] = {kind: [] for kind in KINDS}
    starts: dict[str, list[float]] = {kind: [] for kind in KINDS}
    found: list[bool] = []
    for video in dataset.videos:
        if not video.labels:
            continue
        changes = _truth_changes(root / "truth" / f"{video.name}.npz")
        intervals = sorted({(r.start, r.end, r.action) for r in video.labels})
        if len(intervals) != len(changes):
            raise DatasetFormatError(root / "truth" / f"{video.name}.npz", 0, "changes_stamp_s",
                                     f"{len(changes)} state changes against {len(intervals)} labelled actions in "
                                     f"{root / video.name / 'labels.csv'}")
        for (start, end, action), change in zip(intervals, changes):
            lags[action].append(end - change)
            starts[action].append(change - start)
        if video.imus:
            snap_of = {(start, end): change for (start, end, _), change in zip(intervals, changes)}
            found += [abs(when - snap_of[(start, end)]) <= 0.1 for start, end, when, _ in action_clicks(video)]
    if not any(lags.values()):
        raise FactorasmError(f"{root}: no labelled video to audit")
    figures = {kind: _figures(np.array(lags[kind]), np.array(starts[kind]), frame) for kind in KINDS if lags[kind]}
    figures["all"] = _figures(np.concatenate([lags[k] for k in KINDS]), np.concatenate([starts[k] for k in KINDS]), frame)
    if found:
        figures["all"]["recording_click_within_0_1_s_of_the_snap"] = round(float(np.mean(found)), 4)
    return {"frame_s": round(frame, 4), **figures}


def relabel_ends_at_snaps(root: str | Path) -> int:
    """The audit's control, in place: every labelled action of the twin folder ``root`` made to
    end at its true snap (``changes_stamp_s``), as a twin whose labels were placed from the
    physics would. Returns the number of actions moved. For tests and demonstrations only: it
    overwrites ``labels.csv`` files."""
    root = Path(root)
    dataset = load_dataset(root)
    moved = 0
    for video in dataset.videos:
        if not video.labels:
            continue
        path = root / video.name / "labels.csv"
        changes = _truth_changes(root / "truth" / f"{video.name}.npz")
        intervals = sorted({(r.start, r.end) for r in video.labels})
        end_of = {interval: float(change) for interval, change in zip(intervals, changes)}
        write_labels(path, [replace(r, end=max(end_of[(r.start, r.end)], r.start + 1e-3)) for r in video.labels])
        moved += len(intervals)
    return moved


def _truth_changes(path: Path) -> np.ndarray:
    if not path.is_file():
        raise DatasetFormatError(path, 0, "truth", "no truth file: the snap audit needs a twin's truth/ folder")
    with np.load(path) as truth:
        if "changes_stamp_s" not in truth:
            raise DatasetFormatError(path, 0, "changes_stamp_s", "missing (a twin written before the snap audit; "
                                     "simulate it again)")
        return np.asarray(truth["changes_stamp_s"], dtype=np.float64)


def _figures(lags: np.ndarray, starts: np.ndarray, frame: float) -> dict[str, object]:
    quartiles = np.percentile(lags, [25, 50, 75])
    return {"actions": int(len(lags)),
            "snap_within_one_frame_of_end": round(float((np.abs(lags) <= frame).mean()), 4),
            "snap_within_one_frame_of_a_boundary": round(float(((np.abs(lags) <= frame) | (np.abs(starts) <= frame)).mean()), 4),
            "end_minus_snap_s_quartiles": [round(float(q), 3) for q in quartiles],
            "end_minus_snap_s_iqr": round(float(quartiles[2] - quartiles[0]), 3),
            "snap_outside_its_label": round(float(((lags < 0) | (starts < 0)).mean()), 4)}
