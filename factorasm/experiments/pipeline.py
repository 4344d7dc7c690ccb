"""Deprecated: moved to :mod:`factorasm.pipelines.pipeline` (issue 20); this alias goes in the next release."""

from factorasm._moved import forward

__getattr__ = forward("factorasm.experiments.pipeline", "factorasm.pipelines.pipeline")
