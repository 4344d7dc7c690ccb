"""Shared fixtures: the shipped models, a chair build, small symmetric models, and the ../shared data folder."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from factorasm.assembly import AssemblyModel, load_model, model_from_dict
from factorasm.twins import FINISHED_CHAIR

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"

settings.register_profile(
    "default", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("ci", parent=settings.get_profile("default"), max_examples=40, derandomize=True)
settings.load_profile("ci" if os.environ.get("CI") else "default")


CHAIR_BUILD = FINISHED_CHAIR
"""A build of the chair (models/ikea_chair.toml) in the paper's label notation, one edge per
action, in the manual's step order: the tests' fixture (not imported from the command line)."""


def shared_folder(name: str) -> Path:
    """A folder of ../shared/data, or skip the test when it is absent."""
    folder = SHARED / "data" / name
    if not folder.is_dir():
        pytest.skip(f"{folder} is absent (tests on real data need ../shared)")
    return folder


@pytest.fixture(scope="session")
def chair() -> AssemblyModel:
    return load_model(ROOT / "models" / "ikea_chair.toml")


@pytest.fixture(scope="session")
def duplo() -> AssemblyModel:
    return load_model(ROOT / "models" / "duplo.toml")


def small_duplo_dict() -> dict:
    """Two identical 2x2 bricks and one 2x4 brick: |G| = 2! * 4^2 * 2 = 64, small enough to
    enumerate the symmetry group by brute force."""
    raw = tomllib.loads((ROOT / "models" / "duplo.toml").read_text())
    raw["name"] = "duplo_small"
    raw["parts"] = {"square_1": "brick_2x2", "square_2": "brick_2x2", "rect_1": "brick_2x4"}
    return raw


@pytest.fixture(scope="session")
def small_duplo() -> AssemblyModel:
    return model_from_dict(small_duplo_dict(), "duplo_small")


def sparse_blocks_twin(root: Path, seed: int, videos: int) -> Path:
    """A small blocks twin of ``videos`` keyframed videos, its frames stored every 20 s (plus the
    keyframes), in ``root``: the image factor's test data."""
    from factorasm.experiments.simulate import simulate_twin

    knobs = {"videos": str(videos), "keyframed_videos": str(videos), "stored_rate_hz": "0.05"}
    simulate_twin("duplo-blocks", root, seed=seed, knobs=knobs, small=True, workers=1, bar=False)
    return root
