"""Calibration of per-frame posteriors: reliability bins, the expected calibration error, and
temperature scaling (Guo, Pleiss, Sun and Weinberger, "On calibration of modern neural
networks", ICML 2017).

A method's per-frame marginals ``p[t, c]`` (rows summing to 1) predict the true class with
confidence ``q_t = max_c p[t, c]``. Frames are put into ``B`` equal-width confidence bins
``(k/B, (k+1)/B]`` (``q = 0`` in the first); bin ``k`` holds ``n_k`` frames of mean confidence
``conf_k`` and accuracy ``acc_k`` (the share whose arg-max class is the true one), and

    ECE = sum_k (n_k / N) |acc_k - conf_k|                     (in percent here, 0 = calibrated)

A temperature ``tau > 0`` reshapes a frame's log-marginals, ``p_tau[t, c] ∝ p[t, c]^(1/tau)``:
``tau > 1`` softens over-confident posteriors, ``tau < 1`` sharpens timid ones; the arg-max,
and so every segmentation metric, is unchanged. :func:`fit_temperature` chooses ``tau`` by the
negative log-likelihood of the true classes on the given (training) frames.

Bins are kept as sums (:class:`ReliabilityBins`), so the bins of many videos or folds add up
before the ECE is taken.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar
from scipy.special import log_softmax

from factorasm.errors import FactorasmError

Array = NDArray[np.float64]
BINS = 15
"""Equal-width confidence bins (Guo et al.'s choice)."""
ROUNDING = 1e-9
"""How far outside [0, 1] a marginal may lie (a posterior's rounding) before it is refused."""
TEMPERATURE_RANGE = (0.05, 50.0)
"""The search range of :func:`fit_temperature`, bounds included."""


@dataclass(frozen=True)
class ReliabilityBins:
    """Per-bin sums over frames: ``frames`` (B,) counts, ``confidence`` (B,) summed
    confidences, ``correct`` (B,) counts of frames whose arg-max class is the true one."""

    frames: Array
    confidence: Array
    correct: Array

    @classmethod
    def of(cls, marginals: Array, truth: NDArray[np.intp], bins: int = BINS) -> ReliabilityBins:
        """The bins of (T, C) ``marginals`` against (T,) ``truth``."""
        marginals = np.asarray(marginals, dtype=np.float64)
        if marginals.ndim != 2 or marginals.shape[0] != len(truth):
            raise FactorasmError(f"marginals must be (T, C) with T = {len(truth)} labelled frames, got {marginals.shape}")
        bad = ~np.isfinite(marginals) | (marginals < -ROUNDING) | (marginals > 1 + ROUNDING)
        if bad.any():
            row, column = np.argwhere(bad)[0]
            raise FactorasmError(f"marginals row {row}, class {column}: {marginals[row, column]} is not a probability")
        confidence = marginals.max(axis=1)
        correct = (marginals.argmax(axis=1) == np.asarray(truth)).astype(np.float64)
        index = np.clip(np.ceil(confidence * bins).astype(np.intp) - 1, 0, bins - 1)
        return cls(np.bincount(index, minlength=bins).astype(np.float64),
                   np.bincount(index, confidence, minlength=bins), np.bincount(index, correct, minlength=bins))

    @classmethod
    def empty(cls, bins: int = BINS) -> ReliabilityBins:
        return cls(np.zeros(bins), np.zeros(bins), np.zeros(bins))

    def __add__(self, other: ReliabilityBins) -> ReliabilityBins:
        return ReliabilityBins(self.frames + other.frames, self.confidence + other.confidence,
                               self.correct + other.correct)

    def ece(self) -> float:
        """The expected calibration error of the module docstring, in percent (NaN without frames)."""
        total = self.frames.sum()
        if total == 0:
            return float("nan")
        return float(100 * np.abs(self.correct - self.confidence).sum() / total)

    def curve(self) -> tuple[Array, Array, Array]:
        """(mean confidence, accuracy, frames) of the bins that hold frames: the reliability diagram."""
        held = self.frames > 0
        return (self.confidence[held] / self.frames[held], self.correct[held] / self.frames[held], self.frames[held])

    def to_json(self) -> dict[str, list[float]]:
        return {"frames": self.frames.tolist(), "confidence": self.confidence.tolist(), "correct": self.correct.tolist()}

    @classmethod
    def from_json(cls, saved: dict[str, list[float]]) -> ReliabilityBins:
        return cls(*(np.asarray(saved[k], dtype=np.float64) for k in ("frames", "confidence", "correct")))


def tempered(marginals: Array, temperature: float) -> Array:
    """(T, C) ``p^(1/tau)`` renormalised per row (module docstring); zeros stay zero."""
    with np.errstate(divide="ignore"):
        logs = np.log(np.asarray(marginals, dtype=np.float64))
    return np.exp(log_softmax(logs / temperature, axis=1))


def fit_temperature(marginals: Sequence[Array], truth: Sequence[NDArray[np.intp]]) -> float:
    """The ``tau`` in :data:`TEMPERATURE_RANGE` minimising the negative log-likelihood of the
    true classes, ``-sum_t log p_tau[t, y_t]``, over every frame of every sequence (a bounded
    scalar search on ``log tau``). Frames whose true class has probability 0 under every
    temperature are left out (no temperature can change them)."""
    logs, labels = [], []
    for p, y in zip(marginals, truth):
        with np.errstate(divide="ignore"):
            log_p = np.log(np.asarray(p, dtype=np.float64))
        keep = np.isfinite(log_p[np.arange(len(y)), y])
        logs.append(np.where(np.isfinite(log_p[keep]), log_p[keep], -np.inf))
        labels.append(np.asarray(y)[keep])
    log_p, y = np.concatenate(logs), np.concatenate(labels)
    if not len(y):
        raise FactorasmError("no frame whose true class has a positive probability: no temperature to fit")
    rows = np.arange(len(y))

    def loss(log_tau: float) -> float:
        return float(-log_softmax(log_p / np.exp(log_tau), axis=1)[rows, y].sum())

    low, high = np.log(TEMPERATURE_RANGE)
    return float(np.exp(minimize_scalar(loss, bounds=(low, high), method="bounded",
                                        options={"xatol": 1e-4}).x))
