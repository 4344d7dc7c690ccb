"""A video's keyframes as the image factor sees them: both scales' views and colour patches.

Both routes read frames this way: the template registration (:class:`~.scenes.ImageScorer`) and
the per-block detections (:class:`~.detections.BlockDetector`). Each keyframe takes the stored
frame nearest its timestamp. The basket and anything else that stays put is found once per
video (:func:`~.views.static_mask`, on every ``static_stride``-th stored frame, at the coarse
scale, repeated at the fine one).

**The stream** (:meth:`KeyframeReader.stream`): joint segmentation reads every stored frame that
is not a keyframe (:func:`stream_frames`). Keyframes are annotation (someone who knew the
segments picked the frame that shows each state best), so neither the frames scored nor the
static mask may use them there.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel
from factorasm.data.format.manifest import RGBDSettings
from factorasm.factors.image.anchors import Patch, colour_patches
from factorasm.factors.image.bricks import ImageGeometryError
from factorasm.factors.image.camera import ImageCamera
from factorasm.factors.image.registration import SearchSettings
from factorasm.factors.image.skin import colour_hue
from factorasm.factors.image.views import FrameView, colour_feature, prepare_view, static_mask

Array = NDArray[np.float64]


def part_features(model: AssemblyModel) -> dict[str, Array]:
    """The colour feature (2,) of every part's colour in the model file (:func:`~.views.colour_feature`)."""
    missing = [p for p in model.part_names if p not in model.part_colors]
    if missing:
        raise ImageGeometryError(f"model {model.name!r}: part {missing[0]!r} has no colour in part_colors; the image "
                                 f"factor needs every part's colour")
    return {p: colour_feature(np.round(np.array(c) * 255).astype(np.uint8).reshape(1, 1, 3))[0, 0]
            for p, c in model.part_colors.items()}


def palette_of(model: AssemblyModel) -> tuple[Array, dict[str, int]]:
    """The distinct colour features of the model's parts (P, 2), and each part's index in them."""
    features = part_features(model)
    palette = np.array(sorted({tuple(f) for f in features.values()}))
    return palette, {p: int(np.argmin(((palette - f) ** 2).sum(axis=1))) for p, f in features.items()}


@dataclass(frozen=True)
class Keyframe:
    """One keyframe's ``index`` in the video's keyframes (or a stream frame's in the stream),
    its ``segment`` (-1 for a stream frame), the stored ``frame`` it reads, its ``coarse`` and ``fine`` views and the coarse view's colour ``patches``."""

    index: int
    segment: int
    frame: int
    coarse: FrameView
    fine: FrameView
    patches: list[Patch]


class KeyframeReader:
    """Reads a video's keyframes for ``model``'s parts through the ``rgbd`` camera, at the
    ``search``'s two scales (module docstring)."""

    def __init__(self, model: AssemblyModel, rgbd: RGBDSettings, search: SearchSettings = SearchSettings(),
                 static_share: float = 0.9, static_stride: int = 2) -> None:
        self.search, self.static_share, self.static_stride = search, static_share, static_stride
        self.coarse = ImageCamera.from_settings(rgbd, search.coarse_scale)
        self.fine = ImageCamera.from_settings(rgbd, search.fine_scale)
        self.features = part_features(model)
        self.palette, self.part_palette = palette_of(model)
        self.brick_hues = sorted({colour_hue(c) for c in model.part_colors.values()})

    def static_masks(self, video, stored: Sequence[int] | None = None) -> dict[int, NDArray[np.bool_]]:  # noqa: ANN001
        """The video's static mask (:func:`~.views.static_mask` on every ``static_stride``-th
        of the ``stored`` frames, default all) at the coarse scale and, repeated, at the fine
        one; by scale."""
        stored = list(range(len(video.rgbd.frames)) if stored is None else stored)[::self.static_stride]
        try:
            coarse = static_mask(self.coarse, [video.rgbd.depth_m(i) for i in stored], self.static_share)
        except ImageGeometryError as error:
            raise ImageGeometryError(f"video {video.name!r}: {error}") from None
        factor = self.coarse.scale // self.fine.scale
        return {self.coarse.scale: coarse, self.fine.scale: np.kron(coarse, np.ones((factor, factor), dtype=bool))}

    def keyframes(self, video) -> Iterator[Keyframe]:  # noqa: ANN001 - a dataset Video
        """Every keyframe of ``video`` (a :class:`~factorasm.data.format.dataset.Video` with RGB-D
        frames and keyframes), in order."""
        if video.rgbd is None or not video.keyframes:
            raise ImageGeometryError(f"video {video.name!r} has no RGB-D frames or no keyframes to score")
        static = self.static_masks(video)
        for k in range(len(video.keyframes)):
            yield self.keyframe(video, k, static)

    def keyframe(self, video, k: int, static: dict[int, NDArray[np.bool_]]) -> Keyframe:  # noqa: ANN001
        """Keyframe ``k`` of ``video`` with the video's :meth:`static_masks` ``static``."""
        keyframe = video.keyframes[k]
        frame = int(np.argmin(np.abs(np.asarray(video.rgbd.timestamps, dtype=np.float64) - keyframe.timestamp)))
        return self.view(video, k, keyframe.segment, frame, static,
                         f"{video.name} keyframe {keyframe.segment} (stored frame {frame})")

    def stream(self, video) -> Iterator[Keyframe]:  # noqa: ANN001 - a dataset Video
        """Every stored frame of ``video`` that is not a keyframe (:func:`stream_frames`), in
        order, with the static mask of those frames alone; ``segment`` is -1 (not known)."""
        if video.rgbd is None:
            raise ImageGeometryError(f"video {video.name!r} has no RGB-D frames to score")
        frames = stream_frames(video)
        if not frames:
            raise ImageGeometryError(f"video {video.name!r}: every stored frame is a keyframe; the stream has none")
        static = self.static_masks(video, frames)
        for index, frame in enumerate(frames):
            yield self.view(video, index, -1, frame, static, f"{video.name} stored frame {frame}")

    def view(self, video, index: int, segment: int, frame: int, static: dict[int, NDArray[np.bool_]],  # noqa: ANN001
             where: str) -> Keyframe:
        """Stored frame ``frame`` of ``video`` read at both scales (``where`` names it in errors)."""
        rgb, depth = video.rgbd.rgb(frame), video.rgbd.depth_m(frame)
        coarse = prepare_view(self.coarse, rgb, depth, self.brick_hues, static[self.coarse.scale], where)
        fine = coarse if self.search.fine_scale == self.search.coarse_scale else \
            prepare_view(self.fine, rgb, depth, self.brick_hues, static[self.fine.scale], where)
        return Keyframe(index, segment, frame, coarse, fine, colour_patches(coarse, self.palette))


def stream_frames(video) -> list[int]:  # noqa: ANN001 - a dataset Video
    """The stored frames (indices into ``video.rgbd``) whose timestamp is no keyframe's."""
    marked = {k.timestamp for k in video.keyframes}
    return [i for i, stamp in enumerate(video.rgbd.timestamps) if stamp not in marked]
