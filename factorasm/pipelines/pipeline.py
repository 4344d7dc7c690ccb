"""A fitted pipeline: fit once on labelled recordings, save it, and decode recordings nobody labelled.

A pipeline is what one cross-validation fold learns (:func:`~factorasm.pipelines.protocol.fit_fold`:
vocabulary, factor parameters, transitions, start/end priors, durations and weights), fitted on
every video of a dataset, together with the model it was fitted for. :func:`fit` makes one,
:func:`save` and :func:`load` keep it, :func:`predict` decodes a video with or without labels.
Fitting on all videos but one and predicting that one gives exactly its cross-validation fold's
predictions (tested).

On disk a pipeline is a folder of the shared format (:mod:`~factorasm.pipelines.files`)
of kind ``assembly``: ``pipeline.json`` holds the model file's text and its SHA-256, the
factor's model-file name and fitted parameter values, the fold settings, the states (one joint
list ``[part_a, contact_a, part_b, contact_b, twist_deg]`` per state, in the order predictions
index them), the videos it was fitted on, and the segmental model's weights; ``arrays.npz``
the segmental model's arrays.

Loading refuses another format, a newer format version, a model text whose hash does not match,
and (when predicting) a dataset whose model describes another assembly, each with a
:class:`PipelineError` naming the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tomllib
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState, StateVocabulary
from factorasm.assembly.joints import Joint
from factorasm.assembly.modelfile import model_from_dict
from factorasm.data.format.dataset import Dataset, Video
from factorasm.executors import Executor
from factorasm.files import library_versions
from factorasm.pipelines.files import (
    FORMAT_VERSION,
    PipelineError,
    crf_arrays,
    crf_from_arrays,
    read_arrays,
    read_document,
    write_folder,
)
from factorasm.pipelines.protocol import FittedFold, FoldSettings, fit_fold
from factorasm.factors.base import Factor, factors_from_model

Progress = Callable[[str], None]
__all__ = ["FORMAT_VERSION", "EmptyVideoError", "Pipeline", "PipelineError", "fit", "load", "predict", "save"]


class EmptyVideoError(PipelineError):
    """A video without a single marker detection: there is nothing to decode."""


@dataclass(frozen=True)
class Pipeline:
    """A fitted pipeline (module docstring). ``states`` are what predictions index (the fold's
    columns, in order); ``fold`` holds the factor's values and the segmental model over them."""

    model: AssemblyModel
    model_text: str
    factor: Factor
    states: StateVocabulary
    fold: FittedFold
    settings: FoldSettings
    trained_on: tuple[str, ...]
    versions: dict[str, str]

    @property
    def model_sha256(self) -> str:
        return hashlib.sha256(self.model_text.encode()).hexdigest()

    def with_open_end(self) -> Pipeline:
        """The same pipeline letting a recording stop in any state (no end prior): for
        recordings that may stop mid-assembly when it was fitted with counted end states."""
        if self.fold.crf is None:
            return self
        crf = dataclasses.replace(self.fold.crf, end=np.zeros(len(self.states)))
        return dataclasses.replace(self, fold=dataclasses.replace(self.fold, crf=crf),
                                   settings=dataclasses.replace(self.settings, end_states="any"))


def fit(dataset: Dataset, model_text: str, factor_name: str, settings: FoldSettings | None = None,
        executor: Executor | None = None, progress: Progress = lambda message: None) -> Pipeline:
    """Fit on the labelled videos of ``dataset`` (those with a ``labels.csv``; the others are
    left out, and ``progress`` says so). ``model_text`` is the model file's content (its
    ``[factors.NAME]`` tables define the factor ``factor_name``); it must describe the
    dataset's assembly. ``settings`` default to :class:`FoldSettings`' defaults. Videos are
    prepared on ``executor`` (default: this process)."""
    settings = settings or FoldSettings()
    from factorasm.pipelines.corpus import candidate_states, single_step_moves
    from factorasm.experiments.crossval import prepare_videos

    model = _model_from_text(model_text, "the model file")
    if model.fingerprint != dataset.model.fingerprint:
        raise PipelineError(f"the model file describes another assembly than the dataset's model {dataset.model_path}")
    labelled = [v for v in dataset.videos if v.labelled]
    if not labelled:
        raise PipelineError(f"{dataset.root} has no labelled video to fit on (no video folder has a labels.csv)")
    if len(labelled) < len(dataset.videos):
        progress(f"left out {len(dataset.videos) - len(labelled)} unlabelled videos: "
                 + ", ".join(v.name for v in dataset.videos if not v.labelled))
    dataset = dataclasses.replace(dataset, videos=labelled)
    factor = _factor(model, factor_name, "the model file")
    candidates = candidate_states(dataset, settings.vocabulary)
    progress(f"fitting {factor.name} on {len(dataset.videos)} videos over {len(candidates)} candidate states")
    videos = prepare_videos(dataset, factor, candidates, executor or Executor(), progress)
    allowed = single_step_moves(candidates) if settings.vocabulary == "open" else None
    fold = fit_fold(videos, factor, len(candidates), settings, allowed)
    if fold.crf is not None and len(settings.w_obs_grid) > 1 and fold.crf.w_obs in (min(settings.w_obs_grid),
                                                                                   max(settings.w_obs_grid)):
        message = (f"the fitted w_obs {fold.crf.w_obs:g} is at the edge of its grid "
                   f"({min(settings.w_obs_grid):g} to {max(settings.w_obs_grid):g}): the best value may lie beyond it; "
                   f"widen the grid (--w-obs-grid)")
        warnings.warn(message, stacklevel=2)
        progress(f"warning: {message}")
    states = StateVocabulary(model, (candidates[int(c)] for c in fold.columns))
    positions = np.arange(len(states), dtype=np.intp)
    return Pipeline(model, model_text, factor, states, dataclasses.replace(fold, columns=positions), settings,
                    tuple(v.name for v in dataset.videos), {**library_versions(), "format_version": str(FORMAT_VERSION)})


def predict(pipeline: Pipeline, dataset: Dataset, video: Video) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Decode one video of ``dataset``: its frame times (T,) and the predicted state of each
    frame (T,), indices into ``pipeline.states``. Labels are not read."""
    if dataset.model.fingerprint != pipeline.model.fingerprint:
        raise PipelineError(f"{dataset.root}: the dataset's model {dataset.model_path} describes another assembly "
                            f"than the pipeline's model {pipeline.model.name!r}")
    times, observations = dataset.part_observations(video)
    if not len(times):
        raise EmptyVideoError(f"{video.folder}: no marker detections to decode")
    terms = pipeline.factor.linear_terms(observations, list(pipeline.states))
    return times, pipeline.fold.decode(terms)


# ----------------------------------------------------------------------------------- on disk
def save(pipeline: Pipeline, path: str | Path, overwrite: bool = False) -> Path:
    """Write ``pipeline`` to the folder ``path`` (module docstring), atomically. An existing
    folder is refused unless ``overwrite``."""
    crf = pipeline.fold.crf
    fields, arrays = crf_arrays(crf) if crf is not None else (None, {})
    document = {
        "versions": pipeline.versions,
        "model_sha256": pipeline.model_sha256, "model_text": pipeline.model_text, "model_name": pipeline.model.name,
        "factor": pipeline.factor.name, "factor_values": pipeline.fold.values,
        "outlier_nats": repr(float(pipeline.fold.outlier_nats)),
        "settings": {**dataclasses.asdict(pipeline.settings), "outlier_nats": repr(float(pipeline.settings.outlier_nats))},
        "states": [[list(_joint_row(j)) for j in state] for state in pipeline.states],
        "trained_on": list(pipeline.trained_on),
        "segmental": fields,
    }
    return write_folder(path, "assembly", document, arrays, overwrite)


def load(path: str | Path) -> Pipeline:
    """Read a pipeline written by :func:`save` (module docstring for what it refuses). The
    factor must be registered (a custom factor's plugin imported) before loading."""
    document_path = Path(path) / "pipeline.json"
    document = read_document(path, "assembly")
    try:
        text = document["model_text"]
        if hashlib.sha256(text.encode()).hexdigest() != document["model_sha256"]:
            raise PipelineError(f"{document_path}: the stored model text does not match its model_sha256 (edited?)")
        model = _model_from_text(text, str(document_path))
        factor = _factor(model, document["factor"], str(document_path))
        states = StateVocabulary(model, (AssemblyState.from_joints(model, (Joint(*row) for row in joints))
                                         for joints in document["states"]))
        raw = document["settings"]
        settings = FoldSettings(**{**raw, "w_obs_grid": tuple(raw["w_obs_grid"]), "outlier_nats": float(raw["outlier_nats"])})
        crf = None
        if document["segmental"] is not None:
            arrays, arrays_path = read_arrays(path)
            crf = crf_from_arrays(arrays, document["segmental"], len(states), arrays_path)
        fold = FittedFold(np.arange(len(states), dtype=np.intp), {k: float(v) for k, v in document["factor_values"].items()},
                          crf, float(document["outlier_nats"]))
        return Pipeline(model, text, factor, states, fold, settings, tuple(document["trained_on"]),
                        dict(document["versions"]))
    except KeyError as error:
        raise PipelineError(f"{document_path}: missing field {error.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as error:  # a field of the wrong type or shape
        raise PipelineError(f"{document_path}: unreadable pipeline ({type(error).__name__}: {error})") from None


def _model_from_text(text: str, where: str) -> AssemblyModel:
    try:
        return model_from_dict(tomllib.loads(text), where)
    except tomllib.TOMLDecodeError as error:
        raise PipelineError(f"{where}: the model text is not TOML ({error})") from None


def _factor(model: AssemblyModel, name: str, where: str) -> Factor:
    factors = factors_from_model(model)
    if name not in factors:
        raise PipelineError(f"{where}: the model declares no factor {name!r}; it declares: {', '.join(factors) or 'none'}")
    return factors[name]


def _joint_row(joint: Joint) -> tuple[str, str, str, str, int]:
    return joint.part_a, joint.contact_a, joint.part_b, joint.contact_b, joint.twist_deg
