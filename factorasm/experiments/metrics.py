"""Deprecated: moved to :mod:`factorasm.evaluation.metrics` (issue 20); this alias goes in the next release."""

from factorasm._moved import forward

__getattr__ = forward("factorasm.experiments.metrics", "factorasm.evaluation.metrics")
