"""The package's layering, from an AST scan of every module under factorasm/ (issue 20).

Every ``import x``, ``from x import y`` (``y`` itself a submodule where it is one),
``importlib.import_module("literal")`` (an f-string: its literal head), ``__import__("literal")``
counts, at module level and
inside functions alike (a lazy import is still a circle or an upward reach); imports under
``if TYPE_CHECKING:`` are not runtime imports and are skipped. An edge goes to the most specific
module named (``from a.b import c`` is ``a.b.c`` where that is a module, ``a.b`` otherwise); the
parent packages that Python initialises on the way are not edges (as grimp and import-linter
count them). The scan fails on

- any import cycle between factorasm modules (every cycle is named, module by module);
- any import against the ranks below: a module may import its own rank or lower, and
  ``segmental`` (a leaf) only ``errors``, ``evaluation`` only ``assembly``, ``segmental`` and the
  utilities;
- any import of ``benchmarks``, which sits beside the package and is never imported by it.

The ranks are those of the README's "What is here". One deviation from the issue:
``evaluation`` sits below ``pipelines``, because the estimators choose their weights by the
evaluation metrics (as scikit-learn's ``model_selection`` uses ``metrics``).

The scanner is plain functions over a ``{module: {imported module, ...}}`` mapping, so the control
tests run it on a small synthetic package with a cycle and an upward import.
"""

from __future__ import annotations

import ast
import importlib
import sys
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGE = "factorasm"

RANKS: dict[str, int] = {
    "": 0, "errors": 0, "csvtables": 0, "files": 0, "text": 0, "processes": 0, "executors": 0, "_moved": 0,
    "assembly": 1, "geometry": 1, "segmental": 1,
    "data": 2,
    "twins": 3,
    "factors": 4,
    "evaluation": 5,
    "pipelines": 6,
    "experiments": 7,
    "cli": 8, "__main__": 8,
}
"""Rank of each top-level name under factorasm/ ("" is factorasm/__init__.py itself)."""

UTILITIES = frozenset(name for name, rank in RANKS.items() if rank == 0)

ONLY: dict[str, frozenset[str]] = {
    "segmental": frozenset({"segmental", "errors"}),
    "evaluation": frozenset({"evaluation", "assembly", "segmental"}) | UTILITIES,
}
"""Layers that may import only the listed top-level names, whatever their rank: segmental is a
leaf, and evaluation (below pipelines, above twins and factors by rank only) scores label
sequences, so it needs the algebra and the segments but no data, twin or factor."""

OUTSIDE = ("benchmarks",)
"""Top-level packages beside factorasm/ that the library never imports."""

ALIAS_EXCEPTIONS: dict[tuple[str, str], str] = {}
"""Edges exempt from the layering, each with why: none. The deprecated module paths of the old
layout (factorasm._moved.MOVED) are strings a meta-path finder resolves, not imports, and no
module of the package imports an old path (tested below)."""


# ---------------------------------------------------------------- the scanner

def module_name(path: Path, root: Path) -> str:
    """The dotted name of the module at ``path`` (``root`` holds the top-level package folder)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _literal_prefix(node: ast.expr) -> str | None:
    """The module a string argument names: a literal, or an f-string's literal head up to its last dot."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr) and node.values and isinstance(node.values[0], ast.Constant):
        head = str(node.values[0].value)
        return head.rpartition(".")[0] or None
    return None


class _Imports(ast.NodeVisitor):
    """Collects (module, names) pairs of one module's runtime imports, at any depth."""

    def __init__(self, module: str, is_package: bool) -> None:
        self.package = module if is_package else module.rpartition(".")[0]
        self.found: list[tuple[str, tuple[str, ...]]] = []

    def visit_If(self, node: ast.If) -> None:
        if not _is_type_checking(node.test):
            self.visit(node.test)
            for child in node.body:
                self.visit(child)
        for child in node.orelse:
            self.visit(child)

    def visit_Import(self, node: ast.Import) -> None:
        self.found.extend((alias.name, ()) for alias in node.names)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = node.module or ""
        if node.level:
            anchor = self.package.split(".")
            anchor = anchor[: len(anchor) - (node.level - 1)]
            base = ".".join([*anchor, base] if base else anchor)
        self.found.append((base, tuple(alias.name for alias in node.names)))

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
        if name in ("import_module", "__import__") and node.args:
            target = _literal_prefix(node.args[0])
            if target:
                self.found.append((target, ()))
        self.generic_visit(node)


def imports_of(source: str, module: str, is_package: bool, known: Iterable[str]) -> set[str]:
    """The modules that ``module``'s source imports at run time, resolved against ``known`` modules.

    A name inside the package resolves to the longest known module that prefixes it (an attribute
    imported from a module is an edge to that module); names outside the package stay as written
    at their top level (``numpy``, ``benchmarks``)."""
    known = set(known)
    visitor = _Imports(module, is_package)
    visitor.visit(ast.parse(source))
    top = module.split(".")[0]
    edges: set[str] = set()
    for base, names in visitor.found:
        candidates = [f"{base}.{n}" for n in names if n != "*"] or [base]
        for candidate in candidates:
            if candidate.split(".")[0] != top:
                edges.add(candidate.split(".")[0])
                continue
            parts = candidate.split(".")
            while parts and ".".join(parts) not in known:
                parts.pop()
            if parts and ".".join(parts) != module:
                edges.add(".".join(parts))
    return edges


def scan_package(root: Path, package: str = PACKAGE) -> dict[str, set[str]]:
    """``{module: modules it imports}`` for every ``.py`` file under ``root / package``."""
    paths = sorted((root / package).rglob("*.py"))
    names = {path: module_name(path, root) for path in paths}
    known = set(names.values())
    return {names[p]: imports_of(p.read_text(), names[p], p.name == "__init__.py", known) for p in paths}


def internal_graph(graph: Mapping[str, set[str]]) -> dict[str, set[str]]:
    """The graph restricted to the scanned modules."""
    return {m: {t for t in targets if t in graph} for m, targets in graph.items()}


def _components(graph: Mapping[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of ``graph`` (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[set[str]] = []

    def strongconnect(v: str) -> None:   # recursion depth <= number of modules (~100)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            components.append(component)

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return components


def _shortest_cycle(graph: Mapping[str, set[str]], start: str, within: set[str]) -> list[str]:
    """A shortest cycle from ``start`` back to it inside ``within`` (breadth-first; one exists)."""
    paths = {start: [start]}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph[v] & within):
            if w == start:
                return [*paths[v], start]
            if w not in paths:
                paths[w] = [*paths[v], w]
                queue.append(w)
    raise AssertionError(f"{start} is on no cycle inside {sorted(within)}")


def find_cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """Import cycles between the scanned modules, each with its first module repeated at the end.

    For every strongly connected component with a circle, a shortest cycle through each of its
    modules, rotated to start at its smallest name and without repeats: every module on a circle
    shows up, and so does every circle of a component shaped like a star (a <-> b <-> c)."""
    graph = internal_graph(graph)
    cycles: set[tuple[str, ...]] = set()
    for component in _components(graph):
        if len(component) == 1 and not graph[next(iter(component))] & component:
            continue
        for module in component:
            cycle = _shortest_cycle(graph, module, component)[:-1]
            first = cycle.index(min(cycle))
            cycles.add(tuple(cycle[first:] + cycle[:first]))
    return sorted([*cycle, cycle[0]] for cycle in cycles)


def layer(module: str) -> str:
    """The top-level name under the package that ``module`` belongs to ("" for the package itself)."""
    return module.split(".")[1] if module.count(".") else ""


def layering_violations(graph: Mapping[str, set[str]], ranks: Mapping[str, int] = RANKS,
                        only: Mapping[str, frozenset[str]] = ONLY,
                        exceptions: Mapping[tuple[str, str], str] = ALIAS_EXCEPTIONS) -> list[str]:
    """Every edge between scanned modules that goes to a higher rank or outside a layer's ``only`` set.

    A module whose layer has no rank is itself a violation (a new top-level folder needs one)."""
    problems = []
    for module in sorted(graph):
        source = layer(module)
        if source not in ranks:
            problems.append(f"{module}: layer {source!r} has no rank (add it to RANKS)")
            continue
        for target in sorted(graph[module]):
            if target not in graph or (module, target) in exceptions:
                continue
            dest = layer(target)
            if dest not in ranks:
                continue                    # reported as the target's own problem
            if source in only and dest not in only[source]:
                allowed = ", ".join(sorted(only[source]))
                problems.append(f"{module} -> {target}: {source} may import only {allowed}")
            elif ranks[dest] > ranks[source]:
                problems.append(f"{module} -> {target}: rank {ranks[source]} ({source or PACKAGE}) imports "
                                f"rank {ranks[dest]} ({dest})")
    return problems


def outside_imports(graph: Mapping[str, set[str]], outside: Iterable[str] = OUTSIDE) -> list[str]:
    """Every import of a package that sits beside the library (``benchmarks``)."""
    outside = tuple(outside)
    return [f"{module} -> {target}: the library never imports {target.split('.')[0]}/"
            for module in sorted(graph) for target in sorted(graph[module]) if target.split(".")[0] in outside]


def violations(graph: Mapping[str, set[str]]) -> list[str]:
    """All three checks' findings, one line each."""
    return ([f"import cycle: {' -> '.join(cycle)}" for cycle in find_cycles(graph)]
            + [f"against the layering: {p}" for p in layering_violations(graph)]
            + [f"outside: {p}" for p in outside_imports(graph)])


# ---------------------------------------------------------------- the real package

@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return scan_package(ROOT)


def test_the_scan_sees_every_module_and_their_imports(graph):
    assert {layer(module) for module in graph} == set(RANKS)
    assert len(graph) > 90
    assert "factorasm.segmental.semimarkov" in graph["factorasm.segmental.posterior"]
    assert "factorasm.cli.main" in graph["factorasm.cli"]


def test_factorasm_has_no_import_cycle_no_upward_import_and_no_benchmarks_import(graph):
    found = violations(graph)
    if found:
        pytest.fail(f"{len(found)} violations of the layering (tests/test_layering.py: RANKS, ONLY, OUTSIDE):\n  "
                    + "\n  ".join(found), pytrace=False)


def test_no_module_of_the_package_imports_an_old_path(graph):
    from factorasm._moved import MOVED

    old = {(module, target) for module, targets in graph.items() for target in targets if target in MOVED}
    assert not old, f"modules importing deprecated paths: {sorted(old)}"


@pytest.fixture
def fresh(monkeypatch):
    """Forget an old path and its submodules (so their once-only warning is given again); what was
    loaded comes back after the test."""
    def forget(name: str) -> None:
        for loaded in [n for n in sys.modules if n == name or n.startswith(name + ".")]:
            monkeypatch.delitem(sys.modules, loaded)
    return forget


def _moved_paths() -> list[tuple[str, str]]:
    from factorasm._moved import MOVED

    return sorted(MOVED.items())


@pytest.mark.parametrize("old, new", _moved_paths())
def test_an_old_module_path_is_its_new_module_and_warns_once(old, new, fresh):
    fresh(old)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = importlib.import_module(old)
        second = importlib.import_module(old)
    assert first is second is importlib.import_module(new)
    deprecations = [w for w in caught if issubclass(w.category, DeprecationWarning) and old in str(w.message)]
    assert len(deprecations) == 1 and f"{old} moved to {new}" in str(deprecations[0].message)


def test_from_imports_of_old_paths_give_the_same_objects(fresh):
    fresh("factorasm.experiments.pipeline")
    fresh("factorasm.data.synthetic")
    with pytest.warns(DeprecationWarning, match="factorasm.experiments.pipeline"):
        from factorasm.experiments.pipeline import load  # the paths the old README and notebooks gave
    with pytest.warns(DeprecationWarning, match="factorasm.data.synthetic"):
        from factorasm.data.synthetic.blocks.config import BlocksTwinConfig
    from factorasm.pipelines.pipeline import load as new_load
    from factorasm.twins.blocks.config import BlocksTwinConfig as NewConfig
    assert load is new_load and BlocksTwinConfig is NewConfig
    with pytest.warns(DeprecationWarning, match="factorasm.geometry.formats.ldraw.load_ldraw"):
        from factorasm.geometry import load_ldraw
    from factorasm.geometry.formats.ldraw import load_ldraw as moved
    assert load_ldraw is moved
    with pytest.raises(ModuleNotFoundError):  # the control: a path that never existed is not invented
        importlib.import_module("factorasm.experiments.no_such_module")


# ---------------------------------------------------------------- controls: the checks can fail

def _write(root: Path, files: Mapping[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


@pytest.fixture
def synthetic(tmp_path) -> Path:
    """A tiny package named factorasm: a lazy cycle in assembly, an upward reach, benchmarks."""
    _write(tmp_path, {
        "factorasm/__init__.py": "",
        "factorasm/errors.py": "class E(Exception): pass\n",
        "factorasm/assembly/__init__.py": "from factorasm.assembly.state import State\n",
        "factorasm/assembly/state.py": ("from typing import TYPE_CHECKING\n"
                                        "if TYPE_CHECKING:\n    from factorasm.cli import main\n"
                                        "class State:\n    def act(self):\n"
                                        "        from .actions import act\n        return act(self)\n"
                                        "    def key(self):\n        from factorasm.assembly.symmetry import key\n"
                                        "        return key(self)\n"),
        "factorasm/assembly/symmetry.py": "from factorasm.assembly.state import State\ndef key(s): return 0\n",
        "factorasm/assembly/actions.py": "from factorasm.assembly import state\ndef act(s): return s\n",
        "factorasm/segmental/__init__.py": "import numpy\nfrom factorasm import errors\n",
        "factorasm/segmental/decode.py": "from factorasm.assembly.state import State\n",
        "factorasm/data/__init__.py": ("import importlib\n"
                                       "def twin():\n"
                                       "    return importlib.import_module('factorasm.twins.chair')\n"),
        "factorasm/twins/__init__.py": "",
        "factorasm/twins/chair.py": "from factorasm.data import twin\n",
        "factorasm/cli/__init__.py": ("import importlib\nfrom factorasm.assembly import State\n"
                                      "def bench(n):\n    return importlib.import_module(f'benchmarks.{n}')\n"),
    })
    return tmp_path


def test_control_the_scanner_resolves_relative_lazy_and_dynamic_imports_and_skips_type_checking(synthetic):
    graph = scan_package(synthetic)
    assert graph["factorasm.assembly.state"] == {"typing", "factorasm.assembly.actions",   # no cli: TYPE_CHECKING
                                                 "factorasm.assembly.symmetry"}
    assert graph["factorasm.assembly.actions"] == {"factorasm.assembly.state"}        # a submodule via from-import
    assert graph["factorasm.segmental"] == {"numpy", "factorasm.errors"}
    assert graph["factorasm.data"] == {"importlib", "factorasm.twins.chair"}
    assert graph["factorasm.cli"] == {"importlib", "factorasm.assembly", "benchmarks"}


def test_control_a_cycle_is_reported_with_its_modules(synthetic):
    cycles = find_cycles(scan_package(synthetic))
    assert cycles == [["factorasm.assembly.actions", "factorasm.assembly.state", "factorasm.assembly.actions"],
                      ["factorasm.assembly.state", "factorasm.assembly.symmetry", "factorasm.assembly.state"],
                      ["factorasm.data", "factorasm.twins.chair", "factorasm.data"]]


def test_control_an_upward_import_and_a_leaf_breach_are_reported(synthetic):
    problems = layering_violations(scan_package(synthetic))
    assert problems == [
        "factorasm.data -> factorasm.twins.chair: rank 2 (data) imports rank 3 (twins)",
        "factorasm.segmental.decode -> factorasm.assembly.state: segmental may import only errors, segmental",
    ]


def test_control_an_import_of_benchmarks_is_reported(synthetic):
    assert outside_imports(scan_package(synthetic)) == [
        "factorasm.cli -> benchmarks: the library never imports benchmarks/"]


def test_control_an_alias_exception_silences_only_its_own_edge(synthetic):
    graph = scan_package(synthetic)
    exempt = {("factorasm.data", "factorasm.twins.chair"): "a control"}
    assert layering_violations(graph, exceptions=exempt) == [
        "factorasm.segmental.decode -> factorasm.assembly.state: segmental may import only errors, segmental"]


def test_control_a_layer_without_a_rank_is_reported(tmp_path):
    _write(tmp_path, {"factorasm/__init__.py": "", "factorasm/newroom/__init__.py": "import factorasm\n"})
    assert layering_violations(scan_package(tmp_path)) == [
        "factorasm.newroom: layer 'newroom' has no rank (add it to RANKS)"]


def test_control_a_clean_package_passes(tmp_path):
    _write(tmp_path, {
        "factorasm/__init__.py": "", "factorasm/errors.py": "",
        "factorasm/cli/__init__.py": "from factorasm.errors import *\nimport factorasm.assembly.state\n",
        "factorasm/assembly/__init__.py": "", "factorasm/assembly/state.py": "from .. import errors\n",
    })
    graph = scan_package(tmp_path)
    assert graph["factorasm.assembly.state"] == {"factorasm.errors"}
    assert violations(graph) == []
