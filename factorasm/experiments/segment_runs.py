"""``factorasm segment`` as functions: read framewise class scores, then cross-validate the
segmenter beside its baselines, fit and save one, or decode with a saved one.

:func:`read_scored_dataset` reads either layout (an IKEA ASM export, or the documented scores
layout of :mod:`factorasm.data.readers.scores`). :func:`segment_crossval` runs
:func:`~factorasm.experiments.segmentation.cross_validate` into a claimed folder (fresh,
``overwrite`` or ``resume``; by default ``runs/segment/NAME``, :func:`run_name`),
:func:`fit_and_save_segmenter` fits on every labelled video and saves the segmenter,
:func:`apply_saved_segmenter` decodes every video with a saved one
(:func:`~factorasm.experiments.segmentation.apply_segmenter`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from factorasm.data.readers.ikea_asm import GROUND_TRUTH, ikea_asm_classifiers, read_ikea_asm
from factorasm.data.readers.scores import ScoredDataset, read_scores
from factorasm.errors import FactorasmError
from factorasm.evaluation.report import text_table
from factorasm.executors import Executor
from factorasm.experiments.run_folders import DEFAULT_RUNS, claim_folder
from factorasm.experiments.segmentation import (
    DEFAULT_METHODS,
    THRESHOLDS,
    apply_segmenter,
    check_methods,
    cross_validate,
)
from factorasm.text import counted
from factorasm.pipelines.segmenter import Segmenter, SegmenterSettings, fit_segmenter, load_segmenter, save_segmenter
from factorasm.pipelines.selection import SettingsGrid

Progress = Callable[[str], None]
LAYOUTS = ("scores", "ikea-asm")


def read_scored_dataset(data: str | Path, layout: str | None = None, classifier: str | None = None,
                        scores: str | None = None, background: str | None = None) -> ScoredDataset:
    """The class scores in the folder ``data``: ``layout`` ``"ikea-asm"`` (default where
    ``gt_segments.csv.gz`` exists; ``classifier`` picks whose outputs) or ``"scores"``
    (``scores``: ``"log"`` or ``"probabilities"``, what the score files hold); ``background``
    the class left out of edit and F1 (default: ``NA`` for IKEA ASM, none otherwise)."""
    data = Path(data)
    layout = layout or ("ikea-asm" if (data / GROUND_TRUTH).is_file() else "scores")
    if layout not in LAYOUTS:
        raise FactorasmError(f"unknown score layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
    if layout == "ikea-asm":
        if classifier is None:
            raise FactorasmError(f"{data} is an IKEA ASM export: pass --classifier, one of "
                                 f"{', '.join(ikea_asm_classifiers(data)) or 'none (no *.segments_pred.csv.gz)'}")
        dataset = read_ikea_asm(data, classifier)
        return dataset.with_background(background) if background is not None else dataset
    if scores is None:
        raise FactorasmError("say what the score files hold: --scores log (log-probabilities or logits) or "
                             "--scores probabilities")
    return read_scores(data, scores, background)


def run_name(dataset: ScoredDataset) -> str:
    """The name of a run on ``dataset``: its folder's name, and the classifier's where the
    folder holds several (an IKEA ASM export)."""
    source = Path(dataset.source).resolve()
    name = source.name if source.is_dir() else source.parent.name
    return f"{name}-{dataset.classifier}" if dataset.classifier != Path(dataset.source).name else name


@dataclass(frozen=True)
class SegmentRun:
    """A run's output folder, its ``summary.csv`` rows (none without labelled videos), and what
    else it wrote besides ``predictions/`` (``per_video.csv``, ``plots/``, ...)."""

    out: Path
    rows: list[dict]
    wrote: tuple[str, ...]

    def lines(self) -> list[str]:
        """The summary table (per method: accuracy over frames, edit, pooled F1@k, the ECE of
        the marginals before and after the temperature), then where the results are."""
        header = ["method", "videos", "accuracy", "edit", *(f"F1@{k}" for k in THRESHOLDS), "ECE_raw", "ECE"]
        table = [header] + [[row["method"], str(row["videos"]), f"{row['accuracy']:.1f}", f"{row['edit']:.1f}",
                             *(f"{row[f'f1@{k}']:.1f}" for k in THRESHOLDS),
                             *(f"{row[k]:.1f}" if row[k] == row[k] else "-" for k in ("ece_raw", "ece"))]
                            for row in self.rows]
        shown = text_table(table).splitlines() if self.rows else ["no labelled video: no metrics"]
        return [*shown, f"results in {self.out} ({', '.join([*self.wrote, 'predictions/'])})"]


def segment_crossval(dataset: ScoredDataset, out: str | Path | None = None, settings: SegmenterSettings | None = None,
                     folds: str | int = "loo", methods: Sequence[str] = DEFAULT_METHODS,
                     executor: Executor | None = None, overwrite: bool = False, resume: bool = False,
                     plots: bool = True, progress: Progress = lambda message: None, fold_seed: int = 0,
                     marginals: bool = True, selection: SettingsGrid | None = None) -> SegmentRun:
    """Cross-validate ``methods`` on ``dataset`` into ``out`` (default ``runs/segment/NAME``,
    :func:`run_name`), claimed once the methods are checked; the folds (k of them drawn by
    ``fold_seed``; each choosing its settings from ``selection`` where given) run on
    ``executor`` (entered by the caller; default this process)."""
    methods = check_methods(methods)
    out = claim_folder(out if out is not None else DEFAULT_RUNS / "segment" / run_name(dataset), overwrite, resume,
                       inputs=[dataset.source])
    progress(f"{counted(len(dataset.videos), 'video')}, {counted(len(dataset.labels), 'class')}, background: "
             f"{'none' if dataset.background is None else dataset.labels[dataset.background]}")
    rows = cross_validate(dataset, out, settings, folds, methods, executor, resume, plots, progress, fold_seed, marginals,
                          selection)
    return SegmentRun(out, rows, ("summary.csv", "per_video.csv", *(("marginals/",) if marginals else ()),
                                  *(("plots/",) if plots else ())))


def fit_and_save_segmenter(dataset: ScoredDataset, save: str | Path, settings: SegmenterSettings | None = None,
                           overwrite: bool = False, progress: Progress = lambda message: None) -> Segmenter:
    """Fit a segmenter on every labelled video of ``dataset`` (the others are left out, and
    ``progress`` says so) and save it to the folder ``save`` (fresh, or ``overwrite``)."""
    labelled = [v for v in dataset.videos if v.labelled]
    if not labelled:
        raise FactorasmError(f"{dataset.source}: no video has labels (groundTruth/VIDEO.txt); nothing to fit on")
    claim_folder(save, overwrite, option="--save", absent=True, inputs=[dataset.source], replace_later=True)
    if len(labelled) < len(dataset.videos):
        progress(f"left out {counted(len(dataset.videos) - len(labelled), 'unlabelled video')}")
    segmenter = fit_segmenter(labelled, dataset.labels, dataset.background, settings, progress)
    segmenter = dataclasses.replace(segmenter, classifier=dataset.classifier, data=str(Path(dataset.source).resolve()))
    save_segmenter(segmenter, save, overwrite=overwrite)
    return segmenter


def apply_saved_segmenter(pipeline: str | Path, dataset: ScoredDataset, out: str | Path | None = None,
                          overwrite: bool = False, progress: Progress = lambda message: None) -> SegmentRun:
    """Decode every video of ``dataset``, labelled or not, with the segmenter saved in the
    folder ``pipeline``, into ``out`` (default ``runs/segment/PIPELINE-NAME``; fresh, or ``overwrite``)."""
    segmenter = load_segmenter(pipeline)
    default = DEFAULT_RUNS / "segment" / f"{Path(pipeline).resolve().name}-{run_name(dataset)}"
    out = claim_folder(out if out is not None else default, overwrite, inputs=[pipeline, dataset.source])
    rows = apply_segmenter(segmenter, dataset, out, progress)
    return SegmentRun(out, rows, ("apply.json", "marginals/", *(("summary.csv", "per_video.csv") if rows else ())))
