"""A fitted pipeline: fit once on labelled recordings, save it, and decode recordings nobody labelled.

A pipeline is what one cross-validation fold learns (:func:`~factorasm.pipelines.protocol.fit_fold`:
vocabulary, factor parameters, transitions, start/end priors, durations and weights), fitted on
every video of a dataset, together with the model it was fitted for. It has the estimators'
shape (:mod:`factorasm.pipelines`): :func:`fit` returns a frozen :class:`Pipeline`, whose
:meth:`~Pipeline.predict` decodes a video with or without labels and :meth:`~Pipeline.save`
writes it; :func:`load` (or :func:`factorasm.pipelines.load`, for any kind) reads it back.
:func:`predict` and :func:`save` are the same as functions. Fitting on all videos but one and
predicting that one gives exactly its cross-validation fold's predictions (tested).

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
from factorasm.factors.base import Factor, factors_from_model
from factorasm.pipelines.corpus import candidate_states, prepare_videos, single_step_moves
from factorasm.pipelines.files import FORMAT_VERSION, PipelineError, read_fitted, read_segmental, write_fitted
from factorasm.pipelines.grid import GridEdgeWarning, grid_edge_warning
from factorasm.pipelines.protocol import FittedFold, FoldSettings, fit_fold
from factorasm.text import counted

Progress = Callable[[str], None]
KIND = "assembly"
"""The kind a pipeline's ``pipeline.json`` names (:data:`~factorasm.pipelines.files.KINDS`)."""
__all__ = ["FORMAT_VERSION", "KIND", "EmptyVideoError", "Pipeline", "PipelineError", "fit", "load", "predict", "save"]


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

    def predict(self, dataset: Dataset, video: Video) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
        """Decode one video of ``dataset``: its frame times (T,) and the predicted state of each
        frame (T,), indices into :attr:`states`. Labels are not read."""
        if dataset.model.fingerprint != self.model.fingerprint:
            raise PipelineError(f"{dataset.root}: the dataset's model {dataset.model_path} describes another assembly "
                                f"than the pipeline's model {self.model.name!r}")
        times, observations = dataset.part_observations(video)
        if not len(times):
            raise EmptyVideoError(f"{video.folder}: no marker detections to decode")
        terms = self.factor.linear_terms(observations, list(self.states))
        return times, self.fold.decode(terms)

    def save(self, path: str | Path, overwrite: bool = False) -> Path:
        """Write the pipeline to the folder ``path`` (module docstring), atomically. An existing
        folder is refused unless ``overwrite``, and a folder that is not a pipeline's always."""
        document = {
            "model_sha256": self.model_sha256, "model_text": self.model_text, "model_name": self.model.name,
            "factor": self.factor.name, "factor_values": self.fold.values,
            "outlier_nats": repr(float(self.fold.outlier_nats)),
            "settings": {**dataclasses.asdict(self.settings), "outlier_nats": repr(float(self.settings.outlier_nats))},
            "states": [[list(_joint_row(j)) for j in state] for state in self.states],
            "trained_on": list(self.trained_on),
        }
        return write_fitted(path, KIND, document, self.fold.crf, {}, self.versions, overwrite)


def fit(dataset: Dataset, model_text: str, factor_name: str, settings: FoldSettings | None = None,
        executor: Executor | None = None, progress: Progress = lambda message: None) -> Pipeline:
    """Fit on the labelled videos of ``dataset`` (those with a ``labels.csv``; the others are
    left out, and ``progress`` says so). ``model_text`` is the model file's content (its
    ``[factors.NAME]`` tables define the factor ``factor_name``); it must describe the
    dataset's assembly. ``settings`` default to :class:`FoldSettings`' defaults. Videos are
    prepared on ``executor`` (default: this process)."""
    settings = settings or FoldSettings()
    model = _model_from_text(model_text, "the model file")
    if model.fingerprint != dataset.model.fingerprint:
        raise PipelineError(f"the model file describes another assembly than the dataset's model {dataset.model_path}")
    labelled = [v for v in dataset.videos if v.labelled]
    if not labelled:
        raise PipelineError(f"{dataset.root} has no labelled video to fit on (no video folder has a labels.csv)")
    if len(labelled) < len(dataset.videos):
        left_out = [v.name for v in dataset.videos if not v.labelled]
        progress(f"left out {counted(len(left_out), 'unlabelled video')}: {', '.join(left_out)}")
    dataset = dataclasses.replace(dataset, videos=labelled)
    factor = _factor(model, factor_name, "the model file")
    candidates = candidate_states(dataset, settings.vocabulary)
    progress(f"fitting {factor.name} on {counted(len(dataset.videos), 'video')} over {counted(len(candidates), 'candidate state')}")
    videos = prepare_videos(dataset, factor, candidates, executor or Executor(), progress)
    allowed = single_step_moves(candidates) if settings.vocabulary == "open" else None
    fold = fit_fold(videos, factor, len(candidates), settings, allowed)
    message = grid_edge_warning([fold.crf.w_obs], settings.w_obs_grid, "w_obs") if fold.crf is not None else None
    if message is not None:
        warnings.warn(message, GridEdgeWarning, stacklevel=2)
        progress(f"warning: {message}")
    states = StateVocabulary(model, (candidates[int(c)] for c in fold.columns))
    positions = np.arange(len(states), dtype=np.intp)
    return Pipeline(model, model_text, factor, states, dataclasses.replace(fold, columns=positions), settings,
                    tuple(v.name for v in dataset.videos), library_versions())


def predict(pipeline: Pipeline, dataset: Dataset, video: Video) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """:meth:`Pipeline.predict`: frame times (T,) and predicted states (T,) of one video of ``dataset``."""
    return pipeline.predict(dataset, video)


def save(pipeline: Pipeline, path: str | Path, overwrite: bool = False) -> Path:
    """:meth:`Pipeline.save`: write ``pipeline`` to the folder ``path``."""
    return pipeline.save(path, overwrite)


def load(path: str | Path) -> Pipeline:
    """Read a pipeline written by :meth:`Pipeline.save` (module docstring for what it refuses).
    The factor must be registered (a custom factor's plugin imported) before loading."""
    return read_fitted(path, KIND, _from_document)


def _from_document(folder: Path, document: dict[str, object]) -> Pipeline:
    """The pipeline ``document`` (the folder's ``pipeline.json``) describes, with its arrays."""
    where = str(folder / "pipeline.json")
    text = document["model_text"]
    if hashlib.sha256(text.encode()).hexdigest() != document["model_sha256"]:
        raise PipelineError(f"{where}: the stored model text does not match its model_sha256 (edited?)")
    model = _model_from_text(text, where)
    factor = _factor(model, document["factor"], where)
    states = StateVocabulary(model, (AssemblyState.from_joints(model, (Joint(*row) for row in joints))
                                     for joints in document["states"]))
    raw = document["settings"]
    settings = FoldSettings(**{**raw, "w_obs_grid": tuple(raw["w_obs_grid"]), "outlier_nats": float(raw["outlier_nats"])})
    crf, _ = read_segmental(folder, document, len(states))
    fold = FittedFold(np.arange(len(states), dtype=np.intp), {k: float(v) for k, v in document["factor_values"].items()},
                      crf, float(document["outlier_nats"]))
    return Pipeline(model, text, factor, states, fold, settings, tuple(document["trained_on"]), dict(document["versions"]))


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
