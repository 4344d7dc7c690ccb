"""``factorasm fit`` and ``factorasm decode`` as functions: fit a pipeline on a dataset and save
it, or fit one on every video of a dataset but one and decode that one.

:func:`fit_and_save` fits :func:`~factorasm.pipelines.pipeline.fit` on the labelled videos and
saves the pipeline to a fresh folder (or ``overwrite``: one that holds factorasm output).
:func:`decode_held_out` is one cross-validation fold made visible: fitted on the other videos
(labelled ones; a dataset of the synthetic twin by default), it decodes one video, labelled or
not, returns its segments (and, where labelled, its metrics), and with ``out`` writes the layout
of :mod:`factorasm.experiments.predictions` (the layout ``apply`` writes too).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm import twins
from factorasm.assembly import StateVocabulary
from factorasm.assembly.modelfile import resolve_model_path
from factorasm.data.format.dataset import load_dataset
from factorasm.evaluation.actions import ActionVocabulary, assembly_and_action_report
from factorasm.executors import Executor
from factorasm.experiments.apply import metric_lines, select_videos
from factorasm.experiments.crossval import chosen_factor
from factorasm.experiments.predictions import PredictedVideo, state_name, with_truth, write_predictions
from factorasm.experiments.run_folders import claim_folder
from factorasm.text import counted
from factorasm.pipelines.corpus import frame_states
from factorasm.pipelines.pipeline import Pipeline, fit, predict, save
from factorasm.pipelines.protocol import FoldSettings
from factorasm.segmental.segments import labels_to_segments

Progress = Callable[[str], None]


def fit_and_save(model: str | Path, data: str | Path, out: str | Path, factor: str | None = None,
                 settings: FoldSettings | None = None, executor: Executor | None = None, overwrite: bool = False,
                 progress: Progress = lambda message: None) -> Pipeline:
    """Fit ``factor`` of the model file ``model`` (default its first) on the labelled videos of
    the dataset ``data`` and save the pipeline to ``out`` (claimed before fitting: fresh, or
    ``overwrite``); videos are prepared on ``executor``. Returns the pipeline."""
    model = resolve_model_path(model)
    factor = chosen_factor(model, factor)
    dataset = load_dataset(data, model=model)
    claim_folder(out, overwrite, absent=True, inputs=[data], replace_later=True)  # replaced once the fit is saved
    pipeline = fit(dataset, model.read_text(), factor, settings, executor, progress)
    save(pipeline, out, overwrite=overwrite)
    return pipeline


def fit_summary(pipeline: Pipeline, out: str | Path) -> str:
    """One line: what was fitted on how many videos, its parameter values and weight."""
    crf = pipeline.fold.crf
    weights = "framewise argmax" if crf is None else f"w_obs {crf.w_obs:g}"
    values = ", ".join(f"{k} {v:.4g}" for k, v in pipeline.fold.values.items()) or "no fitted parameters"
    return (f"fitted {pipeline.factor.name} on {counted(len(pipeline.trained_on), 'video')}: "
            f"{counted(len(pipeline.states), 'state')}, {values}, {weights}; wrote {out}")


@dataclass(frozen=True)
class HeldOutDecode:
    """One video decoded by a pipeline fitted on the others: its frame ``times`` (T,) and
    ``predicted`` states (T,, indices into ``states``: the pipeline's, then any true state it
    lacks), ``metrics`` (assembly and action rows; ``None`` for an unlabelled video) and the
    folder it was written to (``None``: not written)."""

    video: str
    pipeline: Pipeline
    states: StateVocabulary
    times: NDArray[np.float64]
    predicted: NDArray[np.intp]
    metrics: dict[str, dict[str, float]] | None
    out: Path | None

    def lines(self) -> list[str]:
        """What ``factorasm decode`` prints: the fit, each predicted segment (its times, state
        and the action into it), the metrics."""
        pipeline = self.pipeline
        lines = [f"{self.video}: {pipeline.factor.name}, fitted on the "
                 f"{counted(len(pipeline.trained_on), 'other labelled video')} "
                 f"({counted(len(pipeline.states), 'state')})"]
        previous = None
        for state, first, last in labels_to_segments(self.predicted):
            step = "" if previous is None else f"  <- {pipeline.states[state] - pipeline.states[previous]!r}"
            lines.append(f"  [{self.times[first]:7.1f}, {self.times[last]:7.1f}] s state {state:>3} "
                         f"({state_name(pipeline.states[state])}){step}")
            previous = state
        if self.metrics is None:
            lines.append(f"{self.video} has no labels.csv: no metrics")
        else:
            lines += metric_lines(self.metrics)
        if self.out is not None:
            lines.append(f"wrote {self.out}: states.csv, actions.csv, {self.video}/frames.csv and labels.csv")
        return lines


def decode_held_out(model: str | Path, video: str, data: str | Path | None = None, seed: int = 0,
                    cache: str | Path | None = None, factor: str | None = None, settings: FoldSettings | None = None,
                    executor: Executor | None = None, out: str | Path | None = None, overwrite: bool = False,
                    progress: Progress = lambda message: None) -> HeldOutDecode:
    """Fit ``factor`` of ``model`` on every video of ``data`` (default: the chair twin of
    ``seed``, cached in ``cache``) but ``video`` and decode ``video`` (module docstring); with
    ``out`` (fresh, or ``overwrite``), write what it decoded there."""
    model = resolve_model_path(model)
    factor = chosen_factor(model, factor)
    data = twins.cached_twin(seed, cache=cache, progress=progress) if data is None else data
    dataset = load_dataset(data, model=model)
    (chosen,) = select_videos(dataset, [video])
    if out is not None:
        out = claim_folder(out, overwrite, inputs=[data])
    others = dataclasses.replace(dataset, videos=[v for v in dataset.videos if v.name != video])
    pipeline = fit(others, model.read_text(), factor, settings, executor, progress)
    times, predicted = predict(pipeline, dataset, chosen)
    states, truth, labelled, metrics = pipeline.states, None, None, None
    if chosen.labelled:
        labelled = frame_states(dataset, chosen, times)
        states, truth = with_truth(pipeline.states, labelled)
        metrics = assembly_and_action_report(predicted, truth, ActionVocabulary(states))
    if out is not None:
        write_predictions(out, states, [PredictedVideo(video, times, predicted, truth, labelled)])
    return HeldOutDecode(video, pipeline, states, times, predicted, metrics, out)
