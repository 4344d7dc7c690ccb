"""Factor scores as linear functions of their fittable parameters (factorasm.factors.terms),
checked against computations that do not go through the terms: the paper's feature pair by
pair from its equation, and the pose graph's evidence from GTSAM graphs built at the volume."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.special import logsumexp

from factorasm.assembly import AssemblyModel, AssemblyState, Joint, reachable_states
from factorasm.assembly.symmetry import state_variants
from factorasm.data.format.observations import PoseObservations
from factorasm.twins.common.simulated_poses import simulate_pose_observations
from factorasm.errors import FactorConfigError
from factorasm.factors import Factor, PairwiseTranslationFactor, PoseGraphFactor
from factorasm.factors.evidence import SO3_VOLUME
from factorasm.factors.terms import LinearTerms
from tests.factors.test_pose_graph import FAST_VS_GTSAM_NATS, exact_rigid_evidence

Array = NDArray[np.float64]


@dataclass
class FewerComponents(Factor):
    """A factor with no linear parameters: minus each state's number of components."""

    name: ClassVar[str] = "fewer_components_for_test"

    def score(self, observations, states):
        counts = np.array([len(s.components) for s in states], dtype=float)
        return -np.broadcast_to(counts, (observations.num_frames, len(states))).copy()


@pytest.fixture(scope="module")
def problem(chair):
    """40 states of up to two actions; 8 frames, each showing one of them, 30% of parts hidden
    (so states differ in which pairs and components are seen); and the shown indices."""
    states = list(reachable_states(chair, max_actions=2))[:40]
    shown = np.random.default_rng(0).integers(len(states), size=8)
    return states, simulate_pose_observations([states[k] for k in shown], seed=5, missing=0.3), shown


def variants_of(state: AssemblyState, symmetry: str) -> tuple[AssemblyState, ...]:
    """The labelled variants a factor with this ``symmetry`` setting scores, in its order."""
    return (state,) if symmetry == "representative" else state_variants(state)


def combine(per_variant: Sequence[Array], symmetry: str) -> Array:
    """(T,) ``max_k`` of the variants' (T,) scores, or the mixture ``logsumexp_k - log K``."""
    stacked = np.stack(per_variant)
    if symmetry == "logsumexp":
        return logsumexp(stacked, axis=0) - np.log(len(per_variant))
    return stacked.max(axis=0)


def mated_pose(model: AssemblyModel, joint: Joint, frame_part: str) -> Array:
    """The other part's pose in ``frame_part``'s frame, from the joint's contact frames:
    ``T_a_b = T_a_ca Rz(twist) F T_b_cb^-1`` with ``F = Rx(pi)`` (mated z axes oppose)."""
    contact_a = model.contact(joint.part_a, joint.contact_a).pose
    contact_b = model.contact(joint.part_b, joint.contact_b).pose
    angle = np.radians(joint.twist_deg)
    twist = np.eye(4)
    twist[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    a_b = contact_a @ twist @ np.diag([1.0, -1.0, -1.0, 1.0]) @ np.linalg.inv(contact_b)
    return a_b if frame_part == joint.part_a else np.linalg.inv(a_b)


def paper_feature(obs: PoseObservations, state: AssemblyState, lam: float, alpha: float) -> Array:
    """(T,) the paper's Eq. ikea-obs-feats, pair by pair, over the pairs seen in each frame:

        f(y, s) = - sum_{i > j} lambda |(x_i - x_j) - delta_ij(s)| E_ij(s) + alpha (1 - E_ij(s))

    ``E_ij(s)`` is 1 where a joint of ``s`` joins parts i and j; the predicted translation from j
    to i is that joint's ``t_{j,i}`` turned into the world by j's observed rotation,
    ``delta_ij = R_j t_{j,i}`` (the factor's docstring: the paper leaves the frame implicit)."""
    model = state.model
    names = model.part_names
    joint_of = {frozenset(joint.parts): joint for joint in state.joints}
    values = np.zeros(obs.num_frames)
    for t in range(obs.num_frames):
        for i in range(len(names)):
            for j in range(i):
                if not (obs.observed[t, i] and obs.observed[t, j]):
                    continue
                joint = joint_of.get(frozenset((names[i], names[j])))
                if joint is None:
                    values[t] -= alpha
                    continue
                delta = obs.poses[t, j, :3, :3] @ mated_pose(model, joint, names[j])[:3, 3]
                values[t] -= lam * np.linalg.norm(obs.poses[t, i, :3, 3] - obs.poses[t, j, :3, 3] - delta)
    return values


@pytest.mark.parametrize("symmetry", ["max", "logsumexp", "representative"])
def test_pairwise_terms_are_the_papers_feature_computed_by_hand(problem, symmetry):
    states, obs, _ = problem
    factor = PairwiseTranslationFactor(lam=40.0, alpha=2.5, symmetry=symmetry)
    terms = factor.linear_terms(obs, states)
    for s, state in enumerate(states):
        variants = variants_of(state, symmetry)
        assert terms.variants[s] == len(variants)
        for k, variant in enumerate(variants):  # the coefficient of each parameter, per variant
            lam_term, alpha_term = terms.terms["lam"][:, s, k], terms.terms["alpha"][:, s, k]
            np.testing.assert_allclose(lam_term, paper_feature(obs, variant, 1.0, 0.0), rtol=1e-12)
            np.testing.assert_array_equal(alpha_term, paper_feature(obs, variant, 0.0, 1.0))
            np.testing.assert_array_equal(terms.offset[:, s, k], 0.0)
    for lam, alpha in ((40.0, 2.5), (7.0, 0.3)):
        expected = np.stack([
            combine([paper_feature(obs, v, lam, alpha) for v in variants_of(state, symmetry)], symmetry)
            for state in states], axis=1)
        values = {"lam": lam, "alpha": alpha}
        np.testing.assert_allclose(terms.scores(values), expected, rtol=1e-12, atol=1e-12)
        moved = factor.with_linear_values(values)
        assert moved.linear_values() == pytest.approx(values)
        np.testing.assert_allclose(moved.score(obs, states), expected, rtol=1e-12, atol=1e-12)
    subset = terms.select(slice(1, 3), np.array([5, 2]))
    values = factor.linear_values()
    np.testing.assert_array_equal(subset.scores(values), terms.scores(values)[1:3][:, [5, 2]])


def seen_components(obs: PoseObservations, state: AssemblyState) -> Array:
    """(T,) how many of ``state``'s components have a part seen in each frame."""
    index = state.model.part_index
    seen = [obs.observed[:, [index[p] for p in members]].any(axis=1) for members in state.components]
    return np.sum(seen, axis=0).astype(float)


@pytest.mark.parametrize("factor", [
    PoseGraphFactor(prior_volume_m3=3.0), PoseGraphFactor(prior_volume_m3=3.0, symmetry="logsumexp"),
    PoseGraphFactor(prior_volume_m3=3.0, backend="gtsam", robust="huber"),
], ids=["pose_graph", "pose_graph_mixture", "pose_graph_gtsam_huber"])
def test_the_volume_coefficient_is_minus_the_seen_components_of_each_variant(problem, factor):
    """The evidence has ``-log V = -log V_trans - log 8 pi^2`` per component with a part seen, so
    the coefficient of ``log V_trans`` is minus their number, variant by variant (which parts
    are seen is per labelled part, so variants of one state can differ); padding is 0."""
    states, obs, _ = problem
    observations = obs.frames(slice(0, 2)) if factor.backend == "gtsam" else obs
    terms = factor.linear_terms(observations, states)
    coefficient = terms.terms["log_prior_volume_m3"]
    for s, state in enumerate(states):
        variants = variants_of(state, factor.symmetry)
        for k, variant in enumerate(variants):
            np.testing.assert_array_equal(coefficient[:, s, k], -seen_components(observations, variant))
        np.testing.assert_array_equal(coefficient[:, s, len(variants):], 0.0)
        assert np.isneginf(terms.offset[:, s, len(variants):]).all()


@pytest.mark.parametrize("symmetry", ["max", "logsumexp"])
def test_pose_graph_terms_at_any_volume_equal_gtsam_graphs_built_at_that_volume(problem, symmetry):
    """The terms, taken once at 3 m^3 and evaluated at other volumes, against GTSAM graphs
    built at each volume (one graph per frame and labelled variant with all its components,
    ``-log V`` per component inside :meth:`GraphBuilder.evidence`): the same numbers, so the
    slope, the constant and their pairing by variant are right."""
    states, obs, shown = problem
    chosen = [states[k] for k in sorted(set(shown[:2].tolist()) | {0, 7, 19})]
    frames = obs.frames(slice(0, 2))
    factor = PoseGraphFactor(prior_volume_m3=3.0, backend="gtsam", symmetry=symmetry)
    terms = factor.linear_terms(frames, chosen)
    for volume in (0.05, 40.0):
        built = PoseGraphFactor(prior_volume_m3=volume, backend="gtsam", symmetry=symmetry)
        np.testing.assert_allclose(terms.scores({"log_prior_volume_m3": np.log(volume)}),
                                   built.score_per_hypothesis(frames, chosen), rtol=1e-10, atol=1e-7)


def test_the_fast_constant_is_the_exact_evidence_at_unit_volume(problem):
    """The offset of a frame's true state (its stored labelling, variant 0) is its evidence at
    ``V_trans = 1 m^3``: the exact one-Pose3 GTSAM evidence of each multi-part component plus
    ``-log 8 pi^2`` per seen singleton, to the README's fast-path agreement per component."""
    states, obs, shown = problem
    terms = PoseGraphFactor(prior_volume_m3=3.0).linear_terms(obs, states)
    index = states[0].model.part_index
    for t, s in enumerate(shown):
        state = states[s]
        expected, components = 0.0, 0
        for members in state.components:
            parts = [index[p] for p in members]
            seen = obs.observed[t, parts]
            if not seen.any():
                continue
            components += 1
            if len(members) == 1:
                expected -= np.log(SO3_VOLUME)
                continue
            poses = state.component_poses(members[0])
            offsets = np.stack([poses[p] for p in members])
            start = obs.poses[t, parts[0]]  # the root part's observed pose, not the closed form's
            expected += exact_rigid_evidence(offsets, obs.poses[t, parts], seen, np.log(SO3_VOLUME), start)[0]
        assert terms.offset[t, s, 0] == pytest.approx(expected, abs=FAST_VS_GTSAM_NATS * max(components, 1))
        assert terms.terms["log_prior_volume_m3"][t, s, 0] == -components


def test_missing_values_are_named_and_other_factors_score_as_they_are(problem):
    states, obs, _ = problem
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
