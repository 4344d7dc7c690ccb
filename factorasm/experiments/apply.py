"""Applying a fitted pipeline to a dataset's videos, labelled or not, and writing what it decoded.

``apply_pipeline`` decodes each video (:func:`~factorasm.pipelines.pipeline.predict`) and
writes, under ``out``, the layout of :mod:`factorasm.experiments.predictions` (``states.csv``,
``actions.csv``, ``VIDEO/frames.csv``, ``VIDEO/labels.csv``), and, for the videos that have labels,
``metrics.csv``: one row per labelled video with the assembly and action accuracy, edit and
overlap scores and F1@10/25/50 (:func:`~factorasm.evaluation.actions.assembly_and_action_report`;
the true states outside the pipeline's vocabulary count as errors). Labels play no part in
decoding; they are compared with its result afterwards. A video without detections is skipped
(and said so); the others still decode.

:func:`apply_saved_pipeline` is ``factorasm apply``: it loads a pipeline folder, claims the
output folder (:func:`~factorasm.experiments.run_folders.claim_folder`; by default
``runs/apply/PIPELINE-DATA``, named after both folders) and applies it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from factorasm.data.format.dataset import Dataset, Video, load_dataset
from factorasm.evaluation.actions import ActionVocabulary, assembly_and_action_report
from factorasm.pipelines.corpus import frame_states
from factorasm.files import atomic_write, csv_text
from factorasm.pipelines.pipeline import EmptyVideoError, Pipeline, PipelineError, load, predict
from factorasm.experiments.predictions import PredictedVideo, with_truth, write_predictions
from factorasm.experiments.run_folders import DEFAULT_RUNS, claim_folder
from factorasm.text import counted

Progress = Callable[[str], None]
METRIC_KEYS = ("accuracy", "edit", "overlap", "f1@10", "f1@25", "f1@50")


def select_videos(dataset: Dataset, names: Sequence[str] | None) -> list[Video]:
    """The videos called ``names`` (default: all), or a :class:`PipelineError` naming the choices."""
    if not names:
        return list(dataset.videos)
    known = {v.name: v for v in dataset.videos}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise PipelineError(f"no video {unknown[0]!r} in {dataset.root}; videos: {', '.join(known)}")
    return [known[n] for n in names]


def apply_pipeline(pipeline: Pipeline, dataset: Dataset, out: str | Path, videos: Sequence[str] | None = None,
                   progress: Progress = lambda message: None) -> dict[str, dict[str, dict[str, float]]]:
    """Decode ``videos`` of ``dataset`` (default: all) and write them under ``out`` (module
    docstring); returns the metrics of the labelled ones, ``{video: {"assembly": ..., "action": ...}}``."""
    out = Path(out)
    chosen = select_videos(dataset, videos)
    states = pipeline.states
    decoded: list[tuple[Video, np.ndarray, np.ndarray, list | None]] = []
    for number, video in enumerate(chosen, start=1):
        try:
            times, predicted = predict(pipeline, dataset, video)
        except EmptyVideoError as error:  # the others still decode
            progress(f"skipped {video.name}: {error}")
            continue
        decoded.append((video, times, predicted, frame_states(dataset, video, times) if video.labelled else None))
        progress(f"decoded {number}/{len(chosen)}: {video.name} ({counted(len(times), 'frame')})")
    for _, _, _, truth in decoded:  # one vocabulary for every table: the pipeline's, then true states it lacks
        if truth is not None:
            states, _ = with_truth(states, truth)
    results, metrics = [], {}
    for video, times, predicted, truth in decoded:
        true_index = None if truth is None else np.array([states.index(s) for s in truth], dtype=np.intp)
        results.append(PredictedVideo(video.name, times, predicted, true_index, truth))
        if true_index is not None:
            metrics[video.name] = assembly_and_action_report(predicted, true_index, ActionVocabulary(states))
    write_predictions(out, states, results)
    if metrics:
        header = ["video"] + [f"{row} {key}" for row in ("assembly", "action") for key in METRIC_KEYS]
        rows = [[name] + [f"{m[row][key]:.2f}" for row in ("assembly", "action") for key in METRIC_KEYS]
                for name, m in metrics.items()]
        atomic_write(out / "metrics.csv", csv_text([header, *rows]))
    return metrics


def metric_lines(metrics: Mapping[str, Mapping[str, float]]) -> list[str]:
    """One line per row of :func:`~factorasm.evaluation.actions.assembly_and_action_report`
    (``assembly``, ``action``): accuracy, edit, overlap and F1@50."""
    return [f"{row}: accuracy {values['accuracy']:.1f}, edit {values['edit']:.1f}, overlap {values['overlap']:.1f}, "
            f"F1@50 {values['f1@50']:.1f}" for row, values in metrics.items()]


def default_apply_out(pipeline: str | Path, data: str | Path) -> Path:
    """``runs/apply/PIPELINE-DATA``: the pipeline folder's and the dataset folder's names, so
    another dataset (or pipeline) never collides."""
    return DEFAULT_RUNS / "apply" / f"{Path(pipeline).resolve().name}-{Path(data).resolve().name}"


@dataclass(frozen=True)
class AppliedPipeline:
    """What :func:`apply_saved_pipeline` did: the output folder, the metrics of each labelled
    video decoded (:func:`apply_pipeline`), and how many videos it was asked to decode."""

    out: Path
    metrics: dict[str, dict[str, dict[str, float]]]
    videos: int

    def lines(self) -> list[str]:
        """What ``factorasm apply`` prints: each labelled video's metrics, then where it wrote."""
        lines = []
        for video, rows in self.metrics.items():
            lines += [f"{video}:", *metric_lines(rows)]
        lines.append(f"wrote {self.out} ({len(self.metrics)} labelled of {counted(self.videos, 'video')} scored)")
        return lines


def apply_saved_pipeline(pipeline: str | Path, data: str | Path, out: str | Path | None = None,
                         videos: Sequence[str] | None = None, open_end: bool = False, overwrite: bool = False,
                         progress: Progress = lambda message: None) -> AppliedPipeline:
    """Load the pipeline folder ``pipeline`` (``open_end``: let recordings stop in any state,
    :meth:`~factorasm.pipelines.pipeline.Pipeline.with_open_end`), decode ``videos`` of the dataset
    ``data`` (default: all) into ``out`` (default :func:`default_apply_out`; fresh, or ``overwrite``).
    The dataset's model (its manifest's) must describe the pipeline's assembly."""
    fitted = load(pipeline)
    if open_end:
        fitted = fitted.with_open_end()
    dataset = load_dataset(data, model=fitted.model)
    out = claim_folder(out if out is not None else default_apply_out(pipeline, data), overwrite,
                       inputs=[data, pipeline])
    metrics = apply_pipeline(fitted, dataset, out, videos, progress)
    return AppliedPipeline(out, metrics, len(videos or dataset.videos))
