"""Factor scores as linear functions of some of their parameters, per symmetric variant.

Fitting a factor's parameters on training videos (the paper fits its ``alpha`` and ``lambda``
per fold) should not mean re-scoring every video at every trial value. Where a factor's score
is linear in some parameters ``theta`` for each labelled variant ``k`` of a state,

    score[t, s] = combine_k ( offset[t, s, k] + sum_j theta_j terms_j[t, s, k] ),

the factor returns the offset and the terms once (:class:`LinearTerms`), and any ``theta`` is
then a few array operations away. ``combine`` is the factor's symmetry rule: ``max`` over
variants, or the mixture ``logsumexp_k - log K_s``. Padding variants (states with fewer than
the widest ``K``) have offset ``-inf``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import logsumexp

from factorasm.errors import FactorConfigError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LinearTerms:
    """``offset`` (T, S, K); ``terms`` name -> (T, S, K); ``symmetry`` ``"max"`` or
    ``"logsumexp"``; ``variants`` (S,) the number of real variants of each state."""

    offset: Array
    terms: dict[str, Array]
    symmetry: str
    variants: NDArray[np.intp]

    @staticmethod
    def combination(symmetry: str) -> str:
        """The combination of a factor's ``symmetry`` setting: ``"logsumexp"`` for the mixture,
        else ``"max"`` (``"representative"`` has one variant, which max keeps)."""
        return "logsumexp" if symmetry == "logsumexp" else "max"

    @classmethod
    def stack(cls, per_state: Sequence[tuple[Array, dict[str, Array]]], symmetry: str) -> LinearTerms:
        """From each state's ``(offset (K_s, T), terms name -> (K_s, T))``, padded to one K."""
        width = max(offset.shape[0] for offset, _ in per_state)
        num_frames = per_state[0][0].shape[1]
        names = list(per_state[0][1])
        offset = np.full((num_frames, len(per_state), width), -np.inf)
        terms = {name: np.zeros((num_frames, len(per_state), width)) for name in names}
        for s, (values, named) in enumerate(per_state):
            offset[:, s, : values.shape[0]] = values.T
            for name in names:
                terms[name][:, s, : values.shape[0]] = named[name].T
        counts = np.array([values.shape[0] for values, _ in per_state], dtype=np.intp)
        return cls(offset, terms, symmetry, counts)

    def variant_scores(self, values: Mapping[str, float]) -> Array:
        """(T, S, K) per-variant scores at parameter ``values`` (every term named)."""
        missing = sorted(set(self.terms) - set(values))
        if missing:
            raise FactorConfigError(f"no value for linear parameter {missing[0]!r}; terms: {', '.join(self.terms)}",
                                    missing[0])
        total = self.offset.copy()
        for name, term in self.terms.items():
            total += values[name] * term
        return total

    def scores(self, values: Mapping[str, float]) -> Array:
        """(T, S) scores at parameter ``values`` (module docstring)."""
        per_variant = self.variant_scores(values)
        if self.symmetry == "max":
            return per_variant.max(axis=-1)
        return logsumexp(per_variant, axis=-1) - np.log(self.variants)

    def select(self, frames: slice | NDArray[np.intp] = slice(None), states: NDArray[np.intp] | None = None) -> LinearTerms:
        """The terms of some frames and states (columns ``states`` in that order), padded only
        to the widest selected state: the arrays, and every sum over them, then depend on the
        selected states alone, never on the other states they were computed with."""
        columns = slice(None) if states is None else np.asarray(states, dtype=np.intp)
        counts = self.variants if states is None else self.variants[columns]
        width = int(counts.max(initial=1))
        return LinearTerms(self.offset[frames][:, columns, :width],
                           {n: t[frames][:, columns, :width] for n, t in self.terms.items()}, self.symmetry, counts)
