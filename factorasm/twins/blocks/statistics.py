"""Figures of a blocks dataset against the paper's study (Sec. V-B), for ``factorasm stats``.

From what any dataset in the format has (labels, keyframes):

- ``videos``, ``keyframed_videos``;
- ``unique_assemblies``: distinct states (up to the model's symmetries) over the labelled
  videos' state sequences, the empty state included (the paper does not say whether its 311
  counts it); the same over the keyframed videos;
- ``single_video_share``: the share of those assemblies that occur in one video only;
- ``actions_per_video``, ``action_s`` (median labelled action length) and ``video_s`` (mean
  length: the last stored frame's time, else the last label's end).

From what only a twin has (``truth/summary.json``): ``occluded_share``, the share of frames
searched during actions whose model (every block with a joint) has at least half its pixels
hidden by hands, ``fully_occluded_share`` (at least 95% hidden), and ``mean_hidden`` (the mean
hidden share). The paper gives 145 videos, 61 keyframed, 311 unique assemblies (132 over the
keyframed videos), many occurring once, and the model "usually completely occluded during a
manipulation action".

The figures describe blocks datasets only: a dataset of another assembly (the chair twin) is
refused (:class:`NotBlocksDatasetError`), as its figures beside the paper's would compare
nothing.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from factorasm.assembly import load_model
from factorasm.assembly.labels import read_labels, state_sequence
from factorasm.data.format.dataset import read_manifest
from factorasm.data.format.tables import read_table
from factorasm.errors import DatasetFormatError, FactorasmError
from factorasm.twins.blocks.bricks import BLOCKS_MODEL

PAPER = {"videos": 145, "keyframed_videos": 61, "unique_assemblies": 311, "unique_assemblies_keyframed": 132}


class NotBlocksDatasetError(FactorasmError, ValueError):
    """A dataset whose model is not the blocks model: the statistics describe blocks datasets."""


def blocks_statistics(root: str | Path) -> dict[str, float | int | None]:
    """The figures of the blocks dataset at ``root`` (module docstring); twin-only ones are
    ``None`` for a dataset without ``truth/summary.json``. A dataset whose model describes
    another assembly than :data:`~factorasm.twins.blocks.bricks.BLOCKS_MODEL` (other parts,
    contacts or rules) raises :class:`NotBlocksDatasetError` naming it and its model."""
    root = Path(root)
    dataset, videos = read_manifest(root)
    model = dataset.model
    blocks = load_model(BLOCKS_MODEL)
    if model.fingerprint != blocks.fingerprint:
        raise NotBlocksDatasetError(
            f"{root}: dataset {dataset.name!r} is of the model {model.name!r} ({dataset.model_path}); `factorasm stats` "
            f"describes blocks datasets (model {blocks.name!r}) beside the paper's block-building study, and has "
            f"nothing to say of another assembly (`factorasm check` summarises any dataset)")
    seen: Counter[object] = Counter()
    keyframed_seen: set[object] = set()
    keyframed, actions, lengths, durations = 0, [], [], []
    for name in videos:
        if not (root / name / "labels.csv").exists():  # an unlabelled video has no assemblies to count
            continue
        labels = read_labels(root / name / "labels.csv", model)
        keys = {state.canonical_key() for state in state_sequence(labels, model)}
        seen.update(keys)
        if (root / name / "keyframes.csv").exists():
            keyframed += 1
            keyframed_seen |= keys
        intervals = sorted({(r.start, r.end) for r in labels})
        actions.append(len(intervals))
        lengths += [end - start for start, end in intervals]
        durations.append(_length(root / name, intervals))
    figures: dict[str, float | int | None] = {
        "videos": len(videos), "keyframed_videos": keyframed, "unique_assemblies": len(seen),
        "unique_assemblies_keyframed": len(keyframed_seen),
        "single_video_share": round(sum(1 for c in seen.values() if c == 1) / max(len(seen), 1), 4),
        "actions_per_video": round(float(np.mean(actions)), 2) if actions else 0.0,
        "action_s": round(float(np.median(lengths)), 2) if lengths else 0.0,
        "video_s": round(float(np.mean(durations)), 1) if durations else 0.0,
    }
    figures.update(_occlusion(root / "truth" / "summary.json"))
    return figures


def _length(folder: Path, intervals: list[tuple[float, float]]) -> float:
    """A video's length: its last stored frame's time, else its last label's end."""
    frames = folder / "frames.csv"
    if frames.exists():
        return float(read_table(frames, ("frame", "timestamp"))["timestamp"][-1])
    return max((end for _, end in intervals), default=0.0)


def _occlusion(path: Path) -> dict[str, float | None]:
    if not path.exists():
        return {"occluded_share": None, "fully_occluded_share": None, "mean_hidden": None}
    try:
        summaries = json.loads(path.read_text())
        visible = np.concatenate([np.asarray(s["visible"], dtype=float) for s in summaries] or [np.zeros(0)])
        unoccluded = np.concatenate([np.asarray(s["unoccluded"], dtype=float) for s in summaries] or [np.zeros(0)])
    except (ValueError, KeyError, TypeError) as error:
        raise DatasetFormatError(path, 0, "visible", f"not a twin summary: {error}") from None
    counted = unoccluded > 0
    hidden = 1.0 - visible[counted] / unoccluded[counted]
    if not hidden.size:
        return {"occluded_share": None, "fully_occluded_share": None, "mean_hidden": None}
    return {"occluded_share": round(float((hidden >= 0.5).mean()), 4),
            "fully_occluded_share": round(float((hidden >= 0.95).mean()), 4),
            "mean_hidden": round(float(hidden.mean()), 4)}


def format_statistics(figures: dict[str, float | int | None]) -> str:
    """The figures as a text table beside the paper's."""
    lines = [f"{'figure':<30} {'this dataset':>14} {'paper':>8}"]
    for key, value in figures.items():
        paper = PAPER.get(key, "")
        lines.append(f"{key:<30} {'-' if value is None else value!s:>14} {paper!s:>8}")
    return "\n".join(lines)
