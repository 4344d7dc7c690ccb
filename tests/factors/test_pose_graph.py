"""The pose-graph factor: GTSAM against the closed form, the Occam term, symmetry, backends.

Agreement is checked against two references that do not start from the closed form's answer:
the GTSAM path (one Pose3 per part, tight between-factors) started from the identity and from a
perturbed true pose, and :func:`exact_rigid_evidence`, the rigid model's Laplace evidence from a
GTSAM graph with a single Pose3 per component and no tight joints (no library code in it)."""

from __future__ import annotations

import itertools

import gtsam
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from factorasm.assembly import AssemblyModel, AssemblyState, StateVocabulary, reachable_states, relabel
from factorasm.assembly.labels import parse_paper_label, state_sequence
from factorasm.assembly.symmetry import state_variants
from factorasm.data.format.observations import PoseObservations
from factorasm.twins.common.simulated_poses import simulate_pose_observations
from factorasm.errors import FactorConfigError
from factorasm.factors import PoseGraphFactor
from factorasm.factors.components import Component, ComponentIndex
from factorasm.factors.evidence import (
    information,
    log_prior_volume,
    procrustes_start,
    rigid_component_evidence,
)
from factorasm.factors.gtsam_graph import GraphNoise, component_evidence_over_frames
from factorasm.geometry.lie import se3_exp, so3_log
from tests.conftest import CHAIR_BUILD

Array = NDArray[np.float64]


SIGMA_ROT, SIGMA_TRANS = np.radians(2.0), 0.01
"""The factor's default observation noise (2 degrees, 1 cm), which the README's figures assume."""
LOG_VOLUME = log_prior_volume(8.0)
INFO = information(SIGMA_ROT, SIGMA_TRANS)
NOISE = GraphNoise(SIGMA_ROT, SIGMA_TRANS, False, np.radians(1.0), 0.005, "none", 1.0)

FAST_VS_GTSAM_NATS = 5e-5
"""README, "Agreement": on hypotheses that fit, the closed form and GTSAM agree to this many nats.

Measured on 17,739 chair component-frames (2 degrees, 1 cm; frames of each build state, each
build state up to it as the hypothesis, 0% and 30% of parts missing): closed form vs GTSAM at most
2.7e-5, closed form vs :func:`exact_rigid_evidence` at most 2.6e-5 and never above it (the
Procrustes optimum of the chordal cost is not the optimum of the geodesic residuals, so its
energy is a little higher), GTSAM vs the exact value at most 1.3e-5 (the tight joints)."""

FIRST_ORDER_RELATIVE = 4e-4
"""README, "How the Hessian is formed": where the fit is implausible the first-order log|H|
moves a score by at most this fraction of ``max(1, |score|)``. Measured: 3.2e-4 at most over
1.07 million chair scores (all 1,779 reachable states, 600 frames) and 2.9e-4 on random
6-part models; the ratio saturates because the dropped ``O(r^2)`` term and the energy both
grow as the squared residual (their ratio is of order ``sigma_rot^2``). In nats: up to 8."""

TIGHT_JOINTS_RELATIVE = 1e-5
"""GTSAM's tight between-factors (``TIGHT_SIGMA``) against the exact rigid evidence at the same
optimum, relative to ``max(1, |evidence|)``: measured at most 2.2e-6 on hypotheses that fit
badly, where the misfit loads the joints most."""


def chair_build(model: AssemblyModel) -> list[AssemblyState]:
    """The 9 states of :data:`CHAIR_BUILD`, empty to finished."""
    rows = [parse_paper_label(text, start=float(i), end=i + 0.5) for i, text in enumerate(CHAIR_BUILD)]
    return state_sequence(rows, model)


@pytest.fixture(scope="module")
def build(chair):
    return chair_build(chair)


def exact_rigid_evidence(offsets: Array, poses: Array, observed: NDArray[np.bool_], log_volume: float,
                         start: Array) -> tuple[float, Array]:
    """The rigid component's Laplace log-evidence and its optimum ``X*`` (4, 4), found by GTSAM's
    Levenberg-Marquardt from ``start`` on a graph with one Pose3, the component pose ``X``.

    The model: part ``p`` is at ``X T_p`` (``offsets`` (n, 4, 4)) and seen as
    ``y_p = X T_p Exp(e_p)``, ``e_p ~ N(0, S)``, ``S = diag(sigma_rot^2 I, sigma_trans^2 I)``.
    Moving the noise to the left of ``T_p``: ``y_p T_p^-1 = X Exp(Ad(T_p) e_p)``, so each seen
    part is a ``PriorFactorPose3`` on ``X`` with measurement ``z_p = y_p T_p^-1`` and covariance
    ``S_p = Ad(T_p) S Ad(T_p)^T``. Its whitened error ``|Log(z_p^-1 X)|^2_{S_p}`` equals
    ``|Log(x_p^-1 y_p)|^2_S`` (``Log(T A T^-1) = Ad(T) Log(A)``), its Hessian ``J^T S_p^-1 J`` is
    the rigid model's, and ``|S_p| = |S|`` (``det Ad = 1``). So, with ``E`` the graph error at
    the optimum and ``H`` its 6x6 Gauss-Newton Hessian,

        log p(y) = -log V - E - sum_p 1/2 log|2 pi S| + 6/2 log 2 pi - 1/2 log|H|

    with no tight joints and no closed form: an independent evaluation of what
    ``factorasm.factors.evidence`` computes."""
    sigmas = np.array([SIGMA_ROT] * 3 + [SIGMA_TRANS] * 3)
    graph = gtsam.NonlinearFactorGraph()
    normaliser = 0.0
    for p in np.flatnonzero(observed):
        offset = gtsam.Pose3(offsets[p])
        adjoint = offset.AdjointMap()
        covariance = adjoint @ np.diag(sigmas**2) @ adjoint.T
        model = gtsam.noiseModel.Gaussian.Covariance((covariance + covariance.T) / 2)
        graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(poses[p]).compose(offset.inverse()), model))
        normaliser += 0.5 * (6 * np.log(2 * np.pi) + 2 * np.log(sigmas).sum())
    values = gtsam.Values()
    values.insert(0, gtsam.Pose3(start))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    params.setMaxIterations(200)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    log_det = np.linalg.slogdet(graph.linearize(result).hessian()[0])[1]
    evidence = -log_volume - graph.error(result) - normaliser + 3 * np.log(2 * np.pi) - 0.5 * log_det
    return float(evidence), result.atPose3(0).matrix()


def simulate_with_truth(state: AssemblyState, num_frames: int, seed: int,
                        missing: float = 0.0) -> tuple[PoseObservations, Array]:
    """Observations of ``state`` as :func:`simulate_pose_observations` makes them (a random
    pose per component per frame, 2 degrees and 1 cm of right-multiplied noise, parts missing
    at random) and the true part poses (T, N, 4, 4) behind them, to start GTSAM from."""
    rng = np.random.default_rng(seed)
    model = state.model
    truth = np.zeros((num_frames, len(model.part_names), 4, 4))
    noisy = np.zeros_like(truth)
    for t in range(num_frames):
        for members in state.components:
            world = np.eye(4)
            world[:3, :3] = Rotation.random(random_state=rng).as_matrix()
            world[:3, 3] = rng.uniform(-1.0, 1.0, 3)
            offsets = state.component_poses(members[0]) if len(members) > 1 else {members[0]: np.eye(4)}
            for part in members:
                k = model.part_index[part]
                truth[t, k] = world @ offsets[part]
                noise = np.concatenate([rng.normal(size=3) * SIGMA_ROT, rng.normal(size=3) * SIGMA_TRANS])
                noisy[t, k] = truth[t, k] @ se3_exp(noise)
    observed = rng.random(truth.shape[:2]) >= missing
    return PoseObservations.create(model.part_names, noisy, observed), truth


def perturbed(poses: Array, rot_rad: float, trans_m: float, seed: int) -> Array:
    """``poses @ Exp(xi)``, ``xi`` Gaussian with these sigmas per rotation / translation axis."""
    rng = np.random.default_rng(seed)
    xi = np.concatenate([rng.normal(size=(len(poses), 3)) * rot_rad,
                         rng.normal(size=(len(poses), 3)) * trans_m], axis=1)
    return poses @ se3_exp(xi)


def multi_part_components(state: AssemblyState) -> list[Component]:
    """``state``'s components of two or more parts (singletons are exact on either path)."""
    index = ComponentIndex()
    return [index.components[key] for key in index.add(state) if index.components[key].size > 1]


def component_inputs(component: Component, obs: PoseObservations, truth: Array, least_seen: int):
    """Poses (F, n, 4, 4), seen (F, n), the true pose of the component's root part (F, 4, 4), the
    closed form's evidence (F,) and its Procrustes optimum (F, 4, 4), over the F frames where at
    least ``least_seen`` of its parts are seen."""
    parts = list(component.parts)
    keep = obs.observed[:, parts].sum(axis=1) >= least_seen
    poses, seen = obs.poses[keep][:, parts], obs.observed[keep][:, parts]
    batch = (component.offsets[None, None], poses[None], seen[None], INFO)
    fast = rigid_component_evidence(*batch, LOG_VOLUME)[0]
    return poses, seen, truth[keep][:, parts[0]], fast, procrustes_start(*batch)[0]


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
    np.testing.assert_allclose(fast, exact, rtol=0, atol=FAST_VS_GTSAM_NATS)
    naive = PoseGraphFactor(backend="gtsam").score_per_hypothesis(obs.frames(slice(0, 2)), hypotheses[:4])
    np.testing.assert_allclose(naive, exact[:2, :4], atol=1e-8)


@pytest.mark.parametrize("missing", [0.0, 0.3])
def test_gtsam_started_anywhere_in_the_basin_agrees_with_the_closed_form(build, missing):
    """Hypotheses that fit (the true state and sub-states of it): GTSAM from the identity, from
    a perturbed truth and from the closed form, and the exact one-Pose3 evidence, all agree with
    the closed form to ``FAST_VS_GTSAM_NATS``, the closed form being the lower (its optimum is
    the chordal one). Levenberg-Marquardt from the identity can stop elsewhere when the optimum
    is nearly a half turn away (the cut locus of ``Log``, where the geodesic residual is not
    smooth: 1 of 17,739 chair component-frames measured, 178 degrees away). Within 10 degrees
    of a half turn the test only asks that it never ends above the closed form."""
    obs, truth = simulate_with_truth(build[8], 10, seed=21, missing=missing)
    for hypothesis in (build[2], build[5], build[8]):
        for component in multi_part_components(hypothesis):
            poses, seen, true_root, fast, closed_form = component_inputs(component, obs, truth, least_seen=1)
            starts = {"closed form": closed_form, "identity": np.tile(np.eye(4), (len(poses), 1, 1)),
                      "perturbed truth": perturbed(true_root, 0.5, 0.2, seed=22)}
            exact = np.array([
                exact_rigid_evidence(component.offsets, poses[t], seen[t], LOG_VOLUME, start)[0]
                for t, start in enumerate(starts["perturbed truth"])])
            assert (fast <= exact + 1e-9).all()
            np.testing.assert_allclose(fast, exact, rtol=0, atol=FAST_VS_GTSAM_NATS)
            half_turn = np.degrees(np.linalg.norm(so3_log(closed_form[:, :3, :3]), axis=-1)) > 170.0
            for name, start in starts.items():
                value = component_evidence_over_frames(component, poses, seen, None, start, NOISE, LOG_VOLUME)
                trapped = half_turn if name == "identity" else np.zeros_like(half_turn)
                np.testing.assert_allclose(value[~trapped], fast[~trapped], rtol=0, atol=FAST_VS_GTSAM_NATS,
                                           err_msg=name)
                assert (value[trapped] <= fast[trapped] + FAST_VS_GTSAM_NATS).all()


def test_on_implausible_hypotheses_the_closed_form_bounds_gtsam_from_below(build):
    """Hypotheses far from the data (parts joined that lie apart) and wrongly labelled ones (the
    finished chair with beams swapped or turned, seen as the labelled chair). The Laplace
    evidence is then taken at one of several local optima, and the closed form's Procrustes
    optimum is none of them: rotation residuals are large, so chordal and geodesic costs part.

    - GTSAM started at the exact optimum gives the exact evidence (``TIGHT_JOINTS_RELATIVE``):
      its normalisers and log-determinant are right however hard the misfit loads the joints.
    - From the closed form, the identity or a perturbed truth, GTSAM never beats the best
      optimum the exact evaluation finds from those starts, and from the closed form it never
      ends below the closed form (Levenberg-Marquardt only descends).
    - The closed form never claims more than the best optimum found, beyond what its
      first-order Hessian moves (``FIRST_ORDER_RELATIVE``). It is below by the README's
      measured gaps, relative to the best optimum: medians 7% far from the data and 20% for
      wrong labellings, at most 47% and 79%, over 296 and 672 component-frames with eight
      starts each; this smaller sample (three starts) gives 6.8% and 19.8%, at most 35% and
      50%, and the test brackets them."""
    far_obs, far_truth = simulate_with_truth(build[1], 8, seed=31)
    wrong_obs, wrong_truth = simulate_with_truth(build[8], 4, seed=32)
    cases = {"far": [(far_obs, far_truth, build[8]), (far_obs, far_truth, build[5])],
             "wrong": [(wrong_obs, wrong_truth, v) for v in state_variants(build[8])[1:]]}
    gaps = {}
    for kind, items in cases.items():
        gaps[kind] = []
        for obs, truth, hypothesis in items:
            for component in multi_part_components(hypothesis):
                poses, seen, true_root, fast, closed_form = component_inputs(
                    component, obs, truth, least_seen=2)
                starts = [closed_form, np.tile(np.eye(4), (len(poses), 1, 1)),
                          perturbed(true_root, 0.3, 0.1, seed=33)]
                exact = [[exact_rigid_evidence(component.offsets, poses[t], seen[t], LOG_VOLUME, s[t])
                          for t in range(len(poses))] for s in starts]
                exact_values = np.array([[value for value, _ in row] for row in exact])
                best = exact_values.max(axis=0)
                scale = np.maximum(1.0, np.abs(best))
                optimum = np.stack([pose for _, pose in exact[0]])
                at_optimum = component_evidence_over_frames(
                    component, poses, seen, None, optimum, NOISE, LOG_VOLUME)
                np.testing.assert_allclose(at_optimum, exact_values[0], rtol=TIGHT_JOINTS_RELATIVE)
                for k, start in enumerate(starts):
                    value = component_evidence_over_frames(
                        component, poses, seen, None, start, NOISE, LOG_VOLUME)
                    assert (value <= best + TIGHT_JOINTS_RELATIVE * scale).all()
                    if k == 0:
                        assert (value >= fast - FIRST_ORDER_RELATIVE * np.maximum(1.0, np.abs(fast))).all()
                assert (fast <= best + FIRST_ORDER_RELATIVE * scale).all()
                gaps[kind].append((best - fast) / np.abs(best))
    far, wrong = np.concatenate(gaps["far"]), np.concatenate(gaps["wrong"])
    assert 0.03 < np.median(far) < 0.15 and far.max() < 0.6
    assert 0.1 < np.median(wrong) < 0.35 and wrong.max() < 0.9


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
    assert empty[0, 0] == pytest.approx(-6 * log_prior_volume(8.0), abs=1e-12)  # six free, observed parts
    # A component with one part seen fits it exactly: -log V, the normalisers and log|H| cancel.
    chair_obs = simulate_pose_observations([build[8]] * 3, seed=2)
    one_seen = chair_obs.observed & (np.arange(6) == chair.part_index["seat"])
    for backend in ("fast", "gtsam"):
        alone = PoseGraphFactor(backend=backend, symmetry="representative").score(
            PoseObservations.create(chair_obs.parts, chair_obs.poses, one_seen), [build[8]])
        np.testing.assert_allclose(alone[:, 0], -log_prior_volume(8.0), atol=1e-9)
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


def test_the_first_order_hessian_is_used_only_where_the_misfit_dwarfs_its_error(chair, monkeypatch):
    """Every labelled hypothesis of up to three actions scored on frames of random ones: with
    the first-order log|H| beyond ``EXACT_HESSIAN_BELOW`` and with exact Jacobians everywhere,
    scores agree to ``FIRST_ORDER_RELATIVE`` of ``max(1, |score|)`` (README's figure), and
    exactly on each frame's true state (a fit that plausible is always formed exactly)."""
    from factorasm.factors import evidence

    states = list(StateVocabulary(chair, reachable_states(chair, max_actions=3)))
    rng = np.random.default_rng(3)
    shown = rng.integers(len(states), size=30)
    obs = simulate_pose_observations([states[k] for k in shown], seed=13, missing=0.1)
    factor = PoseGraphFactor(symmetry="representative")
    default = factor.score(obs, states)
    monkeypatch.setattr(evidence, "EXACT_HESSIAN_BELOW", np.inf)
    exact = factor.score(obs, states)
    relative = np.abs(default - exact) / np.maximum(1.0, np.abs(exact))
    assert relative.max() < FIRST_ORDER_RELATIVE
    assert relative.max() > FIRST_ORDER_RELATIVE / 4  # the first-order form was used, near its worst
    np.testing.assert_array_equal(default[np.arange(len(shown)), shown], exact[np.arange(len(shown)), shown])
