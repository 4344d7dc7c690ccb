"""What a cross-validation run writes, and reads back: fold records, tables, predictions, plots.

Fold files hold one JSON record per test video (:func:`result_record`); everything else under a
run's folder is derived from them (:func:`write_outputs`). Every file is written atomically: to
a temporary file beside it, then renamed into place, so a crash never leaves half a file.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from factorasm.assembly import AssemblyState
from factorasm.evaluation.actions import ActionVocabulary
from factorasm.evaluation.metrics import format_mean_std, pooled_f1_at_k
from factorasm.experiments.predictions import PredictedVideo, write_predictions
from factorasm.files import atomic_write, csv_text
from factorasm.pipelines.protocol import FoldResult

SUMMARY_COLUMNS = {"Accuracy": "accuracy", "Edit Score": "edit", "Overlap Score": "overlap"}
"""The paper's table columns and the metric each reports (``mean+/-std`` over test videos)."""
F1_THRESHOLDS = (10, 25, 50)
MEAN_F1_COLUMNS = {f"F1@{k} (mean over videos)": f"f1@{k}" for k in F1_THRESHOLDS}
"""Segmental F1 per video (Lea et al., CVPR 2017), ``mean+/-std`` over test videos."""
POOLED_F1_COLUMNS = {f"F1@{k} (pooled over videos)": k for k in F1_THRESHOLDS}
"""Segmental F1 of the TP, FP and FN summed over every test video (MS-TCN's convention,
:func:`~factorasm.evaluation.metrics.pooled_f1_at_k`): one number, no spread."""
ROWS = ("assembly", "action")
METRICS = ("accuracy", "edit", "overlap", "f1@10", "f1@25", "f1@50")
REPORTED_DIGITS = 9
"""Significant digits of the fitted parameters in ``per_video.csv``: a fit's last bits follow the
machine's BLAS and SIMD kernels, so the report stops where every machine agrees."""


def reported_parameters(parameters: Mapping[str, float]) -> dict[str, float]:
    """``parameters`` rounded to :data:`REPORTED_DIGITS` significant digits, for the report."""
    return {name: float(f"{value:.{REPORTED_DIGITS}g}") for name, value in parameters.items()}


def result_record(fold: int, result: FoldResult) -> dict[str, object]:
    """A test video's result as JSON-ready data, with its fold."""
    record = dataclasses.asdict(result)
    record["fold"] = fold
    record["predicted"] = result.predicted.tolist()
    record["truth"] = result.truth.tolist()
    record["times"] = np.asarray(result.times, dtype=np.float64).tolist()
    return record


def load_fold_results(out: str | Path) -> list[dict[str, object]]:
    """Every finished test video's record (fold, predictions, metrics, ...), in fold order."""
    records = []
    for path in sorted((Path(out) / "folds").glob("fold_*.json")):
        records.extend(json.loads(path.read_text()))
    return records


def summary_table(records: Sequence[dict[str, object]],
                  actions: ActionVocabulary | None = None) -> dict[str, dict[str, str]]:
    """``{"assembly" | "action": {column: value}}`` over the test videos: the paper's columns
    (:data:`SUMMARY_COLUMNS`) and the per-video F1 (:data:`MEAN_F1_COLUMNS`) as ``mean+/-std``,
    then, given the ``actions`` that derive action labels from the records' state labels, the
    pooled F1 (:data:`POOLED_F1_COLUMNS`) as one number (``"61.3"``)."""
    columns = {**SUMMARY_COLUMNS, **MEAN_F1_COLUMNS}
    table = {row: {column: format_mean_std([r["metrics"][row][key] for r in records])
                   for column, key in columns.items()} for row in ROWS}
    if actions is not None:
        for row, pooled in pooled_f1(records, actions).items():
            table[row].update({column: f"{pooled[k]:.1f}" for column, k in POOLED_F1_COLUMNS.items()})
    return table


def pooled_f1(records: Sequence[dict[str, object]], actions: ActionVocabulary) -> dict[str, dict[int, float]]:
    """``{row: {k: F1@k}}`` with the true positives, false positives and false negatives of
    every test video summed before the F1 (:func:`~factorasm.evaluation.metrics.pooled_f1_at_k`),
    for the state labels (``"assembly"``) and the action labels derived from them (``"action"``),
    as the per-video metrics take them (no background label)."""
    labels = {"assembly": [(np.asarray(r["predicted"]), np.asarray(r["truth"])) for r in records]}
    labels["action"] = [(actions.frame_labels(p), actions.frame_labels(t)) for p, t in labels["assembly"]]
    return {row: {k: pooled_f1_at_k([p for p, _ in labels[row]], [t for _, t in labels[row]], k)
                  for k in F1_THRESHOLDS} for row in ROWS}


def write_outputs(out: Path, records: Sequence[dict[str, object]], actions: ActionVocabulary, plots: bool,
                  frame_rate_hz: float | None = None,
                  labelled: Mapping[str, Sequence[AssemblyState]] | None = None) -> None:
    """``summary.csv``, ``per_video.csv``, ``predictions/`` (the layout of
    :mod:`factorasm.experiments.predictions`) and (``plots``) ``plots/``. ``labelled``: each
    video's labelled states per frame (``frame_states``), so ``predictions/`` names states in the
    variant the labels show; a video without an entry is named by the vocabulary's representatives."""
    table = summary_table(records, actions)
    header = list(table["assembly"])
    rows = [["name", *header]] + [[row, *(table[row][column] for column in header)] for row in ROWS]
    atomic_write(out / "summary.csv", csv_text(rows))
    header = ["video", "fold", "out_of_vocabulary", "vocabulary_size", "w_obs", "parameters", "seconds"]
    header += [f"{row}_{metric}" for row in ("assembly", "action") for metric in METRICS]
    lines = [header]
    for r in records:
        lines.append([r["video"], r["fold"], f"{r['out_of_vocabulary']:.4f}", r["vocabulary_size"], r["w_obs"],
                      json.dumps(reported_parameters(r["parameters"])), f"{r['seconds']:.2f}"]
                     + [f"{r['metrics'][row][metric]:.2f}" for row in ("assembly", "action") for metric in METRICS])
    atomic_write(out / "per_video.csv", csv_text(lines))
    step = 1.0 / frame_rate_hz if frame_rate_hz else 1.0  # runs written before records kept their times
    write_predictions(out / "predictions", actions.states, [
        PredictedVideo(r["video"], np.asarray(r.get("times", np.arange(len(r["predicted"])) * step), dtype=np.float64),
                       np.asarray(r["predicted"], dtype=np.intp), np.asarray(r["truth"], dtype=np.intp),
                       (labelled or {}).get(r["video"]))
        for r in records])
    if plots:
        from factorasm.experiments.plots import plot_confusion, plot_segments

        names = [short_name(state) for state in actions.states]
        for r in records:
            plot_segments(np.array(r["truth"]), np.array(r["predicted"]), out / "plots" / f"{r['video']}.png",
                          frame_rate_hz=frame_rate_hz, names=names, title=f"{r['video']}: assembly accuracy {r['metrics']['assembly']['accuracy']:.1f}, "
                                f"edit {r['metrics']['assembly']['edit']:.1f}")
        plot_confusion([np.array(r["truth"]) for r in records], [np.array(r["predicted"]) for r in records],
                       out / "plots" / "confusion.png")


def short_name(state: AssemblyState) -> str:
    """A segment label: joint and component counts (``6j 2c``); ``predictions/states.csv`` has the joints."""
    return f"{len(state.joints)}j {len(state.components)}c"
