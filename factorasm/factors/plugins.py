"""Factors of your own: plugin files and modules, and installed packages' entry points.

A plugin is a Python file or an importable module whose import registers factors
(:func:`~factorasm.factors.base.register_factor`). :func:`load_plugin` imports one:

- a path ``DIR/NAME.py`` is imported as the module ``NAME`` with ``DIR`` put first on
  ``sys.path``, so that worker processes (which inherit ``sys.path`` when spawned, and import a
  factor's module when they unpickle it) find the same module (first, so that no installed
  module of the same name stands in for it; keep plugin folders free of other modules);
- anything else is a module name (``mypackage.factors``).

Installed packages declare theirs in the ``factorasm.factors`` entry-point group
(``[project.entry-points."factorasm.factors"] near_parts = "mypackage.factors"``);
:func:`load_entry_points` imports every one, once, when a factor name is not found.
"""

from __future__ import annotations

import importlib
import sys
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType

from factorasm.errors import FactorConfigError

ENTRY_POINT_GROUP = "factorasm.factors"
_loaded_entry_points = False


def load_plugin(spec: str) -> ModuleType:
    """Import the plugin ``spec`` (a ``.py`` path or a module name; module docstring)."""
    path = Path(spec)
    if spec.endswith(".py") or path.is_file():
        if not path.is_file():
            raise FactorConfigError(f"plugin {spec}: no such file")
        folder = str(path.resolve().parent)
        if folder not in sys.path:
            sys.path.insert(0, folder)
        name = path.stem
        loaded = sys.modules.get(name)
        if loaded is not None and Path(getattr(loaded, "__file__", "") or "").resolve() != path.resolve():
            raise FactorConfigError(f"plugin {spec}: a different module named {name!r} is already imported "
                                    f"({loaded.__file__}); rename the plugin file")
    else:
        name = spec
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as error:
        if error.name == name:
            raise FactorConfigError(f"plugin {spec!r}: no such file or module") from None
        raise


def load_entry_points() -> None:
    """Import every module of the ``factorasm.factors`` entry-point group (once per process)."""
    global _loaded_entry_points
    if _loaded_entry_points:
        return
    _loaded_entry_points = True
    for point in entry_points(group=ENTRY_POINT_GROUP):
        try:
            point.load()
        except Exception as error:
            raise FactorConfigError(f"the {ENTRY_POINT_GROUP!r} entry point {getattr(point, 'name', point)!r} "
                                    f"failed to import: {error!r}") from error
