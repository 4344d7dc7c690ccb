"""The pose-graph factor: GTSAM against the closed form, the Occam term, symmetry, backends."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, StateVocabulary, reachable_states, relabel
from factorasm.assembly.labels import parse_paper_label, state_sequence
from factorasm.cli import CHAIR_BUILD
from factorasm.data.observations import PoseObservations
from factorasm.data.simulated_poses import simulate_pose_observations
from factorasm.errors import FactorConfigError
from factorasm.factors import PoseGraphFactor
from factorasm.factors.evidence import log_prior_volume


@pytest.fixture(scope="module")
def build(chair):
    rows = [parse_paper_label(text, start=float(i), end=i + 0.5) for i, text in enumerate(CHAIR_BUILD)]
    return state_sequence(rows, chair)


def sub_states(state, limit=12):
    """States made of subsets of ``state``'s joints: hypotheses the observations fit."""
    joints = sorted(state.joints)
    subsets = itertools.chain.from_iterable(itertools.combinations(joints, k) for k in range(len(joints) + 1))
    return [AssemblyState(state.model, frozenset(s)) for s in itertools.islice(subsets, limit)]


@pytest.mark.parametrize("missing", [0.0, 0.3])
def test_gtsam_and_the_fast_path_agree_on_plausible_hypotheses(chair, build, missing):
    truth = build[6]
    hypotheses = sub_states(truth) + [truth]
    obs = simulate_pose_observations([truth] * 6, seed=3, missing=missing)
    fast = PoseGraphFactor(backend="fast").score(obs, hypotheses)
    exact = PoseGraphFactor(backend="gtsam").score(obs, hypotheses)
    np.testing.assert_allclose(fast, exact, rtol=1e-3, atol=1e-3)
    naive = PoseGraphFactor(backend="gtsam").score_per_hypothesis(obs.frames(slice(0, 2)), hypotheses[:4])
    np.testing.assert_allclose(naive, exact[:2, :4], atol=1e-8)


def test_the_fast_path_is_never_used_where_it_is_invalid(chair, build):
    obs = simulate_pose_observations(build[3:5], seed=1)
    covariance = np.tile(np.eye(6) * 1e-4, (*obs.observed.shape, 1, 1))
    with_covariance = PoseObservations.create(obs.parts, obs.poses, obs.observed, covariance)
    for factor, observations in (
        (PoseGraphFactor(joints="compliant"), obs),
        (PoseGraphFactor(robust="huber"), obs),
        (PoseGraphFactor(robust="cauchy", robust_k=1.0), obs),
        (PoseGraphFactor(), with_covariance),
    ):
        assert factor.resolved_backend(observations) == "gtsam"
        forced = PoseGraphFactor(**{**factor.parameters(), "backend": "fast"})
        with pytest.raises(FactorConfigError, match="backend='fast' is invalid with"):
            forced.score(observations, build[:2])
    assert PoseGraphFactor(use_covariance=False).resolved_backend(with_covariance) == "fast"
    # Compliant joints are another model: softer joints fit noisy data with less residual.
    compliant = PoseGraphFactor(joints="compliant", joint_sigma_rot_deg=5.0, joint_sigma_trans_m=0.05)
    rigid = PoseGraphFactor(backend="gtsam")
    assert not np.allclose(compliant.score(obs, build[3:5]), rigid.score(obs, build[3:5]))


def test_occam_term_single_parts_and_unobservable_joints(chair, build):
    obs = simulate_pose_observations([AssemblyState.empty(chair)], seed=2)
    factor = PoseGraphFactor(prior_volume_m3=8.0, symmetry="representative")
    empty = factor.score(obs, [AssemblyState.empty(chair)])
    assert empty[0, 0] == pytest.approx(-6 * log_prior_volume(8.0))  # six free, observed parts
    # Hide the seat: a hypothesis that joins it to a rail ties with one that does not.
    truth = build[5]
    seen = simulate_pose_observations([truth] * 4, seed=4)
    hidden = seen.observed.copy()
    hidden[:, chair.part_index["seat"]] = False
    blind = PoseObservations.create(seen.parts, seen.poses, hidden)
    scores = factor.score(blind, [build[4], build[5]])
    np.testing.assert_allclose(scores[:, 0], scores[:, 1], atol=1e-9)
    visible = factor.score(seen, [build[4], build[5]])
    assert (visible[:, 1] > visible[:, 0] + 5).all()  # seen, the seat joint pays for itself


def test_a_state_scores_its_symmetric_variants_by_their_mixture(chair, build):
    truth = build[3]
    swapped = relabel(truth, {"front_beam": "back_beam", "back_beam": "front_beam"})
    obs = simulate_pose_observations([swapped] * 5, seed=6)
    mixture = PoseGraphFactor(symmetry="logsumexp").score(obs, [truth, swapped])
    np.testing.assert_allclose(mixture[:, 0], mixture[:, 1], atol=1e-9)  # one class, one score
    best = PoseGraphFactor().score(obs, [truth, swapped])
    np.testing.assert_allclose(best[:, 0], best[:, 1], atol=1e-9)
    best = best[:, 0]
    representative = PoseGraphFactor(symmetry="representative").score(obs, [truth, swapped])
    assert (representative[:, 1] > representative[:, 0] + 100).all()  # the labelling seen wins
    assert (best >= mixture[:, 0]).all() and (best - mixture[:, 0] <= np.log(8) + 1e-9).all()


def test_a_robust_loss_keeps_an_outlier_from_ruining_the_true_state(chair, build):
    truth = build[4]
    obs = simulate_pose_observations([truth] * 3, seed=8)
    corrupted = obs.poses.copy()
    corrupted[:, chair.part_index["left_side"], :3, 3] += 0.3  # a marker jumps 30 cm
    outlier = PoseObservations.create(obs.parts, corrupted, obs.observed)
    gaussian = PoseGraphFactor(backend="gtsam").score(outlier, [build[2], truth])
    robust = PoseGraphFactor(robust="cauchy").score(outlier, [build[2], truth])
    margin_gaussian = gaussian[:, 1] - gaussian[:, 0]
    margin_robust = robust[:, 1] - robust[:, 0]
    assert (margin_robust > margin_gaussian + 100).all()


def test_the_true_state_scores_highest_among_the_reachable_states(chair):
    states = list(StateVocabulary(chair, reachable_states(chair, max_actions=3)))
    rng = np.random.default_rng(9)
    truth = [states[i] for i in rng.integers(len(states), size=30)]
    scores = PoseGraphFactor().score(simulate_pose_observations(truth, seed=10), states)
    true_scores = scores[np.arange(len(truth)), [states.index(s) for s in truth]]
    assert np.mean(true_scores >= scores.max(axis=1) - 1e-6) >= 0.95


def test_bad_parameters_name_the_parameter_and_choices(chair, build):
    with pytest.raises(FactorConfigError, match="joints must be one of 'rigid', 'compliant'"):
        PoseGraphFactor(joints="hinged")
    with pytest.raises(FactorConfigError, match="sigma_trans_m must be a finite number > 0"):
        PoseGraphFactor(sigma_trans_m=-1)
    with pytest.raises(FactorConfigError, match="no states"):
        PoseGraphFactor().score(simulate_pose_observations(build[:1], seed=0), [])


def test_observation_patterns_are_grouped_exactly():
    from factorasm.factors.evidence import _patterns

    rng = np.random.default_rng(0)
    for size in (1, 3, 9, 70):
        observed = rng.random((4, 50, size)) < 0.7
        index, component, seen = _patterns(observed)
        assert (seen[index] == observed).all() and (component[index] == np.arange(4)[:, None]).all()
        assert len(component) == len({(c, tuple(row)) for c in range(4) for row in observed[c]})


def test_the_first_order_hessian_is_used_only_where_the_misfit_dwarfs_its_error(monkeypatch):
    from factorasm.experiments.bench import random_problem
    from factorasm.factors import evidence

    states, obs, _ = random_problem(6, 40, 30, seed=3)
    default = PoseGraphFactor().score(obs, states)
    monkeypatch.setattr(evidence, "EXACT_HESSIAN_BELOW", np.inf)
    exact = PoseGraphFactor().score(obs, states)
    assert np.max(np.abs(default - exact) / np.maximum(1.0, np.abs(exact))) < 1e-3
