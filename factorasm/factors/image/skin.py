"""The skin mask M(I_t) of the paper's registration score: pixels the hands cover.

Skin is told by its chrominance, after Chai and Ngan ("Face segmentation using skin-color map in
videophone applications", IEEE TCSVT 1999): a pixel is skin where, in ITU-R BT.601 YCbCr of its
8-bit sRGB values (``Y = 0.299 R + 0.587 G + 0.114 B``, ``Cb = 128 + 0.564 (B - Y)``,
``Cr = 128 + 0.713 (R - Y)``), ``77 <= Cb <= 127`` and ``133 <= Cr <= 173``. The paper's four
brick colours fall outside it (LDraw's Red has Cr about 217, Yellow Cb about 47, Blue and Green
Cb or Cr far off); a wooden table does not, so the table is removed by depth, not by this mask.
The mask is then grown by ``grow`` pixels (a square dilation), since the hands' edges blend with
what lies beside them.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from factorasm.factors.image.bricks import ImageGeometryError

CB_RANGE = (77.0, 127.0)
CR_RANGE = (133.0, 173.0)


def skin_mask(rgb: NDArray[np.uint8], grow: int = 1) -> NDArray[np.bool_]:
    """(H, W) True where the (H, W, 3) uint8 RGB image shows skin, grown by ``grow`` >= 0 pixels."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ImageGeometryError(f"skin_mask takes an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    if isinstance(grow, bool) or not isinstance(grow, int) or grow < 0:
        raise ImageGeometryError(f"skin mask grow must be an integer >= 0, got {grow!r}")
    r, g, b = (rgb[..., k].astype(np.float64) for k in range(3))
    y = 0.299 * r + 0.587 * g + 0.114 * b
    cb, cr = 128 + 0.564 * (b - y), 128 + 0.713 * (r - y)
    mask = (cb >= CB_RANGE[0]) & (cb <= CB_RANGE[1]) & (cr >= CR_RANGE[0]) & (cr <= CR_RANGE[1])
    if grow:
        mask = cv2.dilate(mask.astype(np.uint8), np.ones((2 * grow + 1, 2 * grow + 1), np.uint8)).astype(bool)
    return mask
