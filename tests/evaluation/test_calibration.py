"""Reliability bins, the expected calibration error and temperature scaling
(factorasm.evaluation.calibration) on draws whose calibration is known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import softmax

from factorasm.errors import FactorasmError
from factorasm.evaluation.calibration import ReliabilityBins, fit_temperature, tempered


def _draw(seed: int, frames: int = 20_000, classes: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Logits and labels drawn from ``softmax(logits)``: that softmax is calibrated."""
    rng = np.random.default_rng(seed)
    logits = rng.normal(scale=2.0, size=(frames, classes))
    probabilities = softmax(logits, axis=1)
    labels = (probabilities.cumsum(axis=1) < rng.random((frames, 1))).sum(axis=1)
    return logits, labels


def test_calibrated_posteriors_have_a_small_ece_and_overconfident_ones_a_large_one():
    logits, labels = _draw(0)
    calibrated = ReliabilityBins.of(softmax(logits, axis=1), labels)
    overconfident = ReliabilityBins.of(softmax(3 * logits, axis=1), labels)
    assert calibrated.ece() < 1.5 and overconfident.ece() > 10  # the control: the same labels, 3x the logits
    confidence, accuracy, frames = calibrated.curve()
    assert frames.sum() == len(labels) and np.all(np.diff(confidence) > 0)
    np.testing.assert_allclose(accuracy, confidence, atol=0.05)


def test_the_fitted_temperature_undoes_a_known_overconfidence_and_lowers_the_ece():
    logits, labels = _draw(1)
    overconfident = softmax(3 * logits, axis=1)  # the calibrated posterior to the power 3, renormalised
    temperature = fit_temperature([overconfident[:10_000]], [labels[:10_000]])
    assert temperature == pytest.approx(3.0, rel=0.08)
    held_out = slice(10_000, None)
    before = ReliabilityBins.of(overconfident[held_out], labels[held_out]).ece()
    after = ReliabilityBins.of(tempered(overconfident[held_out], temperature), labels[held_out]).ece()
    assert after < before / 4
    np.testing.assert_array_equal(tempered(overconfident, temperature).argmax(axis=1), overconfident.argmax(axis=1))
    timid = softmax(logits / 2, axis=1)
    assert fit_temperature([timid], [labels]) == pytest.approx(0.5, rel=0.08)


def test_bins_add_up_and_survive_json_and_bad_marginals_are_refused():
    logits, labels = _draw(2, frames=400)
    marginals = softmax(logits, axis=1)
    whole = ReliabilityBins.of(marginals, labels)
    parts = ReliabilityBins.of(marginals[:150], labels[:150]) + ReliabilityBins.of(marginals[150:], labels[150:])
    assert parts.ece() == pytest.approx(whole.ece(), abs=1e-12)
    assert ReliabilityBins.from_json(whole.to_json()).ece() == whole.ece()
    assert np.isnan(ReliabilityBins.empty().ece())
    with pytest.raises(FactorasmError, match="marginals must be"):
        ReliabilityBins.of(marginals[:10], labels)
    with pytest.raises(FactorasmError, match=r"row 3"):
        ReliabilityBins.of(np.where(np.arange(400)[:, None] == 3, np.nan, marginals), labels)
    impossible = np.zeros_like(marginals)
    impossible[np.arange(400), (labels + 1) % 5] = 1.0  # the true class has probability 0 everywhere
    with pytest.raises(FactorasmError, match="no temperature to fit"):
        fit_temperature([impossible], [labels])
