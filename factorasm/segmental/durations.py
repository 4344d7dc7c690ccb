"""Segment-duration distributions ``log p(d | s)``, d = 1..D_s, as (S, D) tables.

Every family is fitted per state from the observed segment lengths (a state never observed
borrows the lengths pooled over all states), truncated to ``1..D_s``, renormalised, and
smoothed towards the uniform distribution with pseudo-count ``b`` per duration:

    p(d | s) = (n_s * q_s(d) + b) / (n_s + b * D_s)

so for the histogram (``q_s`` = empirical frequencies) this is Lidstone smoothing, and ``b = 0``
keeps the fitted family as it is. Families (``d - 1`` is shifted so a segment lasts >= 1 frame):

* ``histogram``: empirical frequencies.
* ``poisson``: ``d - 1 ~ Poisson(mean - 1)`` (maximum likelihood).
* ``negative_binomial``: ``d - 1 ~ NB`` by the method of moments (over-dispersed counts, as
  human action durations are); the Poisson when the variance does not exceed the mean.
* ``lognormal``: ``log d ~ N(mu, sigma^2)`` by maximum likelihood, discretised over the cells
  ``[d - 1/2, d + 1/2)`` (a point mass at ``round(exp(mu))`` when every length is equal).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from factorasm.errors import SegmentalInputError
from factorasm.segmental.semiring import Array

FAMILIES = ("histogram", "poisson", "negative_binomial", "lognormal")


def family_pmf(family: str, lengths: NDArray[np.int64], bound: int) -> Array:
    """(bound,): ``q(d)`` for d = 1..bound fitted to ``lengths`` (>= 1), renormalised on 1..bound."""
    support = np.arange(1, bound + 1)
    if family == "histogram":
        pmf = np.bincount(np.minimum(lengths, bound), minlength=bound + 1)[1:].astype(np.float64)
    elif family in ("poisson", "negative_binomial"):
        mean, variance = lengths.mean() - 1.0, lengths.var()
        if family == "negative_binomial" and variance > mean > 0:
            size = mean**2 / (variance - mean)
            pmf = stats.nbinom.pmf(support - 1, size, size / (size + mean))
        else:
            pmf = stats.poisson.pmf(support - 1, mean)
    elif family == "lognormal":
        logs = np.log(lengths)
        mu, sigma = logs.mean(), logs.std()
        if sigma == 0:
            pmf = (support == min(bound, max(1, round(float(np.exp(mu)))))).astype(np.float64)
        else:
            edges = np.log(np.concatenate([[0.5], support + 0.5]))
            pmf = np.diff(stats.norm.cdf(edges, mu, sigma))
            pmf[0] += stats.norm.cdf(np.log(0.5), mu, sigma)  # mass below 1/2 rounds up to d = 1
    else:
        raise SegmentalInputError(f"unknown duration family {family!r}; choose one of {', '.join(FAMILIES)}")
    total = pmf.sum()
    if total <= 0:  # all fitted mass lies beyond the bound: the longest allowed duration takes it
        pmf = (support == bound).astype(np.float64)
        total = 1.0
    return pmf / total


def fit_duration_log_prob(
    observed: Sequence[ArrayLike], bounds: ArrayLike, family: str = "histogram", smoothing: float = 1.0,
) -> Array:
    """(S, max D) table of ``log p(d | s)`` (``-inf`` beyond ``D_s``) from per-state segment
    lengths ``observed[s]`` (see the module docstring for the families and the smoothing)."""
    bounds_a = np.asarray(bounds, dtype=np.intp)
    if family not in FAMILIES:
        raise SegmentalInputError(f"unknown duration family {family!r}; choose one of {', '.join(FAMILIES)}")
    if smoothing < 0 or not np.isfinite(smoothing):
        raise SegmentalInputError(f"duration smoothing must be finite and >= 0, got {smoothing}")
    per_state = [np.asarray(lengths, dtype=np.int64) for lengths in observed]
    if len(per_state) != bounds_a.size:
        raise SegmentalInputError(f"{len(per_state)} states of lengths for {bounds_a.size} bounds")
    pooled = np.concatenate(per_state) if per_state else np.zeros(0, dtype=np.int64)
    if pooled.size == 0 or pooled.min() < 1:
        raise SegmentalInputError("durations need at least one observed segment, every length >= 1")
    table = np.full((bounds_a.size, int(bounds_a.max())), -np.inf)
    for state, (lengths, bound) in enumerate(zip(per_state, bounds_a)):
        sample = lengths if lengths.size else pooled
        weight = float(sample.size)
        mixed = (weight * family_pmf(family, sample, int(bound)) + smoothing) / (weight + smoothing * bound)
        with np.errstate(divide="ignore"):
            table[state, :bound] = np.log(mixed)
    return table
