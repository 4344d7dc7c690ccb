"""Duration tables: histogram and parametric families, truncated, renormalised, smoothed."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.errors import SegmentalInputError
from factorasm.segmental import DURATION_FAMILIES, fit_crf, fit_duration_log_prob


def moments(log_prob: np.ndarray) -> tuple[float, float]:
    p = np.exp(log_prob[np.isfinite(log_prob)])
    d = np.arange(1, p.size + 1)
    mean = float((p * d).sum())
    return mean, float((p * (d - mean) ** 2).sum())


@pytest.mark.parametrize("family", DURATION_FAMILIES)
def test_every_family_is_a_distribution_on_one_to_the_bound(family):
    rng = np.random.default_rng(0)
    observed = [rng.integers(1, 30, size=50), [4, 4, 5], []]
    table = fit_duration_log_prob(observed, [40, 10, 25], family, smoothing=0.5)
    assert table.shape == (3, 40)
    for state, bound in enumerate([40, 10, 25]):
        np.testing.assert_allclose(np.exp(table[state, :bound]).sum(), 1.0, atol=1e-12)
        assert np.isneginf(table[state, bound:]).all()
        assert np.isfinite(table[state, :bound]).all()  # smoothing > 0 leaves no duration impossible


def test_histogram_is_lidstone_smoothed_counts():
    table = fit_duration_log_prob([[1, 3, 3]], [4], "histogram", smoothing=1.0)
    np.testing.assert_allclose(np.exp(table[0]), np.array([2, 1, 3, 1]) / 7)
    exact = fit_duration_log_prob([[1, 3, 3]], [4], "histogram", smoothing=0.0)
    np.testing.assert_allclose(np.exp(exact[0]), [1 / 3, 0, 2 / 3, 0])


def test_parametric_families_match_the_sample_moments():
    rng = np.random.default_rng(1)
    poisson = 1 + rng.poisson(12.0, size=4000)
    mean, _ = moments(fit_duration_log_prob([poisson], [200], "poisson", smoothing=0.0)[0])
    assert mean == pytest.approx(poisson.mean(), rel=1e-6)
    dispersed = 1 + rng.negative_binomial(3, 0.2, size=4000)  # mean 12, variance 60
    mean, variance = moments(fit_duration_log_prob([dispersed], [400], "negative_binomial", smoothing=0.0)[0])
    assert mean == pytest.approx(dispersed.mean(), rel=1e-3)
    assert variance == pytest.approx(dispersed.var(), rel=1e-2)
    lengths = np.maximum(1, np.round(np.exp(rng.normal(2.5, 0.4, size=4000)))).astype(int)
    table = fit_duration_log_prob([lengths], [200], "lognormal", smoothing=0.0)[0]
    median = 1 + np.searchsorted(np.cumsum(np.exp(table)), 0.5)
    assert median == pytest.approx(np.median(lengths), abs=1)
    point = fit_duration_log_prob([[6, 6, 6]], [10], "lognormal", smoothing=0.0)[0]
    assert np.exp(point[5]) == pytest.approx(1.0)


def test_an_unseen_state_borrows_the_pooled_lengths():
    table = fit_duration_log_prob([[2, 2, 4], []], [5, 5], "histogram", smoothing=0.0)
    np.testing.assert_allclose(table[0], table[1])


def test_fit_crf_takes_a_family_or_none():
    sequences = [np.array([0] * 5 + [1] * 3 + [2] * 7), np.array([0] * 4 + [1] * 2 + [2] * 9)]
    for family in DURATION_FAMILIES:
        crf = fit_crf(sequences, 3, max_duration=12, durations=family)
        assert crf.duration_log_prob.shape == (3, 12)
        assert crf.decode(np.zeros((15, 3))).tolist()[0] == 0
    assert fit_crf(sequences, 3, durations=None).duration_log_prob is None


def test_bad_duration_input_names_the_choices():
    with pytest.raises(SegmentalInputError, match="choose one of histogram, poisson"):
        fit_duration_log_prob([[1]], [3], "weibull")
    with pytest.raises(SegmentalInputError, match="smoothing must be finite and >= 0"):
        fit_duration_log_prob([[1]], [3], "histogram", smoothing=-1)
    with pytest.raises(SegmentalInputError, match="at least one observed segment"):
        fit_duration_log_prob([[], []], [3, 3], "poisson")
    with pytest.raises(SegmentalInputError, match="2 states of lengths for 1 bounds"):
        fit_duration_log_prob([[1], [2]], [3], "poisson")
    with pytest.raises(SegmentalInputError, match="choose one of"):
        fit_crf([np.array([0, 1])], 2, durations="gamma")
