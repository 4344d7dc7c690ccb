"""Scoring every candidate state at every keyframe of a video, sharing work across states.

A state's image score (:mod:`.registration`) is the sum of its components' scores (parts
joined into one rigid body; a single brick is not rendered: loose bricks lie in the basket or
anywhere, so the template asserts nothing about them). Components recur across states, so
:class:`ImageScorer` registers each **distinct** component once per keyframe and sums:

1. **Screening.** Every component is scored at its best start (the poses the frame's colour
   patches suggest, and its registration at the previous keyframe: the warm start), without
   refinement. A component whose colours the frame does not show has no patch start and takes
   the floor (out of view) unless its warm start does better.
2. **Refinement** of every component that screened well: a positive score of at least
   ``refine_share`` of its ideal score there (what it would score if every seen pixel of its
   footprint matched, :func:`~.registration.ideal_score`), from its screened pose and its warm
   start. The rule looks at each component alone: ranking the components against each other
   would let the states of the video under test (every state of the labels is a candidate)
   decide which of the others get refined, and so leak its labels into its own scores.

Every score is the cost of one pose at the fine scale, so screened and refined scores are
comparable; refinement only raises a score. Frames are read by :class:`~.keyframes.KeyframeReader`
(the static mask once per video); each component's floor is found once too, at the first
keyframe: the out-of-view cost depends on the camera, not on the frame.

:meth:`ImageScorer.score_stream` scores the same way every stored frame that is not a keyframe
(the input of joint segmentation), each warm-started from the stream frame before it.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.data.format.manifest import RGBDSettings
from factorasm.factors.image.bricks import ImageGeometryError, brick_shapes
from factorasm.factors.image.keyframes import Keyframe, KeyframeReader, stream_frames
from factorasm.factors.image.registration import (Registration, ResidualWeights, SearchSettings, floor_cost,
                                                  ideal_score, register)
from factorasm.factors.image.templates import ComponentKey, ComponentTemplate, component_key, component_template

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ImageScoreSettings:
    """The residual ``weights``, the ``search``, which components are refined (``refine_share``,
    module docstring; above 1: none), and the static mask's ``static_share`` and ``static_stride``."""

    weights: ResidualWeights = field(default_factory=ResidualWeights)
    search: SearchSettings = field(default_factory=SearchSettings)
    refine_share: float = 0.7
    static_share: float = 0.9
    static_stride: int = 2

    def __post_init__(self) -> None:
        if isinstance(self.static_stride, bool) or not isinstance(self.static_stride, int) or self.static_stride < 1:
            raise ImageGeometryError(f"image score setting static_stride must be a whole number >= 1, got "
                                     f"{self.static_stride!r}")
        if not 0 < self.static_share <= 1:
            raise ImageGeometryError(f"static_share must lie in (0, 1], got {self.static_share!r}")
        if not (np.isfinite(self.refine_share) and self.refine_share >= 0):
            raise ImageGeometryError(f"refine_share must be finite and >= 0, got {self.refine_share!r}")


@dataclass(frozen=True)
class VideoImageScores:
    """One video's scores: per keyframe (K,) its ``segments`` and stored ``frames``, ``scores``
    (K, S) of the scorer's states, and per (keyframe, component) (K, C) the registrations'
    ``params`` (K, C, 6), ``component_scores``, ``refined`` and ``floor``; ``T_camera_table``
    (K, 4, 4) the table frame the poses are in, and ``seconds`` (K,) the time each keyframe took."""

    segments: NDArray[np.int64]
    frames: NDArray[np.int64]
    scores: Array
    params: Array
    component_scores: Array
    refined: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    T_camera_table: Array
    seconds: Array


@dataclass(frozen=True)
class StreamImageScores:
    """One video's stream scores: per stream frame (F,) the stored ``frames`` and their
    ``timestamps`` (seconds), ``scores`` (F, S) of the scorer's states, per (frame, component)
    (F, C) ``refined`` and ``floor``, and ``seconds`` (F,) the time each frame took."""

    frames: NDArray[np.int64]
    timestamps: Array
    scores: Array
    refined: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    seconds: Array


class ImageScorer:
    """Scores ``states`` (the candidate states) in a video's keyframes (module docstring)."""

    def __init__(self, model: AssemblyModel, rgbd: RGBDSettings, states: Sequence[AssemblyState],
                 settings: ImageScoreSettings = ImageScoreSettings()) -> None:
        self.model, self.states, self.settings = model, list(states), settings
        for state in self.states:
            if state.model is not model and state.model.name != model.name:
                raise ImageGeometryError(f"a candidate state is of model {state.model.name!r}, not {model.name!r}")
        self.reader = KeyframeReader(model, rgbd, settings.search, settings.static_share, settings.static_stride)
        self.coarse, self.fine, self.palette = self.reader.coarse, self.reader.fine, self.reader.palette
        features = self.reader.features
        shapes = self.shapes = brick_shapes(model)
        keys: dict[ComponentKey, int] = {}
        self.templates: list[ComponentTemplate] = []
        self.state_components: list[list[int]] = []
        for state in self.states:
            mine = []
            for component in state.components:
                if len(component) < 2:
                    continue
                key = component_key(state, component, shapes)
                if key not in keys:
                    keys[key] = len(self.templates)
                    self.templates.append(component_template(state, component, shapes, features))
                mine.append(keys[key])
            self.state_components.append(mine)
        self.part_colours = [np.array([self.reader.part_palette[p] for p in t.parts]) for t in self.templates]

    def score_video(self, video) -> VideoImageScores:  # noqa: ANN001 - a dataset Video
        """Every keyframe of ``video`` (a :class:`~factorasm.data.format.dataset.Video` with RGB-D
        frames and keyframes) scored for every candidate state."""
        views = _Registered.run(self, self.reader.keyframes(video), len(video.keyframes))
        segments = np.array([keyframe.segment for keyframe in video.keyframes], dtype=np.int64)
        return VideoImageScores(segments, views.frames, views.state_scores(self.state_components), views.params,
                                views.scores, views.refined, views.floor, views.tables, views.seconds)

    def score_stream(self, video) -> StreamImageScores:  # noqa: ANN001 - a dataset Video
        """Every stored frame of ``video`` that is not a keyframe (:meth:`~.keyframes.KeyframeReader.stream`)
        scored for every candidate state, each warm-started from the frame before."""
        frames = stream_frames(video)
        views = _Registered.run(self, self.reader.stream(video), len(frames))
        return StreamImageScores(views.frames, np.asarray(video.rgbd.timestamps, dtype=np.float64)[views.frames],
                                 views.state_scores(self.state_components), views.refined, views.floor,
                                 views.seconds)


@dataclass
class _Registered:
    """Per view (K,) and component (K, C): the registrations of a run of views (the arrays of
    :class:`VideoImageScores`)."""

    frames: NDArray[np.int64]
    params: Array
    scores: Array
    refined: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    tables: Array
    seconds: Array

    @classmethod
    def run(cls, scorer: ImageScorer, views: Iterable[Keyframe], count: int) -> _Registered:
        """Every component registered to each of ``count`` ``views`` in order (module
        docstring: screening, then refinement), warm-started from the view before."""
        settings, search = scorer.settings, scorer.settings.search
        components = len(scorer.templates)
        out = cls(np.zeros(count, dtype=np.int64), np.zeros((count, components, 6)), np.zeros((count, components)),
                  np.zeros((count, components), dtype=bool), np.zeros((count, components), dtype=bool),
                  np.zeros((count, 4, 4)), np.zeros(count))
        previous: list[Registration | None] = [None] * components
        floors: list[float] = []
        started = time.perf_counter()
        for view in views:
            k, coarse, fine, patches = view.index, view.coarse, view.fine, view.patches
            out.frames[k], out.tables[k] = view.frame, fine.T_camera_table
            if not floors:
                floors = [floor_cost(fine, template, settings.weights, search.spacing_m) for template in scorer.templates]
            found = []
            for c, template in enumerate(scorer.templates):
                found.append(register(coarse, fine, template, scorer.part_colours[c], patches, settings.weights,
                                      search, _warm(previous[c]), refine=False, floor=floors[c]))
            for c, screened in enumerate(found):
                if screened.floor or screened.score <= 0 or screened.score < settings.refine_share * ideal_score(
                        fine, scorer.templates[c], screened.T_table_base, settings.weights, search.spacing_m):
                    continue
                warm = [screened.params, *_warm(previous[c])]
                better = register(coarse, fine, scorer.templates[c], scorer.part_colours[c], (), settings.weights,
                                  search, warm, refine=True, floor=floors[c])
                found[c] = better if better.score >= screened.score else replace(screened, refined=True)
            for c, registration in enumerate(found):
                out.params[k, c], out.scores[k, c] = registration.params, registration.score
                out.refined[k, c], out.floor[k, c] = registration.refined, registration.floor
            previous = list(found)
            out.seconds[k] = time.perf_counter() - started
            started = time.perf_counter()
        return out

    def state_scores(self, state_components: list[list[int]]) -> Array:
        """(K, S): each state's score, the sum of its components'."""
        return np.array([[self.scores[k, mine].sum() for mine in state_components]
                         for k in range(len(self.frames))]).reshape(len(self.frames), len(state_components))


def _warm(previous: Registration | None) -> list[Array]:
    """The warm start a component's registration at the previous keyframe gives (none after a floor)."""
    return [] if previous is None or previous.floor else [previous.params]
