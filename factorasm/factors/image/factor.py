"""The ``template_registration`` factor: the paper's image score of each state at each keyframe.

Registration is the expensive part and does not depend on training, so it runs once per video
(:class:`~.scenes.ImageScorer`, ``factorasm image-assembly``) and the factor reads its cache:
:class:`ImageScoreObservations` holds a video's (K, S_cached) scores of the states they were
computed for, by state text (``str(state)``). The factor's score of ``states`` at the K
keyframes is ``weight * score(k, s)``, linear in ``weight`` so that folds fit it beside the other
factors' weights. The default weight, 1/1000, puts a thousand full-resolution pixels at one
unit of log-score, the scale of the other factors' per-segment scores. A state the cache
does not hold is an error naming it (its score was never computed).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.errors import FactorConfigError
from factorasm.factors.base import Factor, check_positive, register_factor
from factorasm.factors.terms import LinearTerms

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ImageScoreObservations:
    """One video's cached image scores: ``states`` (S,) state texts, ``scores`` (K, S) and the
    keyframes' ``segments`` (K,). Build with :meth:`create` or :func:`load_image_scores`."""

    states: tuple[str, ...]
    scores: Array
    segments: NDArray[np.int64]

    @classmethod
    def create(cls, states: Sequence[str], scores: Array, segments: Sequence[int] | None = None,
               where: str = "image scores") -> ImageScoreObservations:
        values = np.asarray(scores, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != len(states):
            raise FactorConfigError(f"{where}: scores must be (K, S={len(states)}), got shape {values.shape}")
        if not np.isfinite(values).all():
            k, s = np.argwhere(~np.isfinite(values))[0]
            raise FactorConfigError(f"{where}: the score of state {s} at keyframe {k} is {values[k, s]}; image scores "
                                    f"are finite")
        marks = np.arange(len(values)) if segments is None else np.asarray(segments, dtype=np.int64)
        if marks.shape != (len(values),):
            raise FactorConfigError(f"{where}: {len(marks)} segments for {len(values)} keyframes")
        return cls(tuple(states), values, marks)

    @property
    def num_frames(self) -> int:
        return self.scores.shape[0]


def load_image_scores(path: str | Path, states: Sequence[str]) -> ImageScoreObservations:
    """A video's ``image_scores/VIDEO.npz`` of a run whose candidate states are ``states`` (the
    run's ``config.json`` lists them)."""
    with np.load(path) as stored:
        return ImageScoreObservations.create(states, stored["scores"], stored["segments"], str(path))


@register_factor
@dataclass
class TemplateRegistrationFactor(Factor):
    """``weight`` (> 0) times the cached registration score (module docstring)."""

    name: ClassVar[str] = "template_registration"
    linear: ClassVar[tuple[str, ...]] = ("weight",)
    linear_positive: ClassVar[tuple[str, ...]] = ("weight",)
    weight: float = 0.001

    def __post_init__(self) -> None:
        self.weight = check_positive(self.weight, "weight")

    def unweighted(self, observations: ImageScoreObservations, states: Sequence[AssemblyState]) -> Array:
        """(K, S) the cached scores of ``states``."""
        column = {text: s for s, text in enumerate(observations.states)}
        missing = [str(s) for s in states if str(s) not in column]
        if missing:
            raise FactorConfigError(f"the image scores hold no score of the state {missing[0]}; score the video for "
                                    f"these candidate states (factorasm image-assembly)")
        return observations.scores[:, [column[str(s)] for s in states]]

    def score(self, observations: ImageScoreObservations,  # type: ignore[override]
              states: Sequence[AssemblyState]) -> Array:
        """(K, S) ``weight`` times :meth:`unweighted`."""
        return self.weight * self.unweighted(observations, states)

    def linear_terms(self, observations: ImageScoreObservations,  # type: ignore[override]
                     states: Sequence[AssemblyState]) -> LinearTerms:
        """Offset 0 and the one term ``weight``: the cached scores (one variant per state)."""
        raw = self.unweighted(observations, states)[:, :, None]
        return LinearTerms(np.zeros_like(raw), {"weight": raw}, "max", np.ones(raw.shape[1], dtype=np.intp))
