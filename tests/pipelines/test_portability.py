"""Figures that do not depend on the machine's floating-point environment.

numpy picks SIMD kernels by CPU (AVX-512 or not) and OpenBLAS its kernels by CPU
(``OPENBLAS_CORETYPE``); their results differ in the last bits. Two safeguards keep the
project's figures the same on every machine: the chair twin writes its detections rounded
(:data:`~factorasm.twins.chair.twin.REPORTED_DECIMALS`), and scores reach the decoder rounded
(:func:`~factorasm.pipelines.protocol.floor_scores`), so ties stay ties.
"""

from __future__ import annotations

import filecmp
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from factorasm.pipelines.protocol import floor_scores
from tests.conftest import ROOT

GENERATE = ("import sys; from pathlib import Path; from factorasm.twins import TwinConfig, simulate_ikea_chair; "
            "simulate_ikea_chair(Path(sys.argv[1]), 3, TwinConfig(participants=2))")
ENVIRONMENTS = {  # AVX2 kernels in numpy and an AVX OpenBLAS; the machine's own (AVX-512 where it has it)
    "avx2": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR", "OPENBLAS_CORETYPE": "Sandybridge"},
    "native": {"NPY_DISABLE_CPU_FEATURES": "", "OPENBLAS_CORETYPE": "Haswell"},
}


def test_ties_between_states_survive_last_bit_noise() -> None:
    """Two states that score alike up to a float's last bits (as differently computed variants
    of hidden joints do) stay tied after the floor, so the lowest index wins on every frame
    whichever way the noise goes; unrounded, the noise picks the winner."""
    rng = np.random.default_rng(0)
    scores = rng.normal(size=(200, 4)) * 5.0
    scores[:, 2] = scores[:, 1] = scores.max(axis=1) + 1.0  # states 1 and 2 are the frame's best, tied
    noisy = scores.copy()
    noisy[:, 2] += rng.choice([-1.0, 1.0], 200) * np.spacing(np.abs(scores[:, 2])) * 4
    assert (noisy.argmax(axis=1) == 2).mean() > 0.3  # the control: unrounded, noise breaks the ties
    for outlier_nats in (30.0, np.inf):
        floored = floor_scores(noisy, outlier_nats)
        np.testing.assert_array_equal(floored, floor_scores(scores, outlier_nats))
        assert (floored.argmax(axis=1) == 1).all()


def test_the_chair_twin_is_written_identically_in_another_floating_point_environment(tmp_path: Path) -> None:
    """The same seed's twin generated under AVX2 kernels (numpy, OpenBLAS) and under the
    machine's own is the same files, byte for byte (on a machine without AVX-512 the two
    numpy settings coincide; the OpenBLAS kernels still differ)."""
    folders = {}
    for name, environment in ENVIRONMENTS.items():
        folders[name] = tmp_path / name
        subprocess.run([sys.executable, "-c", GENERATE, str(folders[name])], check=True, cwd=ROOT,
                       env={**os.environ, **environment}, capture_output=True)
    first, second = folders.values()
    names = sorted(p.relative_to(first) for p in first.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(second) for p in second.rglob("*") if p.is_file()) and len(names) > 5
    _, mismatch, errors = filecmp.cmpfiles(first, second, [str(n) for n in names], shallow=False)
    assert not mismatch and not errors, mismatch[:3]
