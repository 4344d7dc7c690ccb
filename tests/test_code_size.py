"""Size limits of the library's code (issue 20): no module over 500 lines, no function over 80.

A function's length is ``end_lineno - lineno + 1`` of its AST node (the ``def`` line to its last
line; decorators not counted, its docstring counted), for functions and methods at any depth. A
nested function counts inside its parent too.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from pathlib import Path

import pytest

from tests.conftest import ROOT

MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80

EXCEPTIONS: dict[str, str] = {}
"""``"path"`` or ``"path::qualified.function"`` -> why it may be longer. None today."""


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, int]]:
    """``(qualified name, lines)`` of every function in ``source`` longer than ``limit`` lines."""
    found = []

    def walk(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    length = child.end_lineno - child.lineno + 1
                    if length > limit:
                        found.append((name, length))
                walk(child, f"{name}.")
            else:
                walk(child, prefix)

    walk(ast.parse(source), "")
    return found


def oversized(root: Path, exceptions: Mapping[str, str] = EXCEPTIONS, module_limit: int = MAX_MODULE_LINES,
              function_limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """One line per module or function under ``root`` over its limit, unless ``exceptions`` names it."""
    problems = []
    for path in sorted(root.rglob("*.py")):
        name = path.relative_to(root.parent).as_posix()
        source = path.read_text()
        lines = len(source.splitlines())
        if lines > module_limit and name not in exceptions:
            problems.append(f"{name}: {lines} lines (at most {module_limit})")
        for function, length in long_functions(source, function_limit):
            if f"{name}::{function}" not in exceptions:
                problems.append(f"{name}::{function}: {length} lines (at most {function_limit})")
    return problems


def test_no_module_over_500_lines_and_no_function_over_80():
    problems = oversized(ROOT / "factorasm")
    if problems:
        listing = "\n  ".join(problems)
        pytest.fail(f"{len(problems)} over the limits (tests/test_code_size.py: EXCEPTIONS):\n  {listing}", pytrace=False)


def test_every_exception_still_names_something_over_the_limit():
    unexempt = oversized(ROOT / "factorasm", exceptions={})
    stale = [name for name in EXCEPTIONS if not any(line.split(": ")[0] == name for line in unexempt)]
    assert not stale, f"exceptions no longer needed: {stale}"


CONTROL = "\n".join([
    "def short():",
    "    return 1",
    "class Model:",
    "    def long_method(self):",            # 1 + 80 lines: over
    *["        x = 1"] * 80,
    "    def outer(self):",                  # 1 + (1 + 79) + 1 lines: over, while inner (80) is not
    "        def inner():",
    *["            y = 2"] * 79,
    "        return inner",
]) + "\n"
"""A synthetic module of 166 lines: two functions over 80 lines, a nested one of exactly 80."""


def test_control_long_functions_are_found_by_qualified_name():
    assert len(CONTROL.splitlines()) == 166
    assert long_functions(CONTROL) == [("Model.long_method", 81), ("Model.outer", 82)]
    assert long_functions(CONTROL, limit=82) == []


def test_control_an_oversized_module_and_function_are_reported_and_exceptions_silence_them(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "big.py").write_text(CONTROL + "z = 0\n" * 335)
    (package / "small.py").write_text("def f():\n    return 1\n")
    assert oversized(package) == ["pkg/big.py: 501 lines (at most 500)",
                                  "pkg/big.py::Model.long_method: 81 lines (at most 80)",
                                  "pkg/big.py::Model.outer: 82 lines (at most 80)"]
    assert oversized(package, exceptions={"pkg/big.py": "a control", "pkg/big.py::Model.outer": "a control"}) == [
        "pkg/big.py::Model.long_method: 81 lines (at most 80)"]
