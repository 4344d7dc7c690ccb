"""What a cross-validation run reports (:mod:`factorasm.experiments.outputs`)."""

from __future__ import annotations

import numpy as np

from factorasm.experiments.outputs import REPORTED_DIGITS, reported_parameters


def test_fitted_parameters_are_reported_where_every_machine_agrees():
    # Two fits that differ only in the last bit (another BLAS kernel) report the same number.
    value = -6.788693069646049
    neighbour = float(np.nextafter(value, 0.0))
    assert value != neighbour
    assert reported_parameters({"log_prior_volume_m3": value}) == reported_parameters({"log_prior_volume_m3": neighbour})
    # ...and the report keeps REPORTED_DIGITS significant digits, not fewer.
    reported = reported_parameters({"lam": 123.456789123, "alpha": 1.5e-7})
    assert reported == {"lam": 123.456789, "alpha": 1.5e-7}
    assert len(f"{reported['lam']:.{REPORTED_DIGITS}g}".replace(".", "")) == REPORTED_DIGITS
