"""A dataset made ready for cross-validation: per video, frame truths and factor terms.

Frames are the video's detection times. The true state of a frame at time ``t`` is the state
after every labelled action that ended by ``t`` (an action's effect holds from its end).

**Candidates** (:func:`candidate_states`), the states every video's truth and factor terms
index. Their order breaks exact score ties (argmax and the Viterbi backtrack keep the lowest
index) and their stored labellings (representatives) are what the factors score, so neither
may come from a video's labels, or a test video would reach its fold:

- ``"open"``: the model's reachable states in the order of the breadth-first enumeration
  (:func:`~factorasm.assembly.reachable_states`), with its representatives: a function of the
  model alone, the same whatever any video's labels say.
- ``"closed"``: the states some video's labels attest (each fold keeps its training videos'
  ones, :func:`~factorasm.pipelines.protocol.fold_columns`), each stored as its
  :func:`~factorasm.assembly.vocabulary.canonical_form` and indexed in
  :func:`~factorasm.assembly.vocabulary.state_order_key` order. The set includes the test
  videos' states (their frames need an index to be scored as out of vocabulary), but a fold
  never selects them, and no state's representative or relative order depends on which video
  showed it. Indices can shift when a test video's labels change (a state it alone shows
  appears or goes); the predicted *states* do not.

**Preparing videos** (:func:`prepare_videos`): each video's fused part poses, frame truths and
factor terms for every candidate (:func:`prepare_video`), on an executor whose workers read the
dataset from its folder once per process (:func:`cached_dataset`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState, StateVocabulary, reachable_states
from factorasm.assembly.labels import state_sequence
from factorasm.data.format.dataset import Dataset, Video, load_dataset
from factorasm.errors import DatasetFormatError
from factorasm.evaluation.actions import single_steps
from factorasm.executors import Executor
from factorasm.factors.base import Factor
from factorasm.pipelines.files import PipelineError
from factorasm.pipelines.protocol import VideoData
from factorasm.text import counted

Progress = Callable[[str], None]


class PreparationError(PipelineError):
    """A video that could not be prepared (:func:`prepare_videos`); names the video and the cause."""


@dataclass(frozen=True)
class Corpus:
    """``candidates`` (the states every video's truth and terms index), ``videos`` in dataset
    order, and ``allowed`` (C, C) the single connect/disconnect moves between candidates."""

    candidates: StateVocabulary
    videos: list[VideoData]
    allowed: NDArray[np.bool_]


def frame_states(dataset: Dataset, video: Video, times: NDArray[np.float64]) -> list[AssemblyState]:
    """The true state at each frame time (module docstring)."""
    states = state_sequence(video.labels, dataset.model, source=video.folder / "labels.csv")
    ends = sorted({row.end for row in video.labels})
    return [states[int(np.searchsorted(ends, t, side="right"))] for t in times]


def attested_states(dataset: Dataset) -> list[AssemblyState]:
    """Every state some video's labels pass through, as labelled (repeats included)."""
    return [state for v in dataset.videos
            for state in state_sequence(v.labels, dataset.model, source=v.folder / "labels.csv")]


def candidate_states(dataset: Dataset, vocabulary: str) -> StateVocabulary:
    """The corpus candidates of ``vocabulary`` (module docstring): ``"closed"``, the attested
    classes in canonical form and order; ``"open"``, the reachable enumeration, then any attested
    class it lacks (none when the labels are valid: every valid state is reachable), in canonical
    form and order."""
    attested = attested_states(dataset)
    if vocabulary == "closed":
        return StateVocabulary.canonical(dataset.model, attested)
    candidates = reachable_vocabulary(dataset.model)
    for state in StateVocabulary.canonical(dataset.model, (s for s in attested if s not in candidates)):
        candidates.add(state)
    return candidates


_REACHABLE: dict[str, tuple[AssemblyState, ...]] = {}


def reachable_vocabulary(model: AssemblyModel) -> StateVocabulary:
    """A new vocabulary of the model's reachable states in enumeration order
    (:meth:`StateVocabulary.from_reachable`); the enumeration (seconds for the chair's 1,779
    states) runs once per process and model, as the ablation prepares one corpus per factor."""
    if model.fingerprint not in _REACHABLE:
        _REACHABLE[model.fingerprint] = tuple(reachable_states(model))
    return StateVocabulary(model, _REACHABLE[model.fingerprint])


def single_step_moves(candidates: StateVocabulary) -> NDArray[np.bool_]:
    """(C, C): whether one connection or one disconnection leads from candidate i to j."""
    allowed = np.zeros((len(candidates), len(candidates)), dtype=bool)
    for i, state in enumerate(candidates):
        for _, successor in single_steps(state):
            if successor in candidates:
                allowed[i, candidates.index(successor)] = True
    return allowed


def prepare_video(dataset: Dataset, name: str, factor: Factor, candidates: StateVocabulary) -> VideoData:
    """Fuse one video's part poses, label its frames, and compute the factor's terms for every
    candidate state."""
    video = next(v for v in dataset.videos if v.name == name)
    if not video.labelled:
        raise DatasetFormatError(video.folder / "labels.csv", 0, "(file)",
                                 "no such file: cross-validation and fitting need labelled videos "
                                 "(decode unlabelled ones with `factorasm apply`)")
    times, observations = dataset.part_observations(video)
    if not len(times):
        raise DatasetFormatError(video.folder, 0, "(markers)", "no marker detections in any camera: nothing to fit on "
                                 "(leave the video out of the manifest)")
    truth = np.array([candidates.index(s) for s in frame_states(dataset, video, times)], dtype=np.intp)
    return VideoData(name, times, truth, factor.linear_terms(observations, list(candidates)))


def prepare_videos(dataset: Dataset, factor: Factor, candidates: StateVocabulary, executor: Executor,
                   progress: Progress = lambda message: None) -> list[VideoData]:
    """:func:`prepare_video` for each video of ``dataset`` (all labelled), in dataset order, on
    the executor (workers read the dataset from its folder, :func:`cached_dataset`). A video
    whose preparation raises stops it with a :class:`PreparationError` naming the video."""
    names = [v.name for v in dataset.videos]
    tasks = [(str(dataset.root), str(dataset.model_path), name, factor, candidates) for name in names]
    videos: dict[int, VideoData] = {}
    for index, result in executor.run(_prepare_task, tasks):
        if isinstance(result, BaseException):
            raise PreparationError(f"preparing video {names[index]} failed: {result!r}") from result
        videos[index] = result
        progress(f"prepared {len(videos)}/{counted(len(names), 'video')} ({names[index]}: {counted(len(result.times), 'frame')})")
    return [videos[k] for k in range(len(names))]


def _prepare_task(root: str, model: str, name: str, factor: Factor, candidates: StateVocabulary) -> VideoData:
    return prepare_video(cached_dataset(root, model), name, factor, candidates)


def cached_dataset(root: str | Path, model: str | Path | None = None) -> Dataset:
    """The dataset of the folder ``root``, with ``model`` (a model file) in place of its
    manifest's where given, loaded once per process while its manifest is unchanged (its
    modification time is part of the cache key), as workers prepare videos from the folder."""
    manifest = Path(root) / "dataset.json"
    return _load_version(str(root), manifest.stat().st_mtime_ns if manifest.exists() else 0,
                         None if model is None else str(model))


@lru_cache(maxsize=4)
def _load_version(root: str, manifest_mtime_ns: int, model: str | None) -> Dataset:
    return load_dataset(root, model=model)
