"""Deprecated: moved to :mod:`factorasm.data.format.dataset` (issue 20); this alias goes in the next release."""

from factorasm._moved import forward

__getattr__ = forward("factorasm.data.dataset", "factorasm.data.format.dataset")
