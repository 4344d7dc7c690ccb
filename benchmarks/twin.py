"""Frames of the IKEA-chair twin as the recogniser sees them, for the benchmarks.

The twin (:mod:`factorasm.twins`) is written to a folder in the dataset format and
read back with :func:`factorasm.data.format.dataset.load_dataset`, so a benchmark sees exactly what
``factorasm crossval`` sees: the fused part poses of each video
(:meth:`~factorasm.data.format.dataset.Dataset.part_observations`, the twin's own nuisance model:
marker noise, occlusion, calibration errors, joint slack...) and the true state of each frame
from the labels (:func:`factorasm.pipelines.corpus.frame_states`), not frames drawn from a
factor's own generative model.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.data.format.dataset import Dataset, Video, load_dataset
from factorasm.data.format.observations import PoseObservations
from factorasm.twins import TwinConfig, simulate_ikea_chair
from factorasm.pipelines.corpus import frame_states


@dataclass(frozen=True)
class VideoFrames:
    """One video's frames: ``times`` (T,) seconds, ``observations`` (T frames of fused part
    poses), ``truth`` the T true states (from the labels), and ``in_action`` (T,) whether the
    frame lies inside a labelled action interval (where the physical state is changing)."""

    video: str
    times: NDArray[np.float64]
    observations: PoseObservations
    truth: list[AssemblyState]
    in_action: NDArray[np.bool_]


def simulate_twin(folder: str | Path, seed: int, config: TwinConfig | None = None) -> Dataset:
    """Write the twin (``seed``, ``config``, default ``TwinConfig()``) into ``folder`` and load it back."""
    return load_dataset(simulate_ikea_chair(folder, seed, config or TwinConfig()))


def video_frames(dataset: Dataset, video: Video) -> VideoFrames:
    """The frames of one video of a loaded dataset (class docstring)."""
    times, observations = dataset.part_observations(video)
    truth = frame_states(dataset, video, times)
    in_action = np.zeros(len(times), dtype=bool)
    for row in video.labels:
        in_action |= (times >= row.start) & (times <= row.end)
    return VideoFrames(video.name, times, observations, truth, in_action)
