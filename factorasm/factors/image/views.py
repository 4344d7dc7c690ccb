"""A frame as the registration sees it: depth, colour features and masks at one camera scale.

:func:`prepare_view` turns a stored RGB-D frame (``rgb`` (H, W, 3) uint8, ``depth`` (H, W) metres,
0 = no reading) into a :class:`FrameView` at the camera's scale ``s``:

- **Reduction.** Each coarse pixel is the mean of its ``s x s`` block (the camera's convention,
  :mod:`.camera`); its depth is the mean of the block's readings, or 0 where fewer than half of
  them read.
- **Colour feature.** ``f = min(S / S0, 1) (cos H, sin H)``, with HSV hue ``H`` and saturation
  ``S`` of the block's mean colour and ``S0 = 0.4``. It ignores brightness: the twin's bricks in a
  hand, closer to the lights, read up to twice as bright and half as saturated as on the table
  (a red 2x4: (240, 159, 157) held, (162, 40, 34) in the basket), while their hue moves a few
  degrees. The paper's residual is on raw RGB; this feature is the factor's choice for lit scenes.
- **Masks.** ``valid``: a depth reading, no skin above the table (:func:`~.skin.skin_mask`
  knowing the brick hues; the wooden table is skin-coloured, and no hand lies flatter than the
  table margin) and outside ``static`` (the basket and anything else that stays put, :func:`static_mask`).
  ``foreground``: valid and above the table.
- **The table.** The plane fitted to the frame (:func:`~.table.fit_table`), its depth along each
  pixel's ray (``table_depth``), its median colour feature over the pixels that lie on it
  (``table_feature``), and the table frame ``T_camera_table``: origin the camera centre's foot
  on the plane, z the plane's normal towards the camera, x the camera's x projected onto it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from factorasm.factors.image.bricks import ImageGeometryError
from factorasm.factors.image.camera import ImageCamera
from factorasm.factors.image.skin import check_rgb, grown, hue_saturation, skin_mask
from factorasm.factors.image.table import TablePlane, above_table, fit_table

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]
SATURATION_SCALE = 0.4
"""``S0`` of the colour feature (module docstring)."""


def colour_feature(rgb: NDArray[np.uint8]) -> Array:
    """(H, W, 2) colour features ``min(S / S0, 1) (cos H, sin H)`` of an (H, W, 3) uint8 image."""
    hue, saturation = hue_saturation(rgb)
    weight = np.minimum(saturation / SATURATION_SCALE, 1.0)
    angle = np.radians(hue)
    return np.stack([weight * np.cos(angle), weight * np.sin(angle)], axis=-1)


def reduce_rgb(rgb: NDArray[np.uint8], scale: int) -> NDArray[np.uint8]:
    """(H / s, W / s, 3) block means of an (H, W, 3) uint8 image, rounded."""
    if scale == 1:
        return rgb
    h, w, _ = rgb.shape
    blocks = rgb.reshape(h // scale, scale, w // scale, scale, 3).astype(np.float64).mean(axis=(1, 3))
    return np.round(blocks).astype(np.uint8)


def reduce_depth(depth: Array, scale: int) -> Array:
    """(H / s, W / s) means of each block's depth readings (> 0); 0 where fewer than half read."""
    if scale == 1:
        return depth
    h, w = depth.shape
    blocks = depth.reshape(h // scale, scale, w // scale, scale)
    read = blocks > 0
    count = read.sum(axis=(1, 3))
    total = np.where(read, blocks, 0.0).sum(axis=(1, 3))
    return np.where(count * 2 >= scale * scale, total / np.maximum(count, 1), 0.0)


def check_frame(camera: ImageCamera, rgb: NDArray[np.uint8], depth: Array, where: str) -> Array:
    """The depth as float64 metres, after checking both images fit ``camera`` at full resolution;
    errors name ``where`` (the frame)."""
    check_rgb(rgb, f"{where}: the RGB frame")
    depth = np.asarray(depth)
    expected = (camera.height, camera.width)
    for name, shape in (("RGB", rgb.shape[:2]), ("depth", depth.shape)):
        if tuple(shape) != expected:
            raise ImageGeometryError(f"{where}: the {name} frame is {shape[1] if len(shape) > 1 else '?'}x{shape[0]} "
                                     f"pixels; the dataset's camera is {camera.width}x{camera.height}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ImageGeometryError(f"{where}: the depth frame must be in metres (floating point), got {depth.dtype}")
    depth = depth.astype(np.float64)
    if not np.isfinite(depth).all() or (depth < 0).any():
        raise ImageGeometryError(f"{where}: the depth frame holds NaN, infinite or negative readings; 0 means none")
    if not (depth > 0).any():
        raise ImageGeometryError(f"{where}: the depth frame has no reading anywhere")
    return depth


def static_mask(camera: ImageCamera, depths: Iterable[Array], share: float = 0.9, grow: int = 2,
                seed: int = 0) -> Mask:
    """(rows, columns) pixels at ``camera``'s scale that are above the table in at least
    ``share`` of the (full-resolution) ``depths`` of one video (frames where no table is found
    are left out): the basket and whatever else stays
    put all along (a model to copy, a box). Each such region's holes are filled (the basket's
    inside, emptied as the bricks leave it) and it is grown by ``grow`` pixels."""
    counts, frames = np.zeros(camera.shape), 0
    for frame, depth in enumerate(depths):
        reduced = reduce_depth(np.asarray(depth, dtype=np.float64), camera.scale)
        try:
            table = fit_table(camera, reduced, seed=seed + frame, trials=60)
        except ImageGeometryError:
            continue  # a frame without a table in view says nothing of what stays put
        counts += above_table(camera, reduced, table)
        frames += 1
    if frames == 0:
        raise ImageGeometryError("the static mask needs at least one depth frame with the table in view; none has")
    mask = (counts >= share * frames).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    filled = cv2.drawContours(np.zeros_like(mask), contours, -1, 1, thickness=cv2.FILLED)
    return grown(filled.astype(bool), grow)


def table_frame(table: TablePlane) -> Array:
    """(4, 4) ``T_camera_table`` of a table plane (module docstring)."""
    z = table.normal
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    frame = np.eye(4)
    frame[:3, 0], frame[:3, 1], frame[:3, 2], frame[:3, 3] = x, np.cross(z, x), z, table.offset * z
    return frame


@dataclass(frozen=True)
class FrameView:
    """One frame at ``camera``'s scale (module docstring): ``depth`` (rows, columns) metres,
    ``feature`` (rows, columns, 2), ``valid`` and ``foreground`` masks, ``near_hand`` (skin
    above the table grown by ``hand_reach`` full-resolution pixels: where a held component can
    be), the ``table`` plane, ``table_depth`` (rows, columns), ``table_feature`` (2,),
    ``T_camera_table`` (4, 4) and ``occluder_depth`` (rows, columns), the depth of bricks already
    found in front (``inf`` where none; None: no such map, as for the template route)."""

    camera: ImageCamera
    depth: Array
    feature: Array
    valid: Mask
    foreground: Mask
    near_hand: Mask
    table: TablePlane
    table_depth: Array
    table_feature: Array
    T_camera_table: Array
    occluder_depth: Array | None = None


def prepare_view(camera: ImageCamera, rgb: NDArray[np.uint8], depth: Array, brick_hues: Sequence[float],
                 static: Mask | None = None, where: str = "frame", seed: int = 0, hand_reach: int = 4) -> FrameView:
    """The :class:`FrameView` of a full-resolution frame at ``camera``'s scale; ``static`` (at
    that scale) is left out of ``valid``; errors name ``where``."""
    depth = reduce_depth(check_frame(camera, rgb, depth, where), camera.scale)
    rgb = reduce_rgb(rgb, camera.scale)
    if static is not None and static.shape != camera.shape:
        raise ImageGeometryError(f"{where}: a static mask of shape {static.shape}; the camera at scale "
                                 f"{camera.scale} has {camera.shape}")
    try:
        table = fit_table(camera, depth, seed=seed)
    except ImageGeometryError as error:
        raise ImageGeometryError(f"{where}: {error}") from None
    above = above_table(camera, depth, table)
    hand = skin_mask(rgb, grow=1, brick_hues=brick_hues) & grown(above, 1)
    valid = (depth > 0) & ~hand
    if static is not None:
        valid &= ~static
    feature = colour_feature(rgb)
    rays = camera.rays()
    with np.errstate(divide="ignore"):
        along = table.offset / (rays @ table.normal)  # the ray's distance to the plane
    table_depth = np.where(along > 0, along * rays[..., 2], 0.0)
    on_table = valid & (np.abs(depth - table_depth) < 0.003)
    table_feature = np.median(feature[on_table], axis=0) if on_table.any() else np.zeros(2)
    foreground = valid & above
    near_hand = grown(hand, max(1, hand_reach // camera.scale))
    return FrameView(camera, depth, feature, valid, foreground, near_hand, table, table_depth, table_feature,
                     table_frame(table))
