"""Factor scores as linear functions of their fittable parameters (factorasm.factors.terms)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from factorasm.assembly import reachable_states
from factorasm.data.simulated_poses import simulate_pose_observations
from factorasm.errors import FactorConfigError
from factorasm.factors import Factor, PairwiseTranslationFactor, PoseGraphFactor
from factorasm.factors.terms import LinearTerms


@dataclass
class FewerComponents(Factor):
    """A factor with no linear parameters: minus each state's number of components."""

    name: ClassVar[str] = "fewer_components_for_test"

    def score(self, observations, states):
        counts = np.array([len(s.components) for s in states], dtype=float)
        return -np.broadcast_to(counts, (observations.num_frames, len(states))).copy()


@pytest.fixture(scope="module")
def problem(chair):
    states = list(reachable_states(chair, max_actions=2))[:40]
    truth = [states[k] for k in np.random.default_rng(0).integers(len(states), size=8)]
    return states, simulate_pose_observations(truth, seed=5, missing=0.3)


@pytest.mark.parametrize("factor", [
    PoseGraphFactor(prior_volume_m3=3.0), PoseGraphFactor(prior_volume_m3=3.0, symmetry="logsumexp"),
    PoseGraphFactor(prior_volume_m3=3.0, backend="gtsam", robust="huber"),
    PairwiseTranslationFactor(lam=40.0, alpha=2.5), PairwiseTranslationFactor(lam=40.0, alpha=2.5, symmetry="logsumexp"),
], ids=["pose_graph", "pose_graph_mixture", "pose_graph_gtsam_huber", "pairwise", "pairwise_mixture"])
def test_terms_reproduce_the_score_at_any_parameter_value(problem, factor):
    states, obs = problem
    observations = obs.frames(slice(0, 3)) if factor.name == "pose_graph" and factor.backend == "gtsam" else obs
    terms = factor.linear_terms(observations, states)
    values = factor.linear_values()
    np.testing.assert_allclose(terms.scores(values), factor.score(observations, states), rtol=1e-12, atol=1e-9)
    moved = {name: value * 0.5 + 0.3 for name, value in values.items()}
    other = factor.with_linear_values(moved)
    assert other.linear_values() == pytest.approx(moved)
    np.testing.assert_allclose(terms.scores(moved), other.score(observations, states), rtol=1e-12, atol=1e-9)
    subset = terms.select(slice(1, 3), np.array([5, 2]))
    np.testing.assert_array_equal(subset.scores(values), terms.scores(values)[1:3][:, [5, 2]])


def test_missing_values_are_named_and_other_factors_score_as_they_are(problem):
    states, obs = problem
    terms = PairwiseTranslationFactor().linear_terms(obs, states)
    with pytest.raises(FactorConfigError, match="no value for linear parameter 'alpha'"):
        terms.scores({"lam": 1.0})

    fixed = FewerComponents().linear_terms(obs, states)
    assert fixed.terms == {} and fixed.offset.shape == (obs.num_frames, len(states), 1)
    np.testing.assert_array_equal(fixed.scores({}), FewerComponents().score(obs, states))


def test_padding_variants_never_win():
    offset = [np.array([[0.0, 1.0]]), np.array([[-1.0, -2.0], [5.0, -3.0]])]  # (K_s, T=2)
    terms = LinearTerms.stack([(o, {}) for o in offset], "logsumexp")
    np.testing.assert_array_equal(terms.variants, [1, 2])
    expected = np.stack([[0.0, 1.0], np.logaddexp([-1.0, -2.0], [5.0, -3.0]) - np.log(2)], axis=1)
    np.testing.assert_allclose(terms.scores({}), expected)
