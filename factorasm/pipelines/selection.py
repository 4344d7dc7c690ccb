"""Nested choice of a segmenter's settings: cross-validation inside the training videos.

The settings a user would otherwise pick by looking at reported figures (block size, duration
family or uniform durations, the learned bias on or off, ...) are chosen per fold from a grid of
candidates, on the fold's training videos only (Varma and Simon, "Bias in error estimation when
using cross-validation for model selection", BMC Bioinformatics 2006: the choice must sit inside
the outer fold):

1. the training videos are dealt into ``inner_folds`` groups (:func:`deal_folds`, by name and
   seed);
2. every candidate (one value per field of the grid, every combination) is fitted on all
   groups but one and decodes the held-out group, for each group in turn;
3. a candidate's score is the segmentation objective
   (:func:`~factorasm.pipelines.segmenter.segmentation_objective`: mean of the per-video edit
   and the pooled F1@50) over all held-out inner videos; the best is chosen (ties: the earlier
   candidate, the grid's first values first).

The chosen settings are then fitted on all the training videos by the caller. The test videos
are never an argument here.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from factorasm.data.readers.scores import ScoredVideo
from factorasm.errors import SegmentalInputError
from factorasm.pipelines.segmenter import SegmenterSettings, fit_segmenter, segmentation_objective

SELECTABLE = {"downsample": int, "durations": str, "learn_bias": bool, "transition_smoothing": float,
              "duration_smoothing": float}
"""The settings a grid may range over, and the type of their values."""
FOLD_STREAM = 25
"""The random stream folds are drawn from (``default_rng([seed, FOLD_STREAM])``)."""


def deal_folds(names: Sequence[str], folds: int, seed: int) -> list[list[int]]:
    """Indices (into ``names``) of ``folds`` groups: the sorted names in a permutation drawn by
    ``seed``, dealt round-robin, each group ascending. A function of the set of names and the
    seed only, never of the order ``names`` lists them in."""
    if len(set(names)) != len(names):
        raise SegmentalInputError("video names repeat; folds are dealt by name")
    if not 2 <= folds <= len(names):
        raise SegmentalInputError(f"{folds} folds of {len(names)} videos: need 2 <= folds <= videos")
    ranked = sorted(range(len(names)), key=lambda k: names[k])
    dealt = [ranked[k] for k in np.random.default_rng([seed, FOLD_STREAM]).permutation(len(names))]
    return [sorted(dealt[f::folds]) for f in range(folds)]


@dataclass(frozen=True)
class SettingsGrid:
    """Candidate values per setting (``values``: name -> values, in the order tried) and the
    number of inner folds; :meth:`candidates` are every combination over a base."""

    values: Mapping[str, tuple[object, ...]]
    inner_folds: int = 3

    def __post_init__(self) -> None:
        for name, options in self.values.items():
            if name not in SELECTABLE:
                raise SegmentalInputError(f"setting {name!r} cannot be selected; choose from {', '.join(SELECTABLE)}")
            if not options:
                raise SegmentalInputError(f"setting {name!r}: no candidate values")
        if not isinstance(self.inner_folds, int) or self.inner_folds < 2:
            raise SegmentalInputError(f"inner folds must be an integer >= 2, got {self.inner_folds!r}")

    def candidates(self, base: SegmenterSettings) -> list[SegmenterSettings]:
        """Every combination of the grid's values over ``base`` (validated by construction)."""
        names = list(self.values)
        return [dataclasses.replace(base, **dict(zip(names, combination)))
                for combination in itertools.product(*(self.values[n] for n in names))]

    def to_json(self) -> dict[str, object]:
        return {"values": {k: list(v) for k, v in self.values.items()}, "inner_folds": self.inner_folds}


@dataclass(frozen=True)
class Selection:
    """The chosen settings and every candidate's inner-fold objective (in grid order)."""

    settings: SegmenterSettings
    scores: tuple[tuple[dict[str, object], float], ...]

    def to_json(self) -> dict[str, object]:
        chosen = {name: getattr(self.settings, name) for name in self.scores[0][0]} if self.scores else {}
        return {"chosen": chosen, "candidates": [{"values": values, "objective": score} for values, score in self.scores]}


def select_settings(videos: Sequence[ScoredVideo], labels: Sequence[str], background: int | None,
                    base: SegmenterSettings, grid: SettingsGrid) -> Selection:
    """The candidate of ``grid`` over ``base`` with the best inner-fold objective on ``videos``
    (module docstring); ``base.seed`` deals the inner folds."""
    groups = deal_folds([v.name for v in videos], min(grid.inner_folds, len(videos)), base.seed)
    scored = []
    for candidate in grid.candidates(base):
        predicted, truth = [], []
        for group in groups:
            held = set(group)
            segmenter = fit_segmenter([v for k, v in enumerate(videos) if k not in held], labels, background, candidate)
            predicted += [segmenter.predict(videos[k].log_scores) for k in group]
            truth += [videos[k].truth for k in group]
        values = {name: getattr(candidate, name) for name in grid.values}
        scored.append((candidate, values, segmentation_objective(predicted, truth, background)))
    best = max(range(len(scored)), key=lambda k: (scored[k][2], -k))
    return Selection(scored[best][0], tuple((values, score) for _, values, score in scored))


def parse_grid(entries: Sequence[str], inner_folds: int = 3) -> SettingsGrid:
    """A grid from ``NAME=V1,V2,...`` entries (booleans ``true``/``false``), e.g.
    ``["downsample=10,25", "durations=auto,uniform", "learn_bias=true,false"]``."""
    values: dict[str, tuple[object, ...]] = {}
    for entry in entries:
        name, equals, text = entry.partition("=")
        name = name.strip().replace("-", "_")
        if not equals or name not in SELECTABLE:
            raise SegmentalInputError(f"--select {entry!r}: expected NAME=V1,V2,... with NAME one of "
                                      f"{', '.join(SELECTABLE)}")
        if name in values:
            raise SegmentalInputError(f"--select names {name} twice")
        values[name] = tuple(_value(name, item.strip(), entry) for item in text.split(",") if item.strip())
    return SettingsGrid(values, inner_folds)


def _value(name: str, text: str, entry: str) -> object:
    kind = SELECTABLE[name]
    if kind is bool:
        if text.lower() not in ("true", "false"):
            raise SegmentalInputError(f"--select {entry!r}: {name} takes true or false, got {text!r}")
        return text.lower() == "true"
    try:
        return kind(text)
    except ValueError:
        raise SegmentalInputError(f"--select {entry!r}: {text!r} is not a {kind.__name__}") from None
