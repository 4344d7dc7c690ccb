"""Deprecated module paths of the layout before issue 20, kept importable for one release.

:data:`MOVED` maps each old dotted path to the module that holds its code now. ``import
factorasm`` installs :class:`MovedFinder` first on ``sys.meta_path``; importing an old path warns
once (``DeprecationWarning``, naming the new path) and binds the old name to the new module
itself, so ``from factorasm.experiments.pipeline import load`` gives the very same ``load``.
No module of the package imports an old path (``tests/test_layering.py`` checks it), so the
aliases add no edge to the layering.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import ModuleType

MOVED: dict[str, str] = {
    "factorasm.experiments.executors": "factorasm.executors",
    "factorasm.geometry.ldraw": "factorasm.geometry.formats.ldraw",
    "factorasm.geometry.meshes": "factorasm.geometry.formats.meshes",
    "factorasm.data.dataset": "factorasm.data.format.dataset",
    "factorasm.data.streams": "factorasm.data.format.streams",
    "factorasm.data.observations": "factorasm.data.format.observations",
    "factorasm.data.scores": "factorasm.data.readers.scores",
    "factorasm.data.ikea_asm": "factorasm.data.readers.ikea_asm",
    "factorasm.data.assembly101": "factorasm.data.readers.assembly101",
    "factorasm.data.markers": "factorasm.data.sensing.markers",
    "factorasm.data.simulated_poses": "factorasm.twins.common.simulated_poses",
    "factorasm.data.synthetic": "factorasm.twins",
    "factorasm.data.synthetic.motion": "factorasm.twins.common.motion",
    "factorasm.data.synthetic.config": "factorasm.twins.chair.config",
    "factorasm.data.synthetic.cache": "factorasm.twins.cache",
    "factorasm.data.synthetic.audit": "factorasm.twins.common.audit",
    "factorasm.data.synthetic.imu_audit": "factorasm.twins.common.imu_audit",
    "factorasm.data.synthetic.builds": "factorasm.twins.chair.builds",
    "factorasm.data.synthetic.chair": "factorasm.twins.chair.twin",
    "factorasm.data.synthetic.sensors": "factorasm.twins.chair.sensors",
    "factorasm.data.synthetic.rgbd": "factorasm.twins.blocks.rgbd",
    "factorasm.data.synthetic.structured_light": "factorasm.twins.blocks.structured_light",
    "factorasm.data.synthetic.blocks": "factorasm.twins.blocks",
    **{f"factorasm.data.synthetic.blocks.{name}": f"factorasm.twins.blocks.{name}"
       for name in ("bricks", "builder", "config", "imu", "scene", "statistics", "targets", "twin")},
    "factorasm.experiments.pipeline": "factorasm.pipelines.pipeline",
    "factorasm.experiments.segmenter": "factorasm.pipelines.segmenter",
    "factorasm.experiments.pipeline_files": "factorasm.pipelines.files",
    "factorasm.experiments.protocol": "factorasm.pipelines.protocol",
    "factorasm.experiments.corpus": "factorasm.pipelines.corpus",
    "factorasm.experiments.baselines": "factorasm.pipelines.baselines",
    "factorasm.experiments.metrics": "factorasm.evaluation.metrics",
    "factorasm.experiments.actions": "factorasm.evaluation.actions",
    "factorasm.experiments.report": "factorasm.evaluation.report",
    "factorasm.experiments.seeds": "factorasm.evaluation.seeds",
}
"""Old module path -> the module that holds its code now (issue 20's move)."""


class MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old paths of :data:`MOVED` (and only those) and loads each as its new module."""

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self, is_package=True)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return None  # a blank module, replaced in sys.modules by the new one in exec_module

    def exec_module(self, module: ModuleType) -> None:
        old, new = module.__name__, MOVED[module.__name__]
        warnings.warn(f"{old} moved to {new}; import it from there (the old path goes in the next release)",
                      DeprecationWarning, stacklevel=2)  # the importer (warnings skips importlib's frames)
        sys.modules[old] = importlib.import_module(new)  # the import statement returns what sys.modules holds


def install() -> None:
    """Put :class:`MovedFinder` first on ``sys.meta_path`` (once)."""
    if not any(isinstance(finder, MovedFinder) for finder in sys.meta_path):
        sys.meta_path.insert(0, MovedFinder())
