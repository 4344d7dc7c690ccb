"""Per-block detections in every keyframe of a video, the pose-graph route's observations.

:class:`BlockDetector` reads each keyframe (:class:`~.keyframes.KeyframeReader`, the frames the
template route reads) and finds the bricks in it (:func:`~.blocks.detect_blocks`). Each brick
found gets a pose in the world frame with a covariance. :class:`VideoDetections` keeps them
per keyframe. :meth:`VideoDetections.observations` turns them into the
:class:`~factorasm.data.format.observations.PoseObservations` that the ``pose_graph`` factor
scores: with ``symmetry = "turns"``, each hypothesis's stud joints give its between-factors,
and each detected frame is turned within its own brick's symmetry to fit.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel
from factorasm.data.format.manifest import RGBDSettings
from factorasm.data.format.observations import PoseObservations
from factorasm.factors.image.blocks import BlockDetection, DetectionSettings, block_templates, detect_blocks, stack_heights
from factorasm.factors.image.keyframes import KeyframeReader
from factorasm.factors.image.registration import ResidualWeights, SearchSettings

Array = NDArray[np.float64]


@dataclass(frozen=True)
class VideoDetections:
    """One video's detections, per keyframe (K,): its ``segments`` and stored ``frames``; per
    (keyframe, part) (K, P) in model part order: ``poses`` (K, P, 4, 4) ``T_world_part``,
    ``observed``, ``covariance`` (K, P, 6, 6; NaN where not observed), the detection's
    ``scores`` and footprint ``pixels`` (0 where not observed); ``seconds`` (K,) each
    keyframe's time."""

    segments: NDArray[np.int64]
    frames: NDArray[np.int64]
    poses: Array
    observed: NDArray[np.bool_]
    covariance: Array
    scores: Array
    pixels: NDArray[np.int64]
    seconds: Array

    @classmethod
    def create(cls, parts: Sequence[str], segments: Sequence[int], frames: Sequence[int],
               detections: Sequence[Sequence[BlockDetection]], seconds: Sequence[float]) -> VideoDetections:
        """Pack each keyframe's ``detections`` into per-part arrays of ``parts``."""
        count, index = len(detections), {part: n for n, part in enumerate(parts)}
        poses = np.tile(np.eye(4), (count, len(parts), 1, 1))
        observed = np.zeros((count, len(parts)), dtype=bool)
        covariance = np.full((count, len(parts), 6, 6), np.nan)
        scores, pixels = np.zeros((count, len(parts))), np.zeros((count, len(parts)), dtype=np.int64)
        for k, frame in enumerate(detections):
            for found in frame:
                n = index[found.part]
                poses[k, n], observed[k, n], covariance[k, n] = found.T_world_part, True, found.covariance
                scores[k, n], pixels[k, n] = found.score, found.pixels
        return cls(np.asarray(segments, dtype=np.int64), np.asarray(frames, dtype=np.int64), poses, observed,
                   covariance, scores, pixels, np.asarray(seconds, dtype=np.float64))

    def observations(self, parts: Sequence[str]) -> PoseObservations:
        """The keyframes' detections as pose observations of ``parts`` (model part order)."""
        return PoseObservations.create(parts, self.poses, self.observed, self.covariance)


class BlockDetector:
    """Finds ``model``'s bricks in a video's keyframes through the ``rgbd`` camera (module docstring)."""

    def __init__(self, model: AssemblyModel, rgbd: RGBDSettings, weights: ResidualWeights = ResidualWeights(),
                 search: SearchSettings = SearchSettings(), settings: DetectionSettings = DetectionSettings(),
                 static_share: float = 0.9, static_stride: int = 2) -> None:
        """``search`` as the template route's, except that a brick may rest on a stack
        (:func:`~.blocks.stack_heights` replaces its ``rest_heights_m``)."""
        self.parts = list(model.part_names)
        search = replace(search, rest_heights_m=stack_heights(model))
        self.weights, self.search, self.settings = weights, search, settings
        self.reader = KeyframeReader(model, rgbd, search, static_share, static_stride)
        self.templates = block_templates(model, self.reader.features)

    def detect_video(self, video) -> VideoDetections:  # noqa: ANN001 - a dataset Video
        """Every keyframe of ``video`` searched for every brick."""
        frames, detections, seconds = [], [], []
        started = time.perf_counter()
        for view in self.reader.keyframes(video):
            frames.append(view.frame)
            detections.append(detect_blocks(view.coarse, view.fine, self.templates, self.reader.part_palette,
                                            view.patches, self.reader.fine.T_world_camera, self.weights, self.search,
                                            self.settings))
            seconds.append(time.perf_counter() - started)
            started = time.perf_counter()
        return VideoDetections.create(self.parts, [k.segment for k in video.keyframes], frames, detections, seconds)
