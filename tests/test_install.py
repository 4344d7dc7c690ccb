"""A non-editable install: the wheel carries the shipped models, and the main job runs from
anywhere with the models addressed by name; a twin written by it travels."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_built_wheel_runs_crossval_by_model_name_away_from_the_checkout(tmp_path):
    target = tmp_path / "site"
    built = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                            "--target", str(target), str(ROOT)], capture_output=True, text=True, check=False)
    assert built.returncode == 0, built.stderr
    assert sorted(p.name for p in (target / "factorasm" / "models").iterdir()) == ["duplo.toml", "duplo_blocks.toml", "ikea_chair.toml"]
    assert not (target / "factorasm" / "models").is_symlink()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target), "FACTORASM_CACHE": str(tmp_path / "cache")}

    def factorasm(*argv: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "factorasm", *argv], capture_output=True, text=True, cwd=elsewhere,
                              env=env, check=False)

    where = subprocess.run([sys.executable, "-c", "import factorasm; print(factorasm.__file__)"], capture_output=True,
                           text=True, cwd=elsewhere, env=env, check=False)
    assert where.stdout.strip().startswith(str(target))
    done = factorasm("crossval", "ikea_chair", "--knob", "participants=1", "--workers", "1", "--no-plots",
                     "--out", "run", "--factor", "pairwise_translation")
    assert done.returncode == 0, done.stderr
    assert "assembly" in done.stdout and (elsewhere / "run" / "summary.csv").exists()
    twin = next((tmp_path / "cache").glob("ikea_chair_twin-*"))
    assert json.loads((twin / "dataset.json").read_text())["model"] == "ikea_chair"  # by name: it travels
    shutil.copytree(twin, tmp_path / "copied")
    moved = factorasm("crossval", "ikea_chair", "--data", str(tmp_path / "copied"), "--workers", "1", "--no-plots",
                      "--out", "run_copied", "--factor", "pairwise_translation")
    assert moved.returncode == 0, moved.stderr
    assert (elsewhere / "run_copied" / "summary.csv").read_text() == (elsewhere / "run" / "summary.csv").read_text()
