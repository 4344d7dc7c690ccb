"""Framewise action-classifier outputs in the IKEA ASM export format, as (T, C) log-scores.

The IKEA ASM benchmark (Ben-Shabat et al., "The IKEA ASM Dataset: Understanding People
Assembling Furniture through Actions, Objects and Pose", WACV 2021) publishes per-video segment
tables of its classifiers' outputs (as exported by the IKEA_ASM_UncertainEventLogs project).
A folder holds:

- ``gt_segments.csv.gz``: the ground truth, one row per labelled run of frames: ``case_name``
  (the video), ``start_timestamp`` and ``end_timestamp`` (inclusive frame indices),
  ``gt_label`` (integer) and ``gt_label_name``; every frame of a video covered once;
- ``CLASSIFIER.segments_pred.csv.gz`` per classifier: one row per run of frames with the same
  top-1 prediction (``pred_label``, ``pred_label_name``) and ``avg_probs_json``, the
  classifier's class distribution averaged over the run, a JSON object over all labels in
  label-index order.

:func:`read_ikea_asm` gives, per video, the framewise log-scores ``log p(c | frame)`` (the run's
distribution at each of its frames; ``-inf`` where a class has probability 0) and the true
labels. Every problem is a :class:`~factorasm.errors.DatasetFormatError` naming the file, the
line and the field: frames not covered exactly once from 0, labels whose names and indices
disagree, distributions that are not distributions, videos that differ between the files.
"""

from __future__ import annotations

import csv
import gzip
import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.data.readers.scores import ScoredDataset, ScoredVideo
from factorasm.errors import DatasetFormatError

GROUND_TRUTH = "gt_segments.csv.gz"
PREDICTIONS_SUFFIX = ".segments_pred.csv.gz"
BACKGROUND = "NA"
PROBABILITY_SUM_TOLERANCE = 1e-3


def ikea_asm_classifiers(folder: str | Path) -> list[str]:
    """The classifiers whose outputs ``folder`` holds (file names before ``.segments_pred.csv.gz``)."""
    return sorted(p.name[: -len(PREDICTIONS_SUFFIX)] for p in Path(folder).glob(f"*{PREDICTIONS_SUFFIX}"))


def read_ikea_asm(folder: str | Path, classifier: str) -> ScoredDataset:
    """Read one classifier's outputs and the ground truth from ``folder`` (module docstring)."""
    folder = Path(folder)
    available = ikea_asm_classifiers(folder)
    if classifier not in available:
        raise DatasetFormatError(folder / f"{classifier}{PREDICTIONS_SUFFIX}", 0, "(file)",
                                 f"no such file; classifiers here: {', '.join(available) or 'none'}")
    predictions_path = folder / f"{classifier}{PREDICTIONS_SUFFIX}"
    labels: list[str] | None = None
    runs: dict[str, list[tuple[int, int, int, NDArray[np.float64]]]] = {}
    for line, row in _rows(predictions_path, ("case_name", "start_timestamp", "end_timestamp", "pred_label",
                                              "pred_label_name", "avg_probs_json")):
        names, probabilities = _distribution(predictions_path, line, row["avg_probs_json"])
        if labels is None:
            labels = names
        elif names != labels:
            raise DatasetFormatError(predictions_path, line, "avg_probs_json",
                                     "its labels differ from the first row's (names or order)")
        _check_label(predictions_path, line, row, "pred_label", labels)
        start, end = _frames(predictions_path, line, row)
        with np.errstate(divide="ignore"):
            runs.setdefault(row["case_name"], []).append((line, start, end, np.log(probabilities)))
    if labels is None:
        raise DatasetFormatError(predictions_path, 0, "(file)", "has no rows")
    truth_path = folder / GROUND_TRUTH
    truths: dict[str, list[tuple[int, int, int, int]]] = {}
    for line, row in _rows(truth_path, ("case_name", "start_timestamp", "end_timestamp", "gt_label", "gt_label_name")):
        label = _check_label(truth_path, line, row, "gt_label", labels)
        start, end = _frames(truth_path, line, row)
        truths.setdefault(row["case_name"], []).append((line, start, end, label))
    if set(truths) != set(runs):
        only = min(set(truths) ^ set(runs))
        where = truth_path if only in truths else predictions_path
        raise DatasetFormatError(where, 0, "case_name", f"video {only!r} is in this file only")
    videos = []
    for name, video_runs in runs.items():
        length = _covered(predictions_path, name, [(line, start, end) for line, start, end, _ in video_runs])
        true_length = _covered(truth_path, name, [(line, start, end) for line, start, end, _ in truths[name]])
        if true_length != length:
            raise DatasetFormatError(truth_path, truths[name][-1][0], "end_timestamp",
                                     f"video {name!r} has {true_length} labelled frames but {length} scored frames")
        scores = np.empty((length, len(labels)))
        for _, start, end, log_probabilities in video_runs:
            scores[start:end + 1] = log_probabilities
        truth = np.empty(length, dtype=np.intp)
        for _, start, end, label in truths[name]:
            truth[start:end + 1] = label
        videos.append(ScoredVideo(name, scores, truth))
    background = labels.index(BACKGROUND) if BACKGROUND in labels else None
    return ScoredDataset(classifier, tuple(labels), background, tuple(videos), predictions_path)


def _rows(path: Path, required: tuple[str, ...]) -> Iterator[tuple[int, dict[str, str]]]:
    """``(line, row)`` of a gzipped CSV file with the ``required`` columns."""
    if not path.is_file():
        raise DatasetFormatError(path, 0, "(file)", "no such file")
    with gzip.open(path, "rt", newline="") as handle:
        reader = csv.DictReader(handle)
        try:
            missing = [c for c in required if c not in (reader.fieldnames or [])]
            if missing:
                raise DatasetFormatError(path, 1, missing[0], f"missing column; the file needs {', '.join(required)}")
            for row in reader:
                extra, missing = row.pop(None, []), [k for k, v in row.items() if v is None]
                if extra or missing:
                    count = len(reader.fieldnames) + len(extra) - len(missing)
                    raise DatasetFormatError(path, reader.line_num, "(row)",
                                             f"{count} fields, but the header has {len(reader.fieldnames)}")
                yield reader.line_num, row
        except (OSError, EOFError, csv.Error) as error:
            raise DatasetFormatError(path, reader.line_num, "(file)", f"not a readable gzipped CSV file ({error})") from None


def _distribution(path: Path, line: int, text: str) -> tuple[list[str], NDArray[np.float64]]:
    try:
        table = json.loads(text)
    except json.JSONDecodeError as error:
        raise DatasetFormatError(path, line, "avg_probs_json", f"not JSON ({error.msg})") from None
    if not isinstance(table, dict) or not table:
        raise DatasetFormatError(path, line, "avg_probs_json", "must be a JSON object of label: probability")
    values = list(table.values())
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in values):
        raise DatasetFormatError(path, line, "avg_probs_json", "probabilities must be finite numbers >= 0")
    probabilities = np.array(values, dtype=np.float64)
    if abs(probabilities.sum() - 1.0) > PROBABILITY_SUM_TOLERANCE:
        raise DatasetFormatError(path, line, "avg_probs_json", f"probabilities sum to {probabilities.sum():.6f}, not 1")
    return list(table), probabilities


def _check_label(path: Path, line: int, row: dict[str, str], field: str, labels: list[str]) -> int:
    try:
        index = int(row[field])
    except ValueError:
        raise DatasetFormatError(path, line, field, f"not an integer: {row[field]!r}") from None
    if not 0 <= index < len(labels):
        raise DatasetFormatError(path, line, field, f"label {index} outside 0..{len(labels) - 1}")
    if row[f"{field}_name"] != labels[index]:
        raise DatasetFormatError(path, line, f"{field}_name", f"{row[f'{field}_name']!r}, but label {index} is "
                                                              f"{labels[index]!r} in the classifier's distributions")
    return index


def _frames(path: Path, line: int, row: dict[str, str]) -> tuple[int, int]:
    try:
        start, end = int(row["start_timestamp"]), int(row["end_timestamp"])
    except ValueError:
        raise DatasetFormatError(path, line, "start_timestamp", "frame indices must be integers") from None
    if start < 0 or end < start:
        raise DatasetFormatError(path, line, "end_timestamp", f"frames {start}..{end} are not a run of frames >= 0")
    return start, end


def _covered(path: Path, video: str, runs: list[tuple[int, int, int]]) -> int:
    """The number of frames ``runs`` cover, each exactly once from frame 0 (else an error)."""
    expected = 0
    for line, start, end in sorted(runs, key=lambda run: run[1]):
        if start != expected:
            problem = "overlaps the run before" if start < expected else f"leaves frames {expected}..{start - 1} uncovered"
            raise DatasetFormatError(path, line, "start_timestamp", f"video {video!r}: frame {start} {problem}")
        expected = end + 1
    return expected
