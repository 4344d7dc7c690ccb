"""``factorasm crossval duplo_blocks --segments known``: the paper's blocks experiment (Sec. V-B)
end to end, every factor the model file declares fused in one model.

The protocol: the keyframed videos, leave one video out (or k folds), ground-truth segments and
keyframes, the state space, transitions and every weight fitted on each fold's training videos
(:mod:`factorasm.pipelines.known_segments`), edit scores of the assembly states and of the
actions between them (:mod:`.blocks_states`). The evidence is read from the runs that cache it
(:mod:`.blocks_inputs`): the IMU connection odds of a ``train-imu`` run (the paper's 5-fold
protocol over every video: each video's odds come from the classifier of the one fold that did
not train on it) and the image scores of an ``image-assembly`` run (computed once per video;
they do not depend on training).

**Cells** (:func:`blocks_cells`): each combination the tables need of the declared factors, with
and without the sequence model: ``IMU``, ``VIDEO`` (template registration), ``POSE GRAPH`` (the
image factor's pose-graph route), their fusions, each ``+ SEQ``. One task per cell and fold on
an executor; a run folder (``OUT``) holds::

    config.json                 model, data, factors, the input runs' configurations, folds, cells, versions
    cells/CELL/folds/fold_NN.json   one file per finished fold (written atomically; --resume keeps them)
    cells/CELL/summary.csv      the cell's table (rows assembly, action; mean+/-std over videos)
    cells/CELL/per_video.csv    every test video's edit scores, out-of-vocabulary share and fitted weights
    cells/CELL/predictions.csv  per video and segment: keyframe time, true and predicted state
    plots/VIDEO.png             the paper's error figure: predicted over true states, drawn
    plots/confused.png          the (true, predicted) pairs most often confused, drawn
                                (both of the cell fusing the most factors with the sequence model)
    states.csv                  the candidate states (index, joints)
    summary.csv                 the paper's results table: rows VIDEO, VIDEO + IMU (each + SEQ);
                                columns Edit Score (assembly), Edit Score (action)
    ablation.csv                the paper's ablation: IMU, VIDEO, VIDEO + IMU, VIDEO + IMU + SEQ with
                                the relative improvement in error rate, then the cells beyond the paper
    paper.csv                   the paper's figures of both tables, for comparison

**Joint segmentation** (``segments="joint"``, beyond the paper): the same videos on the full
streams (:func:`~.blocks_inputs.stream_corpus`: a 1-second grid, the IMU samples and every stored
frame but the keyframes), each cell of the factors with stream evidence decoded by the
semi-Markov layer (:mod:`factorasm.pipelines.joint_segments`), metrics over bins. ``summary.csv``
then lists every cell with accuracy, edit, overlap and F1@50 of the assembly states and the
action edit (:data:`JOINT_HEADER`); there is no ablation or paper table (the paper has no such
row), no plots, and ``predictions.csv`` has one row per bin.

The relative improvement of a row is the paper's: ``(100 - e_before) / (100 - e) - 1`` in per
cent, ``e`` the mean assembly edit score and ``e_before`` that of the row it is compared with (the
row above it for the paper's rows, named in ``compared with``).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from factorasm.assembly import load_model
from factorasm.errors import FactorasmError
from factorasm.executors import Executor
from factorasm.experiments.blocks_inputs import (BIN_S, BLOCKS_FACTORS, FACTOR_TERMS, JOINT_FACTORS, RUN_CONFIGS,
                                                 RUN_KINDS, SIGNED_TERMS, BlocksCorpus, blocks_corpus, stream_corpus)
from factorasm.experiments.blocks_states import PhysicalActions
from factorasm.experiments.crossval import fold_groups
from factorasm.experiments.outputs import load_fold_results, result_record, summary_table
from factorasm.experiments.run_folders import record_run_config
from factorasm.files import atomic_write, csv_text, library_versions
from factorasm.pipelines.corpus import cached_dataset
from factorasm.pipelines.joint_segments import run_joint_fold
from factorasm.pipelines.known_segments import FusionSettings, run_known_fold
from factorasm.pipelines.protocol import FoldResult
from factorasm.text import counted

Progress = Callable[[str], None]
PAPER_RESULTS = {"VIDEO": ("61.2+/-36.3", "58.6+/-35.9"), "VIDEO + IMU": ("77.5+/-28.6", "72.8+/-29.8")}
"""The paper's "Results: Block-building dataset" (assembly edit, action edit)."""
PAPER_ABLATION = {"IMU": "40.3+/-18.1", "VIDEO": "43.5+/-23.0", "VIDEO + IMU": "54.8+/-21.5",
                  "VIDEO + IMU + SEQ": "77.5+/-28.6"}
"""The paper's "Ablation study" (assembly edit), in its row order."""
RESULT_ROWS = {"VIDEO": "VIDEO + SEQ", "VIDEO + IMU": "VIDEO + IMU + SEQ",
               "VIDEO + IMU + POSE GRAPH": "VIDEO + IMU + POSE GRAPH + SEQ"}
"""Each results row and the cell it reads (the paper's rows decode with the sequence model)."""
SUMMARY_HEADER = ["name", "Edit Score (assembly)", "Edit Score (action)"]
JOINT_COLUMNS = {"Accuracy": "Accuracy", "Edit Score": "Edit Score", "Overlap Score": "Overlap Score",
                 "F1@50": "F1@50 (mean over videos)"}
"""The joint summary's assembly columns and the column of a cell's own table each reads."""
JOINT_HEADER = ["name", *(f"{c} (assembly)" for c in JOINT_COLUMNS), "Edit Score (action)"]
SEGMENTS = ("known", "joint")
"""How a blocks run cuts the streams (module docstring)."""
ABLATION_HEADER = ["name", "Edit Score", "Rel. Improvement", "compared with", "Edit Score (action)"]


class BlocksRunError(FactorasmError):
    """A blocks cross-validation that cannot start, resume or finish; finished folds stay on disk."""


@dataclass(frozen=True)
class Cell:
    """One row of the tables: the fused ``factors`` and whether the sequence model decodes."""

    factors: tuple[str, ...]
    sequence_model: bool

    @property
    def name(self) -> str:
        return " + ".join([BLOCKS_FACTORS[f] for f in self.factors] + (["SEQ"] if self.sequence_model else []))

    @property
    def folder(self) -> str:
        return self.name.lower().replace(" + ", "+").replace(" ", "_")

    def settings(self) -> FusionSettings:
        terms = tuple(t for f in self.factors for t in FACTOR_TERMS[f])
        return FusionSettings(terms, self.sequence_model, tuple(t for t in terms if t in SIGNED_TERMS))


def blocks_cells(factors: Sequence[str]) -> list[Cell]:
    """The cells the tables need of the declared ``factors`` (module docstring), the paper's
    ablation rows first: each factor alone, the image and IMU fused, all three fused."""
    order = [f for f in ("template_registration", "imu_connection", "pose_graph") if f in factors]
    groups: list[tuple[str, ...]] = [(f,) for f in ("imu_connection", "template_registration", "pose_graph") if f in factors]
    if {"template_registration", "imu_connection"} <= set(factors):
        groups.append(("template_registration", "imu_connection"))
    if len(order) == 3:
        groups.append(tuple(order))
    return [Cell(g, sequence_model) for sequence_model in (False, True) for g in groups]


@dataclass(frozen=True)
class BlocksPlan:
    """A blocks run: the model file, the dataset, the input runs (``{"imu": train-imu folder,
    "image": image-assembly folder}``), the folds (``"loo"`` or k, drawn by ``fold_seed``), and
    the ``segments`` (``"known"`` or ``"joint"``)."""

    model: Path
    data: Path
    runs: dict[str, Path]
    folds: str = "loo"
    fold_seed: int | None = None
    plots: bool = True
    segments: str = "known"

    def __post_init__(self) -> None:
        if self.segments not in SEGMENTS:
            raise BlocksRunError(f"--segments {self.segments!r}: a blocks run takes {', '.join(SEGMENTS)}")


def run_blocks_crossval(plan: BlocksPlan, out: str | Path, executor: Executor, resume: bool = False,
                        progress: Progress = lambda message: None) -> list[list[str]]:
    """Run ``plan`` into ``out`` (module docstring) and return the rows of ``summary.csv``. Raises
    :class:`BlocksRunError` naming the failed folds (after writing every other one)."""
    out = Path(out)
    model = load_model(plan.model)
    dataset = cached_dataset(plan.data, plan.model)
    if model.fingerprint != dataset.model.fingerprint:
        raise BlocksRunError(f"model file {plan.model} describes another assembly than {plan.data}'s model")
    factors = list(model.factor_specs)
    if plan.segments == "joint":
        left_out = [f for f in factors if f not in JOINT_FACTORS]
        factors = [f for f in factors if f in JOINT_FACTORS]
        if left_out:
            progress(f"note: joint segmentation leaves out {', '.join(left_out)} (evidence at keyframes only)")
        if not factors:
            raise BlocksRunError(f"model file {plan.model} declares none of {', '.join(JOINT_FACTORS)}, the factors "
                                 f"joint segmentation fuses")
    progress(f"reading the evidence of {', '.join(factors)} for the keyframed videos of {plan.data}")
    corpus = (stream_corpus if plan.segments == "joint" else blocks_corpus)(dataset, factors, plan.runs)
    groups = fold_groups([v.name for v in corpus.videos], plan.folds, plan.fold_seed)
    cells = blocks_cells(factors)
    record_run_config(out, _config(plan, dataset, factors, groups, cells), resume, BlocksRunError)
    start = {f: float(model.factor_specs[f].get("weight", 0)) for f in factors if model.factor_specs[f].get("weight")}
    pending = [(cell, k) for cell in cells for k in range(len(groups)) if not _fold_path(out, cell, k).exists()]
    progress(f"{out}: {counted(len(cells), 'cell')} x {counted(len(groups), 'fold')}, {len(pending)} to run")
    failures = _run_tasks(corpus, groups, pending, start, plan.segments, executor, out, progress)
    if failures:
        raise BlocksRunError(f"{len(failures)} of {len(cells) * len(groups)} folds failed; the others are in "
                             f"{out / 'cells'} (--resume runs the rest); " + "; ".join(
                                 f"{cell.name} fold {k} ({', '.join(groups[k])}): {error!r}"
                                 for (cell, k), error in failures[:3]))
    if plan.segments == "joint":
        return write_joint_tables(out, corpus, cells)
    summary = write_tables(out, corpus, cells)
    if plan.plots:
        write_plots(out, corpus, cells)
    return summary


def write_plots(out: Path, corpus: BlocksCorpus, cells: Sequence[Cell]) -> None:
    """``plots/VIDEO.png`` (the paper's error figure) and ``plots/confused.png`` of the cell
    that fuses the most factors with the sequence model."""
    from factorasm.experiments.state_thumbnails import plot_confusions, plot_sequences

    cell = max((c for c in cells if c.sequence_model), key=lambda c: len(c.factors))
    records = load_fold_results(out / "cells" / cell.folder)
    for r in records:
        edit = r["metrics"]["assembly"]["edit"]
        plot_sequences(corpus.candidates, r["truth"], r["predicted"], out / "plots" / f"{r['video']}.png",
                       f"{r['video']}, {cell.name}: predicted (top, wrong ones framed) over true; assembly edit {edit:.1f}")
    plot_confusions(corpus.candidates, {r["video"]: (r["truth"], r["predicted"]) for r in records},
                    out / "plots" / "confused.png")


def _config(plan: BlocksPlan, dataset, factors: list[str], groups: list[list[str]],  # noqa: ANN001 - a Dataset
            cells: list[Cell]) -> dict[str, object]:
    """Everything that determines the results, and the versions that produced them."""
    inputs = {}
    for factor in factors:
        path = plan.runs[RUN_KINDS[factor]] / RUN_CONFIGS[factor][0]
        inputs[factor] = {"run": str(plan.runs[RUN_KINDS[factor]].resolve()),
                          "config_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    return {"model": str(plan.model), "model_fingerprint": dataset.model.fingerprint, "data": str(plan.data),
            "data_manifest_sha256": hashlib.sha256((plan.data / "dataset.json").read_bytes()).hexdigest(),
            "segments": plan.segments, **({"bin_s": BIN_S} if plan.segments == "joint" else {}),
            "factors": {f: dataset.model.factor_specs[f] for f in factors}, "inputs": inputs,
            "folds": groups, "cells": [c.name for c in cells], "versions": library_versions()}


def _fold_path(out: Path, cell: Cell, fold: int) -> Path:
    return out / "cells" / cell.folder / "folds" / f"fold_{fold:02d}.json"


def _run_tasks(corpus: BlocksCorpus, groups: list[list[str]], pending: list[tuple[Cell, int]],
               start: dict[str, float], segments: str, executor: Executor, out: Path, progress: Progress) -> list:
    """Run the pending (cell, fold) tasks, writing each fold as it finishes; the failures."""
    from tqdm import tqdm

    tasks = [(corpus, cell.settings(), groups[k], start, segments) for cell, k in pending]  # one corpus: shipped once
    failures = []
    for index, result in tqdm(executor.run(_fold_task, tasks), total=len(tasks), desc="blocks folds", unit="fold"):
        cell, fold = pending[index]
        if isinstance(result, BaseException):
            failures.append(((cell, fold), result))
            progress(f"{cell.name} fold {fold} ({', '.join(groups[fold])}) FAILED: {result!r}")
            continue
        atomic_write(_fold_path(out, cell, fold), json.dumps([result_record(fold, r) for r in result]))
    return failures


def _fold_task(corpus: BlocksCorpus, settings: FusionSettings, test_names: Sequence[str],
               start: dict[str, float], segments: str = "known") -> list[FoldResult]:
    """One fold of one cell: its test videos by name, fitted on every other keyframed video."""
    tests = [v for v in corpus.videos if v.name in test_names]
    training = [v for v in corpus.videos if v.name not in test_names]
    run = run_joint_fold if segments == "joint" else run_known_fold
    return run(tests, training, settings, PhysicalActions(corpus.candidates),
               {t: w for t, w in start.items() if t in settings.terms})


def write_tables(out: Path, corpus: BlocksCorpus, cells: Sequence[Cell]) -> list[list[str]]:
    """Each cell's files, ``states.csv``, ``summary.csv`` and ``ablation.csv`` (module docstring)
    from the finished folds; the rows of ``summary.csv``."""
    actions = PhysicalActions(corpus.candidates)
    edits: dict[str, tuple[str, str, float]] = {}
    for cell in cells:
        table = _write_cell(out, cell, actions, ("segment", "keyframe_s"))
        edits[cell.name] = (table["assembly"]["Edit Score"], table["action"]["Edit Score"],
                            float(table["mean assembly edit"]))
    _write_states(out, corpus)
    summary = [SUMMARY_HEADER] + [[row, *edits[cell][:2]] for row, cell in RESULT_ROWS.items() if cell in edits]
    atomic_write(out / "summary.csv", csv_text(summary))
    atomic_write(out / "ablation.csv", csv_text(ablation_rows(edits)))
    atomic_write(out / "paper.csv", csv_text([["table", *SUMMARY_HEADER[:2], SUMMARY_HEADER[2]]]
                                             + [["results", name, *values] for name, values in PAPER_RESULTS.items()]
                                             + [["ablation", name, value, ""] for name, value in PAPER_ABLATION.items()]))
    return summary


def write_joint_tables(out: Path, corpus: BlocksCorpus, cells: Sequence[Cell]) -> list[list[str]]:
    """Each cell's files, ``states.csv`` and the joint ``summary.csv`` (module docstring); its rows."""
    actions = PhysicalActions(corpus.candidates)
    summary = [JOINT_HEADER]
    for cell in cells:
        table = _write_cell(out, cell, actions, ("bin", "time_s"))
        summary.append([cell.name, *(table["assembly"][c] for c in JOINT_COLUMNS.values()),
                        table["action"]["Edit Score"]])
    _write_states(out, corpus)
    atomic_write(out / "summary.csv", csv_text(summary))
    return summary


def ablation_rows(edits: dict[str, tuple[str, str, float]]) -> list[list[str]]:
    """The ablation table (module docstring) from each cell's (assembly edit, action edit, mean
    assembly edit): the paper's rows in its order, then the others, each compared with the
    cell without its last ingredient."""
    names = [n for n in PAPER_ABLATION if n in edits] + [n for n in edits if n not in PAPER_ABLATION]
    rows = [ABLATION_HEADER]
    for k, name in enumerate(names):
        before = names[k - 1] if name in PAPER_ABLATION and k > 0 else _without_last(name, edits)
        relative = "" if before is None else f"{100 * ((100 - edits[before][2]) / (100 - edits[name][2]) - 1):.1f}"
        rows.append([name, edits[name][0], relative, before or "", edits[name][1]])
    return rows


def _without_last(name: str, edits: dict) -> str | None:
    """The cell that lacks ``name``'s last ingredient (``SEQ``, else its last factor), if run."""
    parts = name.split(" + ")
    before = " + ".join(parts[:-1])
    return before if len(parts) > 1 and before in edits else None


def _write_cell(out: Path, cell: Cell, actions: PhysicalActions, unit: tuple[str, str]) -> dict:
    """One cell's ``summary.csv``, ``per_video.csv`` and ``predictions.csv`` from its finished
    folds; its summary table with the unrounded ``"mean assembly edit"``."""
    folder = out / "cells" / cell.folder
    records = load_fold_results(folder)
    table = summary_table(records)
    atomic_write(folder / "summary.csv", csv_text(
        [["name", *table["assembly"]]] + [[row, *table[row].values()] for row in ("assembly", "action")]))
    _write_cell_records(folder, records, actions, unit)
    return {**table, "mean assembly edit": np.mean([r["metrics"]["assembly"]["edit"] for r in records])}


def _write_states(out: Path, corpus: BlocksCorpus) -> None:
    atomic_write(out / "states.csv", csv_text([["state", "num_joints", "joints"]] + [
        [str(k), str(len(s.joints)), " ".join(str(j) for j in sorted(s.joints))] for k, s in enumerate(corpus.candidates)]))


def _write_cell_records(folder: Path, records: Sequence[dict], actions: PhysicalActions, unit: tuple[str, str]) -> None:
    """``per_video.csv`` and ``predictions.csv`` of one cell; ``unit``: what a row of the
    predictions is (``"segment"`` or ``"bin"``) and its time column."""
    row, time_column = unit
    lines = [["video", "fold", f"{row}s", "out_of_vocabulary", "vocabulary_size", "assembly_edit", "action_edit",
              "assembly_accuracy", "parameters"]]
    rows = [["video", row, time_column, "true_state", "predicted_state", "true_action", "predicted_action"]]
    for r in records:
        lines.append([r["video"], str(r["fold"]), str(len(r["truth"])), f"{r['out_of_vocabulary']:.4f}",
                      str(r["vocabulary_size"]), f"{r['metrics']['assembly']['edit']:.2f}",
                      f"{r['metrics']['action']['edit']:.2f}", f"{r['metrics']['assembly']['accuracy']:.2f}",
                      json.dumps({k: float(f"{v:.6g}") for k, v in r["parameters"].items()})])
        true_actions = actions.frame_labels(np.asarray(r["truth"]))
        predicted_actions = actions.frame_labels(np.asarray(r["predicted"]))
        for m, (t, p) in enumerate(zip(r["truth"], r["predicted"])):
            rows.append([r["video"], str(m), f"{r['times'][m]:.3f}", str(t), str(p), actions.describe(int(true_actions[m])),
                         actions.describe(int(predicted_actions[m]))])
    atomic_write(folder / "per_video.csv", csv_text(lines))
    atomic_write(folder / "predictions.csv", csv_text(rows))

