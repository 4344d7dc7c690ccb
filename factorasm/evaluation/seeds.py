"""One experiment over several twin seeds: spread across videos and across seeds.

A twin's seed draws a new set of recordings (builders, timings, noise). A figure that holds
on one seed may not hold on another, so the tables report both spreads: over every test video
of every seed (``mean +/- std over videos``), and of the per-seed means (``+/- std over
seeds``, with ``n`` seeds), which says how much a single 18-video table can be trusted.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from factorasm.files import atomic_write, csv_text

METRICS = ("assembly_accuracy", "assembly_edit", "assembly_overlap", "assembly_f1@50",
           "action_accuracy", "action_edit", "action_overlap", "action_f1@50")


def per_video_metrics(run: Path) -> dict[str, np.ndarray]:
    """The columns of ``run/per_video.csv`` named in ``METRICS``, as float arrays (videos,)."""
    with (run / "per_video.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    return {m: np.array([float(r[m]) for r in rows]) for m in METRICS if rows and m in rows[0]}


def seed_summary(runs: Mapping[int, Path]) -> dict[str, dict[str, float]]:
    """Per metric: ``mean``, ``std_videos`` (over every video of every seed), ``std_seeds``
    (of the per-seed means) and ``seeds``, for runs of one configuration keyed by seed."""
    tables = {seed: per_video_metrics(run) for seed, run in runs.items()}
    summary = {}
    for metric in METRICS:
        per_seed = [t[metric] for t in tables.values() if metric in t]
        if not per_seed:
            continue
        pooled = np.concatenate(per_seed)
        means = np.array([values.mean() for values in per_seed])
        summary[metric] = {"mean": float(pooled.mean()), "std_videos": float(pooled.std()),
                           "std_seeds": float(means.std(ddof=1)) if len(means) > 1 else 0.0, "seeds": len(means)}
    return summary


def write_seed_table(out: Path, cells: Mapping[str, Mapping[int, Path]], columns: Sequence[str] = METRICS) -> list[list[str]]:
    """``out/seeds.csv``: one row per cell (a configuration name), each metric as
    ``mean+/-std_videos (+/-std_seeds)``; returns the rows, header first."""
    rows = [["cell", "seeds", *columns]]
    for name, runs in cells.items():
        summary = seed_summary(runs)
        rows.append([name, str(len(runs)), *(
            f"{summary[m]['mean']:.1f}+/-{summary[m]['std_videos']:.1f} (+/-{summary[m]['std_seeds']:.1f})"
            if m in summary else "" for m in columns)])
    atomic_write(out / "seeds.csv", csv_text(rows))
    return rows
