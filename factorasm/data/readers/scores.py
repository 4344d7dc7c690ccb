"""Framewise classifier scores and frame labels: the layout ``factorasm segment`` reads.

Any framewise classifier (I3D, C3D, a pose network, ...) gives, per video, one score per frame
and class. A folder in this layout holds (MS-TCN's ``mapping.txt`` and ``groundTruth/``
conventions, Abu Farha and Gall, CVPR 2019, so existing action-segmentation data drops in):

- ``mapping.txt``: one line ``INDEX NAME`` per class, indices ``0..C-1`` in order; column ``c``
  of every score file is class ``c``;
- ``scores/VIDEO.npy``: a (T, C) float array; or ``scores/VIDEO.csv``: a header row of the
  class names in mapping order, then one row of C numbers per frame. Scores are
  ``probabilities`` (in [0, 1], taken to logs; 0 becomes ``-inf``, impossible) or ``log``
  scores (any real or ``-inf``: log-probabilities or logits), as the caller states;
- ``groundTruth/VIDEO.txt`` (optional per video): one class name per line, one line per frame.
  A video without one is unlabelled: it can be decoded but not fitted on or scored.

:func:`read_scores` reads a folder; :func:`write_scores` writes one (from any
:class:`ScoredDataset`, e.g. the IKEA ASM adapter's). Every problem is a
:class:`~factorasm.errors.DatasetFormatError` naming the file, the line or row and the field:
NaN or +inf scores, probabilities outside [0, 1], class names that differ between the score
header, the mapping and the labels, and label files whose frames do not match the scores'.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.errors import DatasetFormatError

SCORE_KINDS = ("log", "probabilities")
MAPPING = "mapping.txt"
SCORES = "scores"
GROUND_TRUTH = "groundTruth"
PROBABILITY_TOLERANCE = 1e-6
"""Probabilities may exceed [0, 1] by this much (rounding in exported files); they are clipped."""


@dataclass(frozen=True)
class ScoredVideo:
    """One video: ``log_scores`` (T, C) framewise log-scores (``-inf`` impossible), ``truth``
    (T,) class indices or ``None`` for an unlabelled video."""

    name: str
    log_scores: NDArray[np.float64]
    truth: NDArray[np.intp] | None

    @property
    def labelled(self) -> bool:
        return self.truth is not None


@dataclass(frozen=True)
class ScoredDataset:
    """A classifier's outputs on every video of a folder: ``labels`` (C,) class names in
    column order, ``background`` the index of the background class (``None`` if there is
    none), ``videos`` in file order, ``source`` where they were read from."""

    classifier: str
    labels: tuple[str, ...]
    background: int | None
    videos: tuple[ScoredVideo, ...]
    source: Path

    def with_background(self, name: str | None) -> ScoredDataset:
        """The same dataset with class ``name`` as the background (``None``: no background)."""
        if name is not None and name not in self.labels:
            raise DatasetFormatError(self.source, 0, "background",
                                     f"no class {name!r}; the classes are: {', '.join(self.labels)}")
        index = None if name is None else self.labels.index(name)
        return ScoredDataset(self.classifier, self.labels, index, self.videos, self.source)


def read_scores(folder: str | Path, kind: str, background: str | None = None) -> ScoredDataset:
    """Read a folder in the layout of the module docstring; ``kind`` is ``"log"`` or
    ``"probabilities"``, ``background`` a class name (or ``None``)."""
    folder = Path(folder)
    if kind not in SCORE_KINDS:
        raise DatasetFormatError(folder, 0, "scores", f"unknown score kind {kind!r}; choose one of {', '.join(SCORE_KINDS)}")
    labels = _read_mapping(folder / MAPPING)
    score_files = sorted(p for p in (folder / SCORES).glob("*") if p.suffix.lower() in (".npy", ".csv") and p.is_file())
    if not score_files:
        raise DatasetFormatError(folder / SCORES, 0, "(folder)", "no VIDEO.npy or VIDEO.csv score files")
    names = [p.stem for p in score_files]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise DatasetFormatError(folder / SCORES, 0, "(folder)", f"video {repeated[0]!r} has both a .npy and a .csv file")
    videos = []
    for path in score_files:
        scores = _read_score_file(path, labels, kind)
        truth_path = folder / GROUND_TRUTH / f"{path.stem}.txt"
        truth = _read_frame_labels(truth_path, labels, len(scores), path) if truth_path.is_file() else None
        videos.append(ScoredVideo(path.stem, scores, truth))
    orphans = sorted({p.stem for p in (folder / GROUND_TRUTH).glob("*.txt")} - set(names))
    if orphans:
        raise DatasetFormatError(folder / GROUND_TRUTH / f"{orphans[0]}.txt", 0, "(file)",
                                 f"labels of a video without scores (no {SCORES}/{orphans[0]}.npy or .csv)")
    dataset = ScoredDataset(folder.name, labels, None, tuple(videos), folder)
    return dataset.with_background(background)


def write_scores(dataset: ScoredDataset, folder: str | Path) -> Path:
    """Write ``dataset`` in the layout of the module docstring: ``.npy`` log-scores (read them
    back with ``kind="log"``) and a ground-truth file per labelled video. Video names may hold
    ``/`` (IKEA ASM's ``Product/recording``): it becomes ``__`` in file names."""
    folder = Path(folder)
    (folder / SCORES).mkdir(parents=True, exist_ok=True)
    (folder / GROUND_TRUTH).mkdir(exist_ok=True)
    (folder / MAPPING).write_text("".join(f"{index} {name}\n" for index, name in enumerate(dataset.labels)))
    for video in dataset.videos:
        stem = video.name.replace("/", "__")
        np.save(folder / SCORES / f"{stem}.npy", video.log_scores)
        if video.truth is not None:
            (folder / GROUND_TRUTH / f"{stem}.txt").write_text("".join(f"{dataset.labels[c]}\n" for c in video.truth))
    return folder


def _read_mapping(path: Path) -> tuple[str, ...]:
    if not path.is_file():
        raise DatasetFormatError(path, 0, "(file)", "no such file: the class list, one 'INDEX NAME' line per class")
    labels: list[str] = []
    for line, text in enumerate(_text(path).splitlines(), start=1):
        if not text.strip():
            continue
        index, name = (text.split(maxsplit=1) + [""])[:2]
        if index != str(len(labels)) or not name.strip():
            raise DatasetFormatError(path, line, "INDEX NAME",
                                     f"expected '{len(labels)} NAME' (indices from 0 in order), got {text!r}")
        if name.strip() in labels:
            raise DatasetFormatError(path, line, "NAME", f"class {name.strip()!r} is listed twice")
        labels.append(name.strip())
    if not labels:
        raise DatasetFormatError(path, 0, "(file)", "lists no class")
    return tuple(labels)


def _read_score_file(path: Path, labels: tuple[str, ...], kind: str) -> NDArray[np.float64]:
    """(T, C) log-scores of one score file, checked row by row (rows counted from 1: frame 0
    is row 1 of an .npy file and line 2 of a .csv file, after its header)."""
    if path.suffix.lower() == ".npy":
        try:
            scores = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as error:
            raise DatasetFormatError(path, 0, "(file)", f"not a readable .npy array ({error})") from None
        first_line = 1
    else:
        scores, first_line = _read_score_csv(path, labels), 2
    if scores.ndim != 2 or scores.shape[1] != len(labels) or not len(scores):
        raise DatasetFormatError(path, 0, "(shape)", f"expected (T >= 1, C={len(labels)}) scores, one column per "
                                                     f"class of {MAPPING}; got shape {scores.shape}")
    if not np.issubdtype(scores.dtype, np.floating) and not np.issubdtype(scores.dtype, np.integer):
        raise DatasetFormatError(path, 0, "(dtype)", f"scores must be numbers, got dtype {scores.dtype}")
    scores = scores.astype(np.float64)
    problems = [(np.isnan(scores), "NaN"), (np.isposinf(scores), "+inf")]
    if kind == "probabilities":
        problems.append(((scores < -PROBABILITY_TOLERANCE) | (scores > 1 + PROBABILITY_TOLERANCE),
                         "outside [0, 1] (are these log-scores? pass --scores log)"))
    for bad, what in problems:
        if bad.any():
            row, column = np.argwhere(bad)[0]
            raise DatasetFormatError(path, int(row) + first_line, labels[column],
                                     f"frame {row}: score {scores[row, column]} is {what}")
    if kind == "log" and _holds_probabilities(scores):
        raise DatasetFormatError(path, first_line, "(every row)", "every row lies in [0, 1] and sums to 1: these are "
                                 "probabilities, not log-scores; pass --scores probabilities")
    if kind == "probabilities":
        with np.errstate(divide="ignore"):
            scores = np.log(np.clip(scores, 0.0, 1.0))
    return scores


def _holds_probabilities(scores: NDArray[np.float64]) -> bool:
    """Whether every row of a (T, C) array lies in [0, 1] and sums to 1 (to 1e-6): probabilities.
    Log-scores cannot (every entry would be 0) and logits hardly ever do."""
    inside = (scores >= -PROBABILITY_TOLERANCE) & (scores <= 1 + PROBABILITY_TOLERANCE)
    return bool(inside.all() and np.allclose(scores.sum(axis=1), 1.0, atol=1e-6))


def _read_score_csv(path: Path, labels: tuple[str, ...]) -> NDArray[np.float64]:
    with path.open(newline="", encoding="utf-8-sig") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise DatasetFormatError(path, 1, "(header)", "empty file; expected a header of the class names")
        if [h.strip() for h in header] != list(labels):
            differing = next((k for k, (h, name) in enumerate(zip(header, labels)) if h.strip() != name),
                             min(len(header), len(labels)))
            found = header[differing].strip() if differing < len(header) else "(nothing)"
            expected = labels[differing] if differing < len(labels) else "(nothing)"
            raise DatasetFormatError(path, 1, "(header)", f"column {differing} is {found!r} but class {differing} of "
                                                          f"{MAPPING} is {expected!r}: the class names must match "
                                                          f"the mapping, in its order")
        rows = []
        blank_line = 0
        for row in reader:
            if not any(value.strip() for value in row):
                blank_line = blank_line or reader.line_num
                continue
            if blank_line:
                raise DatasetFormatError(path, blank_line, "(row)", "a blank line between frames")
            if len(row) != len(labels):
                raise DatasetFormatError(path, reader.line_num, "(row)", f"{len(row)} values, expected {len(labels)}")
            try:
                rows.append([float(value) for value in row])
            except ValueError:
                column = next(k for k, value in enumerate(row) if not _is_number(value))
                raise DatasetFormatError(path, reader.line_num, labels[column],
                                         f"not a number: {row[column]!r}") from None
    return np.array(rows, dtype=np.float64).reshape(len(rows), len(labels))


def _text(path: Path) -> str:
    """The UTF-8 text of ``path`` (a byte-order mark dropped)."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise DatasetFormatError(path, 0, "(file)", f"not UTF-8 text ({error.reason} at byte {error.start})") from None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_frame_labels(path: Path, labels: tuple[str, ...], num_frames: int, scores_path: Path) -> NDArray[np.intp]:
    index = {name: k for k, name in enumerate(labels)}
    lines = [text.strip() for text in _text(path).splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    truth = np.empty(len(lines), dtype=np.intp)
    for line, name in enumerate(lines, start=1):
        if name not in index:
            raise DatasetFormatError(path, line, "label", f"unknown class {name!r}; the classes of {MAPPING} are: "
                                                          f"{', '.join(labels)}")
        truth[line - 1] = index[name]
    if len(truth) != num_frames:
        raise DatasetFormatError(path, min(len(truth), num_frames + 1), "(frames)", f"{len(truth)} labelled frames, but {scores_path.name} "
                                                               f"scores {num_frames} frames: the labels must cover "
                                                               f"exactly the scored frames")
    return truth
