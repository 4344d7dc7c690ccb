"""A trained connection classifier: the TCN, what it reads, its calibration, and its file.

:class:`ConnectionClassifier` turns a video's pair features into calibrated log-odds
``z'_ij,g = a z_ij,g + b`` of "i and j on one rigid body", where ``z`` is the network's logit
difference (connected minus apart) and ``(a, b)`` the Platt scaling fitted on the training
fold's validation part (Platt, "Probabilistic outputs for support vector machines", 1999);
the probability is ``sigmoid(z')``.

**Checkpoint format** (:func:`save_classifier`, :func:`load_classifier`): one file written by
``torch.save`` holding only strings, numbers, lists, dicts and tensors, read back with
``torch.load(weights_only=True)`` (no pickled objects are ever executed)::

    {"format": "factorasm.imu_connection", "version": 1,
     "tcn": {"channels": [...], "kernel_size": 25, "dropout": 0.2, "causal": false, "inputs": 2},
     "features": {"inputs": "magnitudes", "rate_hz": 10.0, "window_s": 2.0},
     "parts": ["blue_2x2", ...],            # the block set, in the order pairs are formed
     "calibration": {"scale": a, "shift": b},
     "training": {...},                      # seed, epochs, videos, validation F1 per epoch
     "versions": {"factorasm": "...", "torch": "..."},
     "weights": {name: tensor}}              # the network's state_dict

A file of another format or version, another architecture than its weights, or another block
set than the caller's raises :class:`ImuCheckpointError` naming the file and the difference.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.optimize import minimize
from scipy.special import expit, log_expit

from factorasm.errors import FactorasmError, FactorConfigError
from factorasm.factors.imu.features import FeatureSpec, PairFeatures
from factorasm.factors.imu.signals import ImuSignalError
from factorasm.factors.imu.tcn import ConnectionTcn, TcnConfig

Array = NDArray[np.float64]
CHECKPOINT_FORMAT = "factorasm.imu_connection"
CHECKPOINT_VERSION = 1


class ImuCheckpointError(FactorasmError, ValueError):
    """A connection-classifier file that cannot be used; the message names the file and why."""


@dataclass(frozen=True)
class Calibration:
    """Platt scaling ``z' = scale z + shift`` of the logit difference (identity by default)."""

    scale: float = 1.0
    shift: float = 0.0

    def __call__(self, logits: Array) -> Array:
        """The calibrated log-odds ``scale z + shift`` of ``logits`` z (any shape)."""
        return self.scale * logits + self.shift


def fit_calibration(logits: Array, truth: NDArray[np.bool_]) -> Calibration:
    """The Platt scaling fitted to the given samples (``logits`` z and ``truth`` of one shape):
    ``(a, b)`` minimising the cross-entropy ``- mean[t log sigmoid(a z + b) + (1 - t) log
    sigmoid(-(a z + b))]`` against Platt's smoothed targets ``t = (N+ + 1) / (N+ + 2)`` for a
    connected sample and ``t = 1 / (N- + 2)`` for an apart one (``N+``, ``N-`` the class counts;
    Platt 1999, Sec. 2.2), which keep the fit finite where the validation part separates the
    classes perfectly. The identity if only one class occurs."""
    z, y = np.asarray(logits, dtype=np.float64).ravel(), np.asarray(truth, dtype=bool).ravel()
    if y.all() or not y.any():
        return Calibration()
    if not np.isfinite(z).all():
        raise ImuSignalError(f"calibration: {int((~np.isfinite(z)).sum())} logits are not finite")
    positives, negatives = int(y.sum()), int((~y).sum())
    target = np.where(y, (positives + 1) / (positives + 2), 1 / (negatives + 2))

    def loss(theta: Array) -> tuple[float, Array]:
        m = theta[0] * z + theta[1]
        residual = expit(m) - target  # d(cross-entropy) / dm
        value = -(target * log_expit(m) + (1 - target) * log_expit(-m)).mean()
        return float(value), np.array([(residual * z).mean(), residual.mean()])

    result = minimize(loss, np.array([1.0, 0.0]), jac=True, method="L-BFGS-B")
    if not np.isfinite(result.x).all():
        raise ImuSignalError(f"calibration: the Platt fit did not converge to finite values ({result.message})")
    return Calibration(float(result.x[0]), float(result.x[1]))


@dataclass
class ConnectionClassifier:
    """The network with what it reads (``features``, over ``parts``) and its ``calibration``;
    ``training`` records how it was fitted."""

    network: ConnectionTcn
    features: FeatureSpec
    parts: tuple[str, ...]
    calibration: Calibration = field(default_factory=Calibration)
    training: dict[str, Any] = field(default_factory=dict)

    def logits(self, features: PairFeatures, batch: int = 28) -> Array:
        """(P, G) the uncalibrated logit differences ``z`` of every pair of ``features``."""
        if features.inputs.shape[1] != self.network.config.inputs:
            raise FactorConfigError(f"the classifier reads {self.network.config.inputs} input channels "
                                    f"({self.features.inputs}), the features have {features.inputs.shape[1]}")
        self.network.eval()
        device = next(self.network.parameters()).device
        out = np.empty((len(features.pairs), len(features.times)), dtype=np.float64)
        with torch.no_grad():
            for start in range(0, len(features.pairs), batch):
                logits = self.network(torch.from_numpy(features.inputs[start: start + batch]).to(device))
                out[start: start + batch] = (logits[:, 1] - logits[:, 0]).double().cpu().numpy()
        return out

    def log_odds(self, features: PairFeatures) -> Array:
        """(P, G) the calibrated log-odds ``z'`` (module docstring)."""
        return self.calibration(self.logits(features))



def save_classifier(classifier: ConnectionClassifier, path: str | Path) -> Path:
    """Write ``classifier`` to ``path`` in the checkpoint format (module docstring), atomically."""
    import factorasm

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "tcn": classifier.network.config.as_dict(),
               "features": {"inputs": classifier.features.inputs, "rate_hz": float(classifier.features.rate_hz),
                            "window_s": float(classifier.features.window_s)},
               "parts": list(classifier.parts),
               "calibration": {"scale": classifier.calibration.scale, "shift": classifier.calibration.shift},
               "training": classifier.training,
               "versions": {"factorasm": factorasm.__version__, "torch": str(torch.__version__)},
               "weights": {k: v.detach().cpu() for k, v in classifier.network.state_dict().items()}}
    partial = path.with_name(path.name + ".partial")
    torch.save(payload, partial)
    partial.replace(path)
    return path


def load_classifier(path: str | Path, parts: Sequence[str] | None = None, device: str = "cpu") -> ConnectionClassifier:
    """The classifier saved at ``path``; ``parts``, where given, must be its block set (same
    blocks, same order). Errors name the file (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise ImuCheckpointError(f"{path}: no such connection-classifier file")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:  # torch raises several types for a file that is not its format
        raise ImuCheckpointError(f"{path}: not a connection-classifier file ({type(error).__name__}: {error})") from None
    if not isinstance(payload, Mapping) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ImuCheckpointError(f"{path}: not a connection-classifier file (format "
                                 f"{payload.get('format') if isinstance(payload, Mapping) else type(payload).__name__!r}, "
                                 f"expected {CHECKPOINT_FORMAT!r})")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ImuCheckpointError(f"{path}: checkpoint version {payload.get('version')!r}; this factorasm reads "
                                 f"version {CHECKPOINT_VERSION}")
    missing = [k for k in ("tcn", "features", "parts", "calibration", "weights") if k not in payload]
    if missing:
        raise ImuCheckpointError(f"{path}: the checkpoint has no {missing[0]!r} entry")
    saved_parts = tuple(payload["parts"])
    if parts is not None and tuple(parts) != saved_parts:
        extra, lacking = sorted(set(parts) - set(saved_parts)), sorted(set(saved_parts) - set(parts))
        detail = (f"blocks it lacks: {', '.join(extra)}" if extra else f"blocks not in the data: {', '.join(lacking)}"
                  if lacking else "the same blocks in another order")
        raise ImuCheckpointError(f"{path}: trained on the blocks {', '.join(saved_parts)}, not {', '.join(parts)} "
                                 f"({detail})")
    try:
        config = TcnConfig.from_mapping(payload["tcn"])
        features = FeatureSpec(**payload["features"])
    except (FactorasmError, TypeError) as error:
        raise ImuCheckpointError(f"{path}: bad classifier settings ({error})") from None
    if config.inputs != features.channels:
        raise ImuCheckpointError(f"{path}: the network reads {config.inputs} channels but {features.inputs!r} "
                                 f"inputs have {features.channels}")
    network = ConnectionTcn(config).to(device)
    try:
        network.load_state_dict(payload["weights"], strict=True)
    except RuntimeError as error:
        first = str(error).strip().splitlines()
        raise ImuCheckpointError(f"{path}: the weights are not those of the architecture {config.as_dict()} "
                                 f"({' '.join(line.strip() for line in first[:3])})") from None
    try:
        calibration = Calibration(float(payload["calibration"]["scale"]), float(payload["calibration"]["shift"]))
    except (KeyError, TypeError, ValueError):
        raise ImuCheckpointError(f"{path}: the calibration must be {{'scale': number, 'shift': number}}, got "
                                 f"{payload['calibration']!r}") from None
    return ConnectionClassifier(network, features, saved_parts, calibration, dict(payload.get("training", {})))
