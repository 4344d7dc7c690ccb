"""Scoring frames on several worker processes.

GTSAM is single-threaded and holds the GIL, so parallel scoring means processes. Workers get
numpy arrays and picklable states and factors (never GTSAM objects: a ``CustomFactor`` does not
pickle); each scores a contiguous block of frames and the blocks are concatenated, so the
result is identical to scoring in one process.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Self

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.data.format.observations import PoseObservations
from factorasm.factors.base import Factor
from factorasm.processes import check_main_guard, exit_with_parent


def _score_block(factor: Factor, observations: PoseObservations, states: Sequence[AssemblyState]) -> NDArray[np.float64]:
    return factor.score(observations, states)


class ParallelScorer:
    """A pool of ``workers`` processes (spawned, so safe with any library state) that scores
    blocks of frames; use as a context manager, or call :meth:`close`. Workers end with their
    parent (:mod:`factorasm.processes`)."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        check_main_guard()
        self._pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=exit_with_parent)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Shut the workers down."""
        self._pool.shutdown()

    def score(self, factor: Factor, observations: PoseObservations, states: Sequence[AssemblyState]) -> NDArray[np.float64]:
        """(T, S) ``factor.score`` with the frames split into one block per worker."""
        blocks = np.array_split(np.arange(observations.num_frames), self.workers)
        jobs = [self._pool.submit(_score_block, factor, observations.frames(block), list(states))
                for block in blocks if block.size]
        return np.concatenate([job.result() for job in jobs], axis=0)
