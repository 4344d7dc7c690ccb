"""Deprecated: moved to :mod:`factorasm.twins` (issue 20); this alias goes in the next release."""

from factorasm._moved import forward

__getattr__ = forward("factorasm.data.synthetic", "factorasm.twins")
