"""Per-pair inputs of the connection classifier, at the classifier's rate.

From the blocks on one clock (:class:`~factorasm.factors.imu.signals.ImuSignals`, the IMU's
rate ``r``), the classifier reads every pair ``(i, j)`` at ``rate_hz = r / m`` for a whole
number ``m`` (:func:`pair_features`): each output sample is the mean of ``m`` consecutive
input samples (a block average, the anti-aliasing of a decimation by ``m``), and is valid only
where all ``m`` were valid for both blocks. Two kinds of input (``inputs``):

- ``"magnitudes"`` (the paper's, Sec. V-B "Inertial features"): the angular speeds ``|w_i|``
  and ``|w_j|`` (rad/s), averaged as magnitudes. Rotation-invariant: no relative orientation
  is needed, but two blocks turning at one speed about different axes look connected.
- ``"relative"``: those two, plus what a rigid link predicts once the relative orientation is
  known. Blocks on one body satisfy ``w_i = R w_j`` and, away from lever-arm terms,
  ``a_i = R a_j``, with ``R = R_i_j`` constant. Over a centred window of ``window_s`` the
  rotation best aligning the pair's vectors, ``R^ = argmin_R sum_k |u_i,k - R u_j,k|^2``
  over gyroscope and gravity-scaled accelerometer vectors, is Kabsch's (Kabsch, Acta Cryst.
  1976: the SVD of the cross-covariance, a reflection corrected), and the inputs add the
  residuals ``|w_i - R^ w_j|`` (rad/s) and ``|a_i - R^ a_j| / g`` at the sample.

Zero where invalid (the mask says so). Shapes: ``inputs`` (P, C, G), ``valid`` (P, G).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.factors.imu.signals import ImuSignalError, ImuSignals

Array = NDArray[np.float64]
INPUT_KINDS = {"magnitudes": 2, "relative": 4}
"""Each kind of input and its channel count C."""
GRAVITY_M_S2 = 9.80665
"""Standard gravity, the accelerometer's unit here."""


@dataclass(frozen=True)
class FeatureSpec:
    """What the classifier reads: ``inputs`` (a key of :data:`INPUT_KINDS`) at ``rate_hz``;
    ``window_s`` the relative inputs' alignment window."""

    inputs: str = "magnitudes"
    rate_hz: float = 5.0
    window_s: float = 2.0

    def __post_init__(self) -> None:
        if self.inputs not in INPUT_KINDS:
            raise ImuSignalError(f"IMU inputs must be one of {', '.join(map(repr, INPUT_KINDS))}, got {self.inputs!r}")
        for name in ("rate_hz", "window_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ImuSignalError(f"IMU {name} must be a finite number > 0, got {value!r}")

    @property
    def channels(self) -> int:
        """C, the classifier's input channels."""
        return INPUT_KINDS[self.inputs]

    def decimation(self, imu_rate_hz: float) -> int:
        """``m = imu_rate_hz / rate_hz``, which must be a whole number >= 1."""
        m = imu_rate_hz / self.rate_hz
        if m < 1 - 1e-9 or abs(m - round(m)) > 1e-6:
            raise ImuSignalError(f"the classifier's rate {self.rate_hz} Hz must divide the IMU rate {imu_rate_hz} Hz "
                                 f"a whole number of times")
        return int(round(m))


@dataclass(frozen=True)
class PairFeatures:
    """A video's classifier inputs: ``pairs`` (P,), sample ``times`` (G,) s, ``inputs``
    (P, C, G) float32, ``valid`` (P, G)."""

    pairs: tuple[tuple[str, str], ...]
    times: Array
    inputs: NDArray[np.float32]
    valid: NDArray[np.bool_]


@dataclass(frozen=True)
class LabelledPairs:
    """One video's classifier inputs with their truth (P, G), ``name`` for messages."""

    name: str
    features: PairFeatures
    truth: NDArray[np.bool_]

    def __post_init__(self) -> None:
        if self.truth.shape != self.features.valid.shape:
            raise ImuSignalError(f"video '{self.name}': truth {self.truth.shape} and features "
                                 f"{self.features.valid.shape} differ in shape")


def pair_features(signals: ImuSignals, pairs: Sequence[tuple[str, str]], spec: FeatureSpec) -> PairFeatures:
    """The inputs of every pair at ``spec.rate_hz`` (module docstring)."""
    period = float(np.median(np.diff(signals.times))) if len(signals.times) > 1 else np.nan
    if not np.isfinite(period) or period <= 0:
        raise ImuSignalError("the IMU clock needs at least two samples")
    m = spec.decimation(round(1.0 / period, 6))
    count = len(signals.times) // m
    if count < 1:
        raise ImuSignalError(f"the recording ({len(signals.times)} IMU samples) is shorter than one classifier sample "
                             f"({m} IMU samples)")

    def blocks(values: np.ndarray) -> np.ndarray:  # (..., G_imu, ...) on axis 1 -> (..., count, m, ...)
        return values[:, : count * m].reshape(values.shape[0], count, m, *values.shape[2:])

    times = signals.times[: count * m].reshape(count, m).mean(axis=1)
    speed = blocks(np.linalg.norm(signals.gyro, axis=-1)).mean(axis=2)  # (N, count)
    valid = blocks(signals.valid).all(axis=2)
    gyro, accel = blocks(signals.gyro).mean(axis=2), blocks(signals.accel).mean(axis=2) / GRAVITY_M_S2
    half = max(1, int(round(spec.window_s * spec.rate_hz / 2)))
    inputs = np.zeros((len(pairs), spec.channels, count), dtype=np.float32)
    masks = np.zeros((len(pairs), count), dtype=bool)
    for p, (a, b) in enumerate(pairs):
        i, j = signals.index(a), signals.index(b)
        if i == j:
            raise ImuSignalError(f"a pair needs two blocks, got '{a}' twice")
        mask = valid[i] & valid[j]
        channels = [speed[i], speed[j]]
        if spec.inputs == "relative":
            rotation = windowed_alignment(np.concatenate([gyro[i], accel[i]], axis=-1),
                                          np.concatenate([gyro[j], accel[j]], axis=-1), mask, half)
            channels.append(np.linalg.norm(gyro[i] - np.einsum("gab,gb->ga", rotation, gyro[j]), axis=-1))
            channels.append(np.linalg.norm(accel[i] - np.einsum("gab,gb->ga", rotation, accel[j]), axis=-1))
        inputs[p] = np.where(mask, np.stack(channels), 0.0)
        masks[p] = mask
    return PairFeatures(tuple(pairs), times, inputs, masks)


def windowed_alignment(first: Array, second: Array, valid: NDArray[np.bool_], half: int) -> Array:
    """(G, 3, 3) at each sample the rotation ``R`` minimising ``sum_k |u_k - R v_k|^2`` over
    the valid samples ``k`` within ``half`` of it, where ``first`` (G, 3V) and ``second``
    (G, 3V) hold V 3-vectors ``u`` and ``v`` per sample (Kabsch; the identity where the window
    holds nothing)."""
    count = first.shape[0]
    u = first.reshape(count, -1, 3) * valid[:, None, None]
    v = second.reshape(count, -1, 3)
    outer = np.einsum("gka,gkb->gab", u, v)  # sum over vectors of u v^T, (G, 3, 3)
    summed = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(outer, axis=0)])
    low, high = np.clip(np.arange(count) - half, 0, count), np.clip(np.arange(count) + half + 1, 0, count)
    covariance = summed[high] - summed[low]  # H = sum u v^T over the window
    left, _, right = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(left @ right))
    sign[sign == 0] = 1.0
    correction = np.broadcast_to(np.eye(3), covariance.shape).copy()
    correction[:, 2, 2] = sign
    rotation = left @ correction @ right
    empty = np.abs(covariance).sum(axis=(1, 2)) == 0
    rotation[empty] = np.eye(3)
    return rotation
