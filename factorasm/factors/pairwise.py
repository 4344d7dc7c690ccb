"""The paper's IKEA observation feature (Jones et al., Eq. ikea-obs-feats), as the baseline.

For observed part positions ``x_i`` and a hypothesis ``s`` with adjacency ``E_ij(s)``:

    f(y, s) = - sum_{i > j} [ lambda ||(x_i - x_j) - delta_ij(s)|| E_ij(s) + alpha (1 - E_ij(s)) ]

where ``delta_ij(s)`` is the translation from part j to part i that the hypothesis's joint
predicts. The paper leaves the frame implicit; here it is expressed in the world through the
observed orientation of part ``j``: ``delta_ij = R_j t_{j,i}`` with ``t_{j,i}`` the translation
of ``T_j_i``. Pairs with an unobserved part are left out (masked), for every hypothesis alike.
Symmetric variants of a state are combined as in :mod:`factorasm.factors.pose_graph` (``max``
by default; the feature is an energy, not a normalised likelihood, so a mixture means little).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.assembly.symmetry import state_variants
from factorasm.data.format.observations import PoseObservations
from factorasm.factors.base import Factor, check_choice, check_positive, register_factor, same_model
from factorasm.factors.terms import LinearTerms

Array = NDArray[np.float64]


@register_factor
@dataclass
class PairwiseTranslationFactor(Factor):
    """``lam`` (lambda, per metre) scales the translation mismatch of joined pairs; ``alpha``
    is the constant penalty of each unjoined observed pair; ``symmetry`` is ``"max"``,
    ``"logsumexp"`` or ``"representative"``."""

    name: ClassVar[str] = "pairwise_translation"
    lam: float = 100.0
    alpha: float = 1.0
    symmetry: str = "max"

    def __post_init__(self) -> None:
        self.lam = check_positive(self.lam, "lam")
        if isinstance(self.alpha, bool) or not isinstance(self.alpha, (int, float)) or not np.isfinite(self.alpha):
            check_positive(self.alpha, "alpha")  # raises with the message
        self.alpha = float(self.alpha)
        check_choice(self.symmetry, "symmetry", ("max", "logsumexp", "representative"))

    linear: ClassVar[tuple[str, ...]] = ("lam", "alpha")
    linear_positive: ClassVar[tuple[str, ...]] = ("lam",)

    def score(self, observations: PoseObservations, states: Sequence[AssemblyState]) -> Array:
        """(T, S) feature values (module docstring)."""
        return self.linear_terms(observations, states).scores(self.linear_values())

    def linear_terms(self, observations: PoseObservations, states: Sequence[AssemblyState]) -> LinearTerms:
        """The feature is ``lam * (-mismatch) + alpha * (-unjoined observed pairs)`` per variant."""
        model = same_model(states)
        obs = observations.for_model(model)
        upper, lower = np.tril_indices(len(model.part_names), k=-1)  # i > j
        both = obs.observed[:, upper] & obs.observed[:, lower]  # (T, P)
        positions = obs.poses[..., :3, 3]
        observed_delta = positions[:, upper] - positions[:, lower]  # (T, P, 3)
        rotations = obs.poses[:, lower, :3, :3]  # (T, P, 3, 3): R_j
        per_state = []
        for state in states:
            variants = (state,) if self.symmetry == "representative" else state_variants(state)
            terms = [self._terms(v, upper, lower, both, observed_delta, rotations) for v in variants]
            per_state.append((np.zeros((len(terms), obs.num_frames)),
                              {"lam": np.stack([t[0] for t in terms]), "alpha": np.stack([t[1] for t in terms])}))
        return LinearTerms.stack(per_state, LinearTerms.combination(self.symmetry))

    def _terms(self, state: AssemblyState, upper: NDArray[np.intp], lower: NDArray[np.intp],
               both: NDArray[np.bool_], observed_delta: Array, rotations: Array) -> tuple[Array, Array]:
        """(T,) ``-sum mismatch`` over joined observed pairs and ``-#`` unjoined observed pairs."""
        names = state.model.part_names
        joined = state.adjacency()[upper, lower].astype(bool)  # (P,)
        predicted = np.zeros((upper.size, 3))
        for k in np.flatnonzero(joined):
            predicted[k] = state.relative_pose(names[lower[k]], names[upper[k]])[:3, 3]
        mismatch = np.linalg.norm(observed_delta - np.einsum("tpij,pj->tpi", rotations, predicted), axis=-1)
        return -np.where(both & joined[None], mismatch, 0.0).sum(axis=1), -(both & ~joined[None]).sum(axis=1).astype(float)
