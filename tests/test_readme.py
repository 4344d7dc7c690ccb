"""The README's Quick start commands are the ones CI runs."""

from __future__ import annotations

from tests.conftest import ROOT

TEST_COMMAND = 'python -m pip install torch==2.13.0 && python -m pip install -e ".[test]" && python -m pytest -q'
MAIN_COMMAND = "python -m pip install torch==2.13.0 && python -m pip install -e . && factorasm crossval models/ikea_chair.toml"


def test_readme_quick_start_has_exactly_the_two_commands():
    readme = (ROOT / "README.md").read_text()
    quick_start = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = [line.strip() for line in quick_start.splitlines() if line.startswith("    python -m pip")]
    assert commands == [MAIN_COMMAND, TEST_COMMAND]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert TEST_COMMAND in ci
