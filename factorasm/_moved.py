"""Deprecated module paths of the layout before issue 20, kept working for one release."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from typing import Any


def forward(old: str, new: str) -> Callable[[str], Any]:
    """A module ``__getattr__`` for the old module ``old`` that warns once and reads names from ``new``.

    The new module is imported when a name is first read, so an alias never imports against the
    layering at import time (``factorasm.data.synthetic`` would otherwise import ``factorasm.twins``).
    """
    warned = []

    def __getattr__(name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        if not warned:
            warnings.warn(f"{old} moved to {new}; import it from there (the old path goes in the next release)",
                          DeprecationWarning, stacklevel=2)
            warned.append(True)
        return getattr(importlib.import_module(new), name)

    return __getattr__
