"""The skin mask M(I_t) of the paper's registration score: pixels the hands cover.

Skin is told by its chrominance, after Chai and Ngan ("Face segmentation using skin-color map in
videophone applications", IEEE TCSVT 1999): a pixel is skin where, in ITU-R BT.601 YCbCr of its
8-bit sRGB values (``Y = 0.299 R + 0.587 G + 0.114 B``, ``Cb = 128 + 0.564 (B - Y)``,
``Cr = 128 + 0.713 (R - Y)``), ``77 <= Cb <= 127`` and ``133 <= Cr <= 173``.

The box is wide: red and yellow plastic in shade or highlight falls in it (on the blocks twin of
seed 2, 21% of red and 31% of yellow brick pixels). The mask therefore knows the bricks: skin's
hue must also lie in the gap between the two brick hues that enclose the box's own hue (27.4
degrees, the HSV hue of its centre Cb = 102, Cr = 153 at Y = 128), ``hue_margin_deg`` inside
each (:func:`skin_band`). Highlights push a brick's hue away from skin (a lit yellow reads 58
degrees against its 48, a lit red 1 against 6), so the band cuts them cleanly. The margin was
chosen on the seed-2 twin, which no reported figure comes from: at 6 degrees the mask keeps 83%
of the hands' pixels (86% in the box alone) and takes 2.7% of the bricks' (14.8% in the box
alone; 6.8% with no margin).

A wooden table falls in the box too, so the table is removed by depth, not by this mask. The
mask is then grown by ``grow`` pixels (a square dilation), since the hands' edges blend with what
lies beside them.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from factorasm.factors.image.bricks import ImageGeometryError

CB_RANGE = (77.0, 127.0)
CR_RANGE = (133.0, 173.0)
BOX_HUE_DEG = 27.4
"""The HSV hue of the Chai-Ngan box's centre (module docstring)."""
HUE_MARGIN_DEG = 6.0


def check_rgb(rgb: NDArray[np.uint8], what: str = "an RGB image") -> NDArray[np.uint8]:
    """``rgb`` itself, after checking it is an (H, W, 3) uint8 array (:class:`ImageGeometryError`)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ImageGeometryError(f"{what} must be an (H, W, 3) uint8 RGB array, got shape {rgb.shape} {rgb.dtype}")
    return rgb


def hue_saturation(rgb: NDArray[np.uint8]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """HSV hue (degrees in [0, 360)) and saturation (``(max - min) / max`` in [0, 1]) of each
    pixel of an (H, W, 3) uint8 RGB image, each (H, W)."""
    hsv = cv2.cvtColor(check_rgb(rgb), cv2.COLOR_RGB2HSV_FULL).astype(np.float64)
    return hsv[..., 0] * (360.0 / 256.0), hsv[..., 1] / 255.0


def colour_hue(colour: Sequence[float]) -> float:
    """The HSV hue (degrees) of an sRGB colour with components in [0, 1]."""
    pixel = np.clip(np.round(np.asarray(colour, dtype=np.float64) * 255), 0, 255).astype(np.uint8)
    return float(hue_saturation(pixel.reshape(1, 1, 3))[0][0, 0])


def skin_band(brick_hues: Sequence[float], margin_deg: float = HUE_MARGIN_DEG) -> tuple[float, float]:
    """(low, high) degrees, ``low < high`` possibly beyond [0, 360): the hues between the brick
    hues that enclose :data:`BOX_HUE_DEG`, ``margin_deg`` inside each (module docstring)."""
    hues = np.mod(np.asarray(brick_hues, dtype=np.float64), 360.0)
    below = hues[hues <= BOX_HUE_DEG]
    above = hues[hues > BOX_HUE_DEG]
    low = below.max() if len(below) else hues.max() - 360.0
    high = above.min() if len(above) else hues.min() + 360.0
    if not (np.isfinite(margin_deg) and margin_deg >= 0) or high - low <= 2 * margin_deg:
        raise ImageGeometryError(f"no skin hue is left between the brick hues {low:.1f} and {high:.1f} degrees "
                                 f"with a margin of {margin_deg!r} degrees")
    return float(low + margin_deg), float(high - margin_deg)


def skin_mask(rgb: NDArray[np.uint8], grow: int = 1, brick_hues: Sequence[float] = (),
              hue_margin_deg: float = HUE_MARGIN_DEG) -> NDArray[np.bool_]:
    """(H, W) True where the (H, W, 3) uint8 RGB image shows skin, grown by ``grow`` >= 0 pixels;
    with ``brick_hues`` (degrees), only hues in their :func:`skin_band` (module docstring)."""
    rgb = check_rgb(rgb, "the skin mask's image")
    if isinstance(grow, bool) or not isinstance(grow, int) or grow < 0:
        raise ImageGeometryError(f"skin mask grow must be an integer >= 0, got {grow!r}")
    r, g, b = (rgb[..., k].astype(np.float64) for k in range(3))
    y = 0.299 * r + 0.587 * g + 0.114 * b
    cb, cr = 128 + 0.564 * (b - y), 128 + 0.713 * (r - y)
    mask = (cb >= CB_RANGE[0]) & (cb <= CB_RANGE[1]) & (cr >= CR_RANGE[0]) & (cr <= CR_RANGE[1])
    if len(brick_hues):
        low, high = skin_band(brick_hues, hue_margin_deg)
        hue = hue_saturation(rgb)[0]
        mask &= (((hue - low) % 360.0) <= high - low)
    return grown(mask, grow)


def grown(mask: NDArray[np.bool_], pixels: int) -> NDArray[np.bool_]:
    """``mask`` dilated by a square of side ``2 pixels + 1`` (itself for 0)."""
    if pixels == 0:
        return mask
    return cv2.dilate(mask.astype(np.uint8), np.ones((2 * pixels + 1, 2 * pixels + 1), np.uint8)).astype(bool)
