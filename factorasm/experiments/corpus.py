"""A dataset made ready for cross-validation: per video, frame truths and factor terms.

Frames are the video's detection times. The true state of a frame at time ``t`` is the state
after every labelled action that ended by ``t`` (an action's effect holds from its end). The
candidate states are those the labels of all videos attest (``"closed"``: each fold then keeps
its training videos' ones) or the model's reachable states (``"open"``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState, StateVocabulary
from factorasm.assembly.labels import state_sequence
from factorasm.data.dataset import Dataset, Video
from factorasm.experiments.actions import single_steps
from factorasm.experiments.protocol import VideoData
from factorasm.factors.base import Factor

MapFunction = Callable[[Callable, Sequence], list]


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


def candidate_states(dataset: Dataset, vocabulary: str) -> StateVocabulary:
    """Every state the labels attest (in order of first appearance), and for ``"open"`` then
    every reachable state of the model."""
    attested = StateVocabulary.from_sequences(dataset.model, (
        state_sequence(v.labels, dataset.model, source=v.folder / "labels.csv") for v in dataset.videos))
    if vocabulary == "open":
        for state in StateVocabulary.from_reachable(dataset.model):
            attested.add(state)
    return attested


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
    times, observations = dataset.part_observations(video)
    truth = np.array([candidates.index(s) for s in frame_states(dataset, video, times)], dtype=np.intp)
    return VideoData(name, times, truth, factor.linear_terms(observations, list(candidates)))
