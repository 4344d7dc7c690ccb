"""The benchmarks beside the library (benchmarks/): their references are right, their runs small.

The plain dynamic programs (the textbook O(T D S^2) one and the standard O(T S^2 + T D S) one)
must equal the library and enumeration; the
one-Pose3-per-component GTSAM formulation must use GTSAM's conventions as its docstring states
and give the fast path's log-evidence; the benchmark runs measure what they say on tiny sizes;
and no benchmark touches a library cache.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from hypothesis import given

from benchmarks.component_graphs import ComponentGraphScorer, transported_covariance
from benchmarks.identify import identification_report, rank_outcomes
from benchmarks.reference_dp import reference_dp, standard_dp
from benchmarks.score import bench_score
from benchmarks.symmetry import bench_symmetry
from benchmarks.timing import interleaved
from factorasm.assembly import symmetry
from factorasm.assembly.labels import parse_paper_label, state_sequence
from factorasm.twins.common.simulated_poses import simulate_pose_observations
from factorasm.twins import TwinConfig
from factorasm.factors import PoseGraphFactor
from factorasm.geometry.lie import adjoint, se3_exp, se3_log
from factorasm.segmental import SemiMarkovCRF, Transitions
from tests.conftest import CHAIR_BUILD, ROOT
from tests.segmental.test_semimarkov import all_labellings, problems

CHAIR = ROOT / "models" / "ikea_chair.toml"


# ------------------------------------------------------------------- the plain DP reference
@pytest.mark.parametrize("plain_dp", [reference_dp, standard_dp])
@given(problem=problems())
def test_the_plain_dp_equals_the_library_and_enumeration(plain_dp, problem):
    crf, scores = problem
    log_z, viterbi = plain_dp(crf, scores, "log"), plain_dp(crf, scores, "max")
    values = np.array([crf.score(scores, s) for s in all_labellings(crf, scores.shape[0])])
    if not np.isfinite(values).any():
        assert np.isneginf(log_z.value) and np.isneginf(viterbi.value) and viterbi.segments is None
        return
    assert log_z.value == pytest.approx(crf.log_partition(scores), abs=1e-9)
    assert log_z.value == pytest.approx(np.logaddexp.reduce(values), abs=1e-9)
    assert viterbi.value == pytest.approx(values.max(), abs=1e-9)
    assert crf.score(scores, viterbi.segments) == pytest.approx(viterbi.value, abs=1e-9)
    assert viterbi.value == pytest.approx(crf.score(scores, crf.decode_segments(scores)), abs=1e-9)


@pytest.mark.parametrize("plain_dp", [reference_dp, standard_dp])
def test_the_plain_dp_equals_the_library_on_random_problems_beyond_enumeration(plain_dp):
    rng = np.random.default_rng(4)
    for trial in range(12):
        num_states, num_frames = int(rng.integers(2, 7)), int(rng.integers(20, 60))
        weights = rng.normal(size=(num_states, num_states))  # (-inf cases: the enumeration test)
        np.fill_diagonal(weights, -np.inf)
        src, dst = np.nonzero(np.isfinite(weights))
        transitions = Transitions.sparse(num_states, src, dst, weights[src, dst]) if trial % 2 else weights
        max_duration = rng.integers(1, 12, size=num_states)
        durations = np.log(rng.dirichlet(np.ones(max_duration.max()), size=num_states)) if trial % 3 else None
        crf = SemiMarkovCRF(transitions, rng.normal(size=num_states), rng.normal(size=num_states), max_duration,
                            durations, w_obs=rng.uniform(0.5, 2), w_seq=rng.uniform(0.5, 2), w_dur=rng.uniform(0.5, 2))
        scores = rng.normal(size=(num_frames, num_states))
        assert plain_dp(crf, scores, "log").value == pytest.approx(crf.log_partition(scores), abs=1e-9)
        viterbi = plain_dp(crf, scores, "max")
        assert viterbi.segments == crf.decode_segments(scores)  # continuous scores: no ties
        assert viterbi.value == pytest.approx(crf.score(scores, viterbi.segments), abs=1e-9)


# ------------------------------------------------------------ the strong GTSAM formulation
def test_gtsam_pose3_conventions_are_the_ones_the_transport_uses():
    rng = np.random.default_rng(0)
    offset, pose, xi = se3_exp(rng.normal(size=6)), se3_exp(rng.normal(size=6)), 0.1 * rng.normal(size=6)
    assert np.allclose(gtsam.Pose3(offset).AdjointMap(), adjoint(offset), atol=1e-12)  # [omega, v] order
    assert np.allclose(offset @ se3_exp(xi) @ np.linalg.inv(offset), se3_exp(adjoint(offset) @ xi), atol=1e-12)
    assert np.allclose(gtsam.Pose3.Expmap(xi).matrix(), se3_exp(xi), atol=1e-12)
    # z = X O Exp(xi)  =>  a prior on X at z O^-1 with covariance Ad Sigma Ad^T whitens xi exactly
    sigma = np.diag([0.03, 0.02, 0.04, 0.01, 0.02, 0.015]) ** 2
    measured = pose @ offset @ se3_exp(xi)
    noise = gtsam.noiseModel.Gaussian.Covariance(transported_covariance(offset, sigma))
    factor = gtsam.PriorFactorPose3(0, gtsam.Pose3(measured @ np.linalg.inv(offset)), noise)
    values = gtsam.Values()
    values.insert(0, gtsam.Pose3(pose))
    whitened_xi = xi @ np.linalg.solve(sigma, xi)
    # the prior's error is Log(m^-1 X) = -Ad_O xi exactly, so the whitened norm is xi^T Sigma^-1 xi
    assert np.allclose(factor.unwhitenedError(values), -adjoint(offset) @ xi, atol=1e-12)
    assert 2 * factor.error(values) == pytest.approx(whitened_xi, rel=1e-9)
    assert np.allclose(se3_log(np.linalg.inv(pose) @ measured @ np.linalg.inv(offset)), adjoint(offset) @ xi)


@pytest.fixture(scope="module")
def chair_build(chair):
    rows = [parse_paper_label(t, start=2.0 * i, end=2.0 * i + 1) for i, t in enumerate(CHAIR_BUILD)]
    return state_sequence(rows, chair)


@pytest.mark.parametrize("missing", [0.0, 0.3])
def test_one_pose3_per_component_gives_the_fast_paths_log_evidence(chair_build, missing):
    observations = simulate_pose_observations(chair_build, seed=1, missing=missing)
    fast = PoseGraphFactor(backend="fast").score(observations, chair_build)
    scorer = ComponentGraphScorer(chair_build, np.radians(2.0), 0.01, 8.0)
    strong = scorer.score(observations)
    assert strong.shape == fast.shape == (len(chair_build), len(chair_build))
    truth = np.arange(len(chair_build))
    relative = np.abs(strong - fast) / np.maximum(1.0, np.abs(fast))
    assert relative[truth, truth].max() < 1e-5  # each frame's true state (a good fit)
    near = fast >= fast.max(axis=1, keepdims=True) - 50.0  # hypotheses that fit about as well
    assert relative[near].max() < 1e-4
    assert np.array_equal(strong, scorer.score(observations))  # reused graphs, same answers


# ------------------------------------------------------------------------ benchmark runs
def test_interleaved_timing_warms_up_then_alternates():
    calls = []
    timings, values = interleaved({"a": lambda: calls.append("a") or 1, "b": lambda: calls.append("b") or 2}, 2,
                                  warm_up={"b": lambda: calls.append("warm b")})
    assert calls == ["a", "warm b", "a", "b", "a", "b"]
    assert values == {"a": 1, "b": 2} and all(len(t.runs) == 2 and t.best <= t.median for t in timings.values())


def test_the_symmetry_benchmark_leaves_the_fingerprint_cache_alone():
    symmetry._FINGERPRINT_CACHE[("sentinel", frozenset())] = "kept"
    result = bench_symmetry(CHAIR, 30, seed=1, repeats=2)
    assert symmetry._FINGERPRINT_CACHE.pop(("sentinel", frozenset())) == "kept"
    assert result["states"] == 30 and result["relabelled_lookups_found"] == 30
    assert result["keys_per_s"] > 0 and result["keys_per_s_fingerprints_cached"] > 0


def test_the_score_benchmark_times_each_path_and_checks_agreement():
    result = bench_score(CHAIR, seed=1, frames=2, repeats=1, max_actions=1, parallel_workers=(),
                         config=TwinConfig(participants=1))
    assert result["states"] == 11 and result["variants"] >= result["states"]
    assert set(result["paths"]) == {"fast", "fast_subset", "strong_gtsam", "per_part_gtsam", "per_part_gtsam_naive"}
    for figures in result["paths"].values():
        rates = figures["scores_per_s_per_state"]
        assert 0 < rates["median"] <= rates["best"] <= figures["scores_per_s_per_variant"]["best"]
    assert result["ratios"]["fast_over_strong_gtsam"] > 0
    agreement = result["agreement"]["strong_gtsam_vs_fast"]
    assert agreement["true_state_frames"] >= 1 and agreement["true_state_relative_max"] < 1e-5
    assert agreement["near_best_relative_max"] < 1e-3


def test_rank_outcomes_count_ties_and_expected_top1():
    scores = np.array([[1.0, 1.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    outcome = rank_outcomes(scores, np.array([0, 0, 0]))
    assert (outcome["unique_best"], outcome["tied"], outcome["beaten"]) == pytest.approx((1 / 3, 1 / 3, 1 / 3))
    assert outcome["expected_top1"] == pytest.approx((0.5 + 1.0 + 0.0) / 3)
    assert outcome["beaten_margin_max"] == 3.0


def test_the_identify_benchmark_uses_twin_frames_and_disjoint_tuning_videos():
    report = identification_report(CHAIR, seed=2, frames=24, tuning_frames=12, config=TwinConfig(participants=2),
                                   max_actions=2)
    assert report["twin"]["tuning_videos"] == ["p01_efficient", "p01_youtuber"]
    assert report["twin"]["evaluation_videos"] == ["p02_efficient", "p02_youtuber"]
    assert report["frames"] == 24 and report["hypotheses"]["reachable"]["states"] == 1 + 10 + 61
    for entry in report["hypotheses"].values():
        assert 0.0 <= entry["truth_absent"] <= 1.0
        for name in ("pose_graph", "pairwise"):
            outcome = entry[name]["all_frames"]
            if outcome["frames"]:
                assert outcome["unique_best"] + outcome["tied"] + outcome["beaten"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="at least 2 participants"):
        identification_report(CHAIR, config=TwinConfig(participants=1))
