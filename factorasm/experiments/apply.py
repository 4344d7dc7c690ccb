"""Applying a fitted pipeline to a dataset's videos, labelled or not, and writing what it decoded.

``apply_pipeline`` decodes each video (:func:`~factorasm.pipelines.pipeline.predict`) and
writes, under ``out``, the layout of :mod:`factorasm.experiments.predictions` (``states.csv``,
``actions.csv``, ``VIDEO/frames.csv``, ``VIDEO/labels.csv``), and, for the videos that have labels,
``metrics.csv``: one row per labelled video with the assembly and action accuracy, edit and
overlap scores and F1@10/25/50 (:func:`~factorasm.evaluation.actions.assembly_and_action_report`;
the true states outside the pipeline's vocabulary count as errors). Labels play no part in
decoding; they are compared with its result afterwards. A video without detections is skipped
(and said so); the others still decode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from factorasm.data.format.dataset import Dataset, Video
from factorasm.evaluation.actions import ActionVocabulary, assembly_and_action_report
from factorasm.pipelines.corpus import frame_states
from factorasm.files import atomic_write, csv_text
from factorasm.pipelines.pipeline import EmptyVideoError, Pipeline, PipelineError, predict
from factorasm.experiments.predictions import PredictedVideo, with_truth, write_predictions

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
        progress(f"decoded {number}/{len(chosen)}: {video.name} ({len(times)} frames)")
    for _, _, _, truth in decoded:  # one vocabulary for every table: the pipeline's, then true states it lacks
        if truth is not None:
            states, _ = with_truth(states, truth)
    results, metrics = [], {}
    for video, times, predicted, truth in decoded:
        true_index = None if truth is None else np.array([states.index(s) for s in truth], dtype=np.intp)
        results.append(PredictedVideo(video.name, times, predicted, true_index))
        if true_index is not None:
            metrics[video.name] = assembly_and_action_report(predicted, true_index, ActionVocabulary(states))
    write_predictions(out, states, results)
    if metrics:
        header = ["video"] + [f"{row} {key}" for row in ("assembly", "action") for key in METRIC_KEYS]
        rows = [[name] + [f"{m[row][key]:.2f}" for row in ("assembly", "action") for key in METRIC_KEYS]
                for name, m in metrics.items()]
        atomic_write(out / "metrics.csv", csv_text([header, *rows]))
    return metrics
