"""What the overhead PrimeSense Carmine records of an ideal frame: structured-light depth and 8-bit RGB.

:func:`sense` turns a :class:`~factorasm.twins.blocks.rgbd.RenderedFrame` (noise-free,
already lens-distorted) into the sensor's two images. Depth and colour are registered (the
Carmine registers depth to colour on board), so both use the frame's pixel grid.

Depth, in the order applied:

- **Projector shadows.** The IR projector sits ``b = baseline_m`` along the camera's +x axis;
  a surface point the projector cannot see carries no pattern and reads 0. Camera and projector
  differ by a translation along x, so in the undistorted (rectified) image a point at column
  ``u`` and depth ``z`` lies at projector column ``u_p = u - f b / z`` on the same row, and it is
  hidden exactly when some point to its right on that row has a smaller ``u_p`` (the ray from
  the projector passes behind that point first). The depth map is resampled (nearest) onto the
  rectified grid, the test is a running minimum of ``u_p`` along each row from the right, and
  the mask is sampled back. Triangulation geometry as in Khoshelham & Elberink, "Accuracy and
  resolution of Kinect depth data for indoor mapping applications", Sensors 12 (2012) 1437, and
  Smisek, Jancosek & Pajdla, "3D with Kinect", ICCV Workshops 2011.
- **Dropout** (no reading) with probability ``1 - (1 - p_edge)(1 - p_dark)(1 - p_specular)``:
  at depth discontinuities, where the depth in the ``(2 r + 1)^2`` neighbourhood spans more than
  ``edge_jump_m`` (the matcher's correlation window straddles two surfaces),
  ``p_edge = edge_dropout``; on dark surfaces ``p_dark = dark_dropout max(0, 1 - Y / dark_luminance)``
  with ``Y`` the frame's linear luminance (a stand-in for IR albedo); on glossy bricks
  (instance >= 0) ``p_specular = specular_dropout cos(theta)^specular_exponent``, ``theta``
  between the normal and the direction back to camera and projector (a mirror reflection of the
  pattern saturates the IR camera). Mallick, Das & Majumdar, "Characterizations of noise in
  Kinect depth images: a review", IEEE Sensors Journal 14 (2014) 1731, survey these holes.
- **Disparity noise and quantisation.** The sensor measures disparity ``d = f b / z`` (``f`` the IR
  camera's focal length ``ir_focal_px``, ``b`` the baseline) to ``disparity_step_px`` (Konolige & Mihelich, "Technical description of
  Kinect calibration", ROS wiki 2011); Gaussian noise of ``disparity_noise_px`` is added and the
  result rounded to the step, so depth takes the values ``f b / (k step)``, ``k`` integer,
  spaced ``dz = z^2 step / (f b)``, and its random error grows as ``z^2`` (Khoshelham &
  Elberink 2012). Readings outside ``[min_depth_m, max_depth_m]`` are 0. Output: uint16
  millimetres (rounded), 0 = no reading.

RGB: exposure falls off radially as ``1 - vignetting rho^2`` (``rho`` the distance from the
principal point relative to the farthest corner); the sensor adds Gaussian noise of variance
``rgb_noise_std^2 + rgb_shot_noise * signal`` (read plus shot noise, linear units); the camera's
processing then applies a frame gain ``1 + gain_std N`` and per-channel white-balance gains
``1 + white_balance_std N``, clips to [0, 1] (an 8-bit sensor saturates), sRGB-encodes
(IEC 61966-2-1) and rounds to uint8.

Random draws come from the ``rng`` passed in, in a fixed order: the four gains, the RGB noise,
the dropout uniforms, the disparity noise. Gaussian variates are drawn by inverse transform
sampling from a table of 2^16 normal quantiles (truncated at +-4.3 sigma); the sRGB encoding
uses a 2^20-entry table (equal to exact rounding except within 2^-20 of a rounding threshold).
The per-pixel work runs in compiled loops (numba, cached on disk: the first call in a fresh
environment compiles them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numba
import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtri

from factorasm.twins.blocks.rgbd import RenderedFrame, RGBDCamera, pixel_rays

Array = NDArray[np.float64]

_QUANTILES = ndtri((np.arange(2**16) + 0.5) / 2**16).astype(np.float32)
"""Normal quantiles at the centres of 2^16 equal-probability bins: a uniform uint16 indexes a N(0, 1) draw."""


@dataclass(frozen=True)
class SensorEffects:
    """Knobs of the Carmine's depth and colour sensors (see the module docstring for the model)."""

    baseline_m: float = 0.075
    """Projector-to-IR-camera baseline: about 7.5 cm on PrimeSense devices (Konolige & Mihelich 2011)."""
    disparity_step_px: float = 1 / 8
    """Disparity resolution: the matcher interpolates to 1/8 pixel (Konolige & Mihelich 2011)."""
    ir_focal_px: float = 575.0
    """Focal length of the IR camera the disparity is measured in: PrimeSense matches on the 640x480
    IR image (f about 575 px, Konolige & Mihelich 2011), not on the 320x240 depth map it outputs,
    so the depth step at the table is z^2 / (8 f b) = 1.1 mm."""
    disparity_noise_px: float = 0.06
    """Disparity noise in IR pixels: sigma_z = z^2 0.06 / (f b) is 3.5 cm at 5 m, the ~4 cm Khoshelham &
    Elberink (2012) measured at the maximum range, and 0.5 mm at the table (0.606 m)."""
    min_depth_m: float = 0.35
    """Nearest reading: the short-range Carmine 1.09's 0.35 m (PrimeSense data sheet)."""
    max_depth_m: float = 1.4
    """Farthest reading: the Carmine 1.09's 1.4 m (PrimeSense data sheet)."""
    edge_jump_m: float = 0.015
    """Depth span within a neighbourhood that makes it a discontinuity (a brick on the table spans 19 mm)."""
    edge_radius_px: int = 1
    """Half-size of that neighbourhood (3 x 3 at 1)."""
    edge_dropout: float = 0.5
    """Chance of no reading at a discontinuity (assumption: edges read about half the time)."""
    dark_luminance: float = 0.02
    """Linear luminance below which readings start to fail (assumption: weak IR return of dark surfaces)."""
    dark_dropout: float = 0.6
    """Chance of no reading on a black surface (assumption)."""
    specular_dropout: float = 0.05
    """Chance of no reading where a glossy brick mirrors the projector into the camera (assumption)."""
    specular_exponent: float = 200.0
    """Sharpness of the mirror condition: the chance halves 4.8 degrees off it (assumption)."""
    rgb_noise_std: float = 0.003
    """Read noise (linear units): about 1 level of 8-bit sRGB in mid grey (assumption)."""
    rgb_shot_noise: float = 1e-4
    """Shot-noise variance per unit linear signal: with the read noise ~1.3 levels in mid grey (assumption)."""
    gain_std: float = 0.02
    """Frame-to-frame auto-exposure gain jitter (assumption)."""
    white_balance_std: float = 0.01
    """Per-channel auto-white-balance jitter (assumption)."""
    vignetting: float = 0.1
    """Relative fall-off of exposure at the image corners (assumption)."""


def sense(frame: RenderedFrame, camera: RGBDCamera, effects: SensorEffects,
          rng: np.random.Generator) -> tuple[NDArray[np.uint8], NDArray[np.uint16]]:
    """The sensor's images of ``frame``: RGB (H, W, 3) uint8 sRGB and depth (H, W) uint16 mm (0 = no reading)."""
    gains = (1 + effects.gain_std * rng.standard_normal()) * (1 + effects.white_balance_std * rng.standard_normal(3))
    rgb = _rgb_kernel(frame.rgb, _vignette(camera, effects.vignetting), gains, effects.rgb_noise_std**2,
                      effects.rgb_shot_noise, rng.integers(0, 2**16, size=frame.rgb.shape, dtype=np.uint16),
                      _QUANTILES, _srgb_table())
    uniforms = rng.random(frame.depth_m.shape, dtype=np.float32)
    draws = rng.integers(0, 2**16, size=frame.depth_m.shape, dtype=np.uint16)
    depth = _depth_kernel(
        frame.depth_m, frame.rgb, frame.normal, frame.instance, _towards_camera(camera),
        projector_shadow(frame.depth_m, camera, effects.baseline_m), uniforms, draws, _QUANTILES,
        np.array([effects.ir_focal_px * effects.baseline_m, effects.disparity_step_px, effects.disparity_noise_px,
                  effects.min_depth_m, effects.max_depth_m, effects.edge_jump_m, effects.edge_dropout,
                  effects.dark_luminance, effects.dark_dropout, effects.specular_dropout,
                  effects.specular_exponent]),
        effects.edge_radius_px)
    return rgb, depth


@numba.njit(cache=True)
def _rgb_kernel(rgb: Array, vignette: Array, gains: Array, read_variance: float, shot: float,
                draws: NDArray[np.uint16], quantiles: NDArray[np.float32], table: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(H, W, 3) uint8: ``table[rint(clip(g_c (s + sqrt(read + shot max(s, 0)) N), 0, 1) (T - 1))]``
    with ``s = rgb vignette`` and ``N = quantiles[draws]``."""
    height, width, _ = rgb.shape
    top = table.size - 1
    out = np.empty((height, width, 3), dtype=np.uint8)
    for i in range(height):
        for j in range(width):
            for c in range(3):
                signal = rgb[i, j, c] * vignette[i, j]
                noisy = signal + math.sqrt(read_variance + shot * max(signal, 0.0)) * quantiles[draws[i, j, c]]
                out[i, j, c] = table[int(min(max(gains[c] * noisy, 0.0), 1.0) * top + 0.5)]
    return out


@numba.njit(cache=True)
def _depth_kernel(z: Array, rgb: Array, normal: Array, instance: NDArray[np.int32], towards: Array,
                  shadow: NDArray[np.bool_], uniforms: NDArray[np.float32], draws: NDArray[np.uint16],
                  quantiles: NDArray[np.float32], knobs: Array, radius: int) -> NDArray[np.uint16]:
    """(H, W) uint16 mm: each pixel's dropout chance (module docstring) against its uniform, then its
    disparity ``f b / z`` plus noise, rounded to the step, back to depth, range-checked.
    ``knobs`` = (f b, step, noise, min, max, edge jump, edge dropout, dark luminance, dark dropout,
    specular dropout, specular exponent)."""
    focal_baseline, step, noise, nearest, farthest = knobs[0], knobs[1], knobs[2], knobs[3], knobs[4]
    jump, p_edge, dark, p_dark, p_specular, exponent = knobs[5], knobs[6], knobs[7], knobs[8], knobs[9], knobs[10]
    height, width = z.shape
    out = np.zeros((height, width), dtype=np.uint16)
    for i in range(height):
        for j in range(width):
            if z[i, j] <= 0.0 or shadow[i, j]:
                continue
            low, high = z[i, j], z[i, j]
            for k in range(max(i - radius, 0), min(i + radius + 1, height)):
                for m in range(max(j - radius, 0), min(j + radius + 1, width)):
                    low, high = min(low, z[k, m]), max(high, z[k, m])
            keep = 1.0 - p_edge if high - low > jump else 1.0
            luminance = 0.2126 * rgb[i, j, 0] + 0.7152 * rgb[i, j, 1] + 0.0722 * rgb[i, j, 2]
            keep *= 1.0 - p_dark * min(max(1.0 - luminance / dark, 0.0), 1.0)
            if instance[i, j] >= 0:
                cosine = normal[i, j, 0] * towards[i, j, 0] + normal[i, j, 1] * towards[i, j, 1] \
                    + normal[i, j, 2] * towards[i, j, 2]
                keep *= 1.0 - p_specular * min(max(cosine, 0.0), 1.0) ** exponent
            if uniforms[i, j] < 1.0 - keep:
                continue
            level = round((focal_baseline / z[i, j] + noise * quantiles[draws[i, j]]) / step)
            if level < 1:
                continue
            sensed = focal_baseline / (level * step)
            if nearest <= sensed <= farthest:
                out[i, j] = round(sensed * 1000.0)
    return out


@lru_cache(maxsize=1)
def _srgb_table() -> NDArray[np.uint8]:
    """uint8 sRGB code of each linear value ``k / (2^20 - 1)``: ``rint(255 encode(c))``, IEC 61966-2-1."""
    c = np.arange(2**20) / (2**20 - 1)
    encoded = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
    return np.rint(255 * encoded).astype(np.uint8)


@lru_cache(maxsize=8)
def _vignette(camera: RGBDCamera, strength: float) -> Array:
    """(H, W) exposure factor ``1 - strength rho^2``, ``rho`` the normalised radius relative to the
    farthest corner (cached per camera object)."""
    u, v = np.meshgrid((np.arange(camera.width) - camera.cx) / camera.fx, (np.arange(camera.height) - camera.cy) / camera.fy)
    radius2 = u**2 + v**2
    return 1 - strength * radius2 / radius2.max()


@lru_cache(maxsize=8)
def _towards_camera(camera: RGBDCamera) -> Array:
    """(H, W, 3) unit camera-frame vectors from each pixel's surface point back to the camera,
    ``-(x, y, 1) / |(x, y, 1)|`` (cached per camera object)."""
    rays = pixel_rays(camera)
    directions = np.concatenate([rays, np.ones(rays.shape[:2] + (1,))], -1)
    return -directions / np.linalg.norm(directions, axis=-1, keepdims=True)


def projector_shadow(depth_m: Array, camera: RGBDCamera, baseline_m: float) -> NDArray[np.bool_]:
    """(H, W) mask of the pixels whose surface point the projector, ``baseline_m`` (> 0) along the
    camera's +x axis, cannot see: on the rectified grid, ``u_p = u - fx b / z`` exceeds the minimum
    of ``u_p`` over the columns to its right (module docstring). Pixels without depth cast nothing."""
    grid = _rectified_grid(camera)
    hidden = _shadow_kernel(depth_m.ravel(), grid.from_image, grid.columns, camera.fx * baseline_m)
    return hidden.ravel()[grid.to_image].reshape(depth_m.shape)


@numba.njit(cache=True)
def _shadow_kernel(depth: Array, from_image: NDArray[np.intp], columns: Array, focal_baseline: float) -> NDArray[np.bool_]:
    """(Hr, Wr) hidden cells: per row, from the right, ``u_p > min(u_p of the cells to the right)``.
    ``from_image`` (Hr, Wr) indexes ``depth`` (H W,), -1 for none."""
    rows, cols = from_image.shape
    hidden = np.zeros((rows, cols), dtype=np.bool_)
    for i in range(rows):
        running = np.inf
        for j in range(cols - 1, -1, -1):
            k = from_image[i, j]
            if k < 0 or depth[k] <= 0.0:
                continue
            projector_column = columns[j] - focal_baseline / depth[k]
            hidden[i, j] = projector_column > running
            running = min(running, projector_column)
    return hidden


@dataclass(frozen=True)
class _RectifiedGrid:
    """The undistorted pixel grid covering the image: ``columns`` (Wr,) its pixel columns ``u``;
    ``from_image`` (Hr, Wr) flat index of the image pixel nearest to each cell (-1 when none);
    ``to_image`` (H W,) flat index of the cell nearest to each image pixel's ray."""

    columns: Array
    from_image: NDArray[np.intp]
    to_image: NDArray[np.intp]


@lru_cache(maxsize=8)
def _rectified_grid(camera: RGBDCamera) -> _RectifiedGrid:
    """The grid of ``camera`` (cached per camera object)."""
    rays = pixel_rays(camera)
    u, v = camera.fx * rays[..., 0] + camera.cx, camera.fy * rays[..., 1] + camera.cy
    u0, v0 = int(np.floor(u.min())), int(np.floor(v.min()))
    rows, cols = int(np.ceil(v.max())) - v0 + 1, int(np.ceil(u.max())) - u0 + 1
    to_image = ((np.rint(v) - v0) * cols + np.rint(u) - u0).astype(np.intp).ravel()
    gu, gv = np.meshgrid(np.arange(cols) + u0, np.arange(rows) + v0)
    normalised = np.stack([(gu - camera.cx) / camera.fx, (gv - camera.cy) / camera.fy, np.ones(gu.shape)], -1)
    pixels, _ = cv2.projectPoints(normalised.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.matrix(),
                                  np.asarray(camera.distortion))
    iu, iv = np.rint(pixels[:, 0, 0]).astype(np.intp), np.rint(pixels[:, 0, 1]).astype(np.intp)
    inside = (iu >= 0) & (iu < camera.width) & (iv >= 0) & (iv < camera.height)
    from_image = np.where(inside, iv * camera.width + iu, -1).reshape(rows, cols)
    return _RectifiedGrid((np.arange(cols) + u0).astype(np.float64), from_image, to_image)
