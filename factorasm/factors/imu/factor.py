"""``imu_connection``: the score of a hypothesised state from the classifier's connection odds.

For each pair of blocks ``(i, j)`` and sample ``t`` the classifier gives calibrated log-odds
``z'_ij,t`` that i and j are on one rigid body, so ``a^_ij,t = sigmoid(z'_ij,t)``; a state
``s`` predicts ``a_ij(s) = 1`` when i and j lie in one connected component of s. Two forms
(``form``), both summed over the pairs valid at ``t`` and scaled by ``weight``:

- ``"inner_product"`` (the paper's Sec. V-B): ``sum_{i<j} (2 a^_ij - 1)(2 a_ij(s) - 1)``,
  with ``2 a^ - 1 = tanh(z' / 2)``: in [-1, 1] per pair, positive where the two agree;
- ``"log_likelihood"``: ``sum_{i<j} log p(c_ij = a_ij(s) | omega)``, i.e. ``log sigmoid(z')``
  for a predicted connection and ``log sigmoid(-z')`` for a predicted split (computed from the
  log-odds, so exact where a probability rounds to 0 or 1 in float64): a log-likelihood when
  the odds are calibrated, which is why the classifier's Platt scaling is fitted on held-out
  videos.

The score depends on a state only through its partition of the blocks into connected
components, so it is computed once per distinct partition (a (T, Q) product of the (T, P)
per-pair values and a (P, Q) design of +-1 or 0/1 entries) and gathered to the S states. The
IMU identifies each block physically, so a state is scored as labelled, not over relabelled
symmetric variants. Observations name the blocks by part name; a part of the model with no
IMU contributes no pairs, a block the model lacks is an error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.special import log_expit

from factorasm.assembly import AssemblyState
from factorasm.errors import FactorConfigError
from factorasm.factors.base import Factor, check_choice, check_positive, register_factor, same_model
from factorasm.factors.terms import LinearTerms

Array = NDArray[np.float64]
CLASSIFIER_KEYS = ("inputs", "rate_hz", "window_s", "tcn", "training")
"""The settings of the ``classifier`` table of ``[factors.imu_connection]``."""


@dataclass(frozen=True)
class ConnectionObservations:
    """Calibrated connection log-odds on a grid: ``pairs`` (P,) of block names, ``log_odds``
    (T, P), ``valid`` (T, P). Build with :meth:`create`, which validates."""

    pairs: tuple[tuple[str, str], ...]
    log_odds: Array
    valid: NDArray[np.bool_]

    @classmethod
    def create(cls, pairs: Sequence[tuple[str, str]], log_odds: Array, valid: NDArray[np.bool_] | None = None
               ) -> ConnectionObservations:
        pairs = tuple((str(a), str(b)) for a, b in pairs)
        z = np.array(log_odds, dtype=np.float64)
        if z.ndim != 2 or z.shape[1] != len(pairs):
            raise FactorConfigError(f"connection log-odds must be (T, P={len(pairs)}), got shape {z.shape}")
        mask = np.isfinite(z) if valid is None else np.asarray(valid, dtype=bool)
        if mask.shape != z.shape:
            raise FactorConfigError(f"connection validity must be {z.shape}, got shape {mask.shape}")
        bad = np.argwhere(mask & ~np.isfinite(z))
        if bad.size:
            t, p = bad[0]
            raise FactorConfigError(f"connection log-odds of pair {pairs[p]} at sample {t} is {z[t, p]} but marked "
                                    f"valid (valid log-odds are finite)")
        return cls(pairs, np.where(mask, z, 0.0), mask)

    @property
    def num_frames(self) -> int:
        return self.log_odds.shape[0]


@register_factor
@dataclass
class ImuConnectionFactor(Factor):
    """``weight`` (> 0) scales the score; ``form`` is ``"inner_product"`` (the paper's) or
    ``"log_likelihood"`` (module docstring); ``classifier`` is the recipe ``train-imu`` trains
    the connection classifier by: ``inputs``, ``rate_hz``, ``window_s`` (the features), ``tcn``
    (the network's settings) and ``training`` (the optimisation's), each optional."""

    name: ClassVar[str] = "imu_connection"
    linear: ClassVar[tuple[str, ...]] = ("weight",)
    linear_positive: ClassVar[tuple[str, ...]] = ("weight",)
    weight: float = 1.0
    form: str = "inner_product"
    classifier: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.weight = check_positive(self.weight, "weight")
        check_choice(self.form, "form", ("inner_product", "log_likelihood"))
        if not isinstance(self.classifier, dict):
            raise FactorConfigError(f"classifier must be a table, got {self.classifier!r}", "classifier")
        unknown = sorted(set(self.classifier) - set(CLASSIFIER_KEYS))
        if unknown:
            raise FactorConfigError(f"classifier has no setting {unknown[0]!r}; settings: {', '.join(CLASSIFIER_KEYS)}",
                                    f"classifier.{unknown[0]}")

    def score(self, observations: ConnectionObservations, states: Sequence[AssemblyState]) -> Array:  # type: ignore[override]
        """(T, S) ``weight`` times the unweighted score (module docstring)."""
        return self.weight * self.unweighted(observations, states)

    def linear_terms(self, observations: ConnectionObservations,  # type: ignore[override]
                     states: Sequence[AssemblyState]) -> LinearTerms:
        """Offset 0 and the one term ``weight``: the unweighted score (one variant per state)."""
        raw = self.unweighted(observations, states)[:, :, None]
        return LinearTerms(np.zeros_like(raw), {"weight": raw}, "max", np.ones(raw.shape[1], dtype=np.intp))

    def unweighted(self, observations: ConnectionObservations, states: Sequence[AssemblyState]) -> Array:
        """(T, S) the score at ``weight = 1``, once per distinct component partition."""
        model = same_model(states)
        unknown = sorted({p for pair in observations.pairs for p in pair} - set(model.part_names))
        if unknown:
            raise FactorConfigError(f"IMU connection observations name block '{unknown[0]}', which model "
                                    f"'{model.name}' lacks; its parts: {', '.join(model.part_names)}")
        partitions: dict[tuple[tuple[str, ...], ...], int] = {}
        columns = np.array([partitions.setdefault(tuple(sorted(tuple(sorted(c)) for c in s.components)),
                                                  len(partitions)) for s in states], dtype=np.intp)
        together = np.zeros((len(observations.pairs), len(partitions)))
        for partition, q in partitions.items():
            component = {part: k for k, members in enumerate(partition) for part in members}
            together[:, q] = [component.get(a, -1) == component.get(b, -2) for a, b in observations.pairs]
        z, valid = observations.log_odds, observations.valid
        if self.form == "inner_product":
            per_partition = (np.tanh(z / 2) * valid) @ (2 * together - 1)
        else:
            per_partition = (log_expit(z) * valid) @ together + (log_expit(-z) * valid) @ (1 - together)
        return per_partition[:, columns]


def on_frames(observations: ConnectionObservations, sample_times: Array, frame_times: Array) -> ConnectionObservations:
    """The observations at each of ``frame_times`` (T_f,): the nearest classifier sample of
    ``sample_times`` (T,) (increasing), invalid where that sample is invalid or lies more than
    half a sample period away (a frame outside the IMU recording)."""
    samples, frames = np.asarray(sample_times, dtype=np.float64), np.asarray(frame_times, dtype=np.float64)
    if samples.shape != (observations.num_frames,) or (np.diff(samples) <= 0).any():
        raise FactorConfigError(f"sample times must be ({observations.num_frames},) and increasing, got shape "
                                f"{samples.shape}")
    period = float(np.median(np.diff(samples))) if len(samples) > 1 else np.inf
    after = np.clip(np.searchsorted(samples, frames), 1, max(len(samples) - 1, 1))
    nearest = np.where(np.abs(samples[after - 1] - frames) <= np.abs(samples[np.minimum(after, len(samples) - 1)] - frames),
                       after - 1, np.minimum(after, len(samples) - 1))
    near = np.abs(samples[nearest] - frames) <= period / 2 + 1e-9
    return ConnectionObservations(observations.pairs, observations.log_odds[nearest] * near[:, None],
                                  observations.valid[nearest] & near[:, None])
