"""Calibrating the twin's knobs to the paper, on seeds the reported tables never use.

The paper's own method (its pairwise-translation feature, transitions and durations counted on
the training videos, semi-Markov decoding; Jones et al., Sec. V-A) is cross-validated
(leave one video out) on twins drawn at every point of a grid of knobs, on each *calibration*
seed. A point's loss is its distance to the paper's assembly figures in units of the paper's
own spread over videos,

    L(knobs) = sum_m ((mean over seeds of metric m - paper_m) / paper_std_m)^2,
    m in {accuracy, edit score, overlap score}

and the defaults of :class:`~factorasm.twins.TwinConfig` are the point of least loss.
Calibration seeds and the seeds the README's tables report (``REPORTED_SEEDS``) are disjoint,
so the tables measure the twin, not the seeds it was tuned on. Every run's figures are written
to ``OUT/grid.csv`` as it finishes (a crashed calibration resumes where it stopped), the choice
to ``OUT/chosen.json``; ``OUT/config.json`` records the settings (base knobs, factor, model
file digest, simulator digest), and a folder made with other settings is refused.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from factorasm.twins import TwinConfig, cached_twin, config_dict
from factorasm.twins.cache import simulator_digest
from factorasm.errors import FactorasmError
from factorasm.assembly.modelfile import resolve_model_path
from factorasm.experiments.crossval import CrossvalPlan, chosen_factor, run_crossval
from factorasm.experiments.run_folders import claim_folder
from factorasm.executors import Executor
from factorasm.pipelines.protocol import FoldSettings

PAPER_ASSEMBLY = {"accuracy": (69.0, 13.3), "edit": (94.0, 9.0), "overlap": (51.8, 14.1)}
"""The paper's IKEA assembly row (its Table II): metric -> (mean, std over videos)."""
REPORTED_SEEDS = (0, 1, 2, 3, 4)
CALIBRATION_SEEDS = (100, 101)
PAPER_FACTOR = "pairwise_translation"
"""The factor calibrated against by default: the paper's own feature."""
DEFAULT_GRID: dict[str, tuple[float, ...]] = {
    "mate_fraction": (0.7, 0.8),
    "hand_occlusion": (0.25, 0.5),
    "dropout": (0.05, 0.15),
}
"""The second round's grid. The first (``benchmarks/results/calibration_ikea_chair/round1``:
``--grid mate_fraction=0.7,0.8,0.9 --grid marker_noise_px=0.15,0.3 --grid swap_rate=0.02,0.06``
at ``hand_occlusion`` 0.5, ``dropout`` 0.15) chose ``marker_noise_px`` 0.3 and ``swap_rate`` 0.06,
now defaults; no point of it came within 10 points of the paper's accuracy, so the second
round asks whether the twin hides parts more than the real recordings did."""
COLUMNS = {"accuracy": "Accuracy", "edit": "Edit Score", "overlap": "Overlap Score"}


class CalibrationError(FactorasmError):
    """A calibration that cannot run as asked (its message says why and what is valid)."""


def grid_points(grid: Mapping[str, Sequence[float]]) -> list[dict[str, float]]:
    """Every combination of the grid's values, in the order the grid lists them."""
    names = list(grid)
    return [dict(zip(names, values)) for values in itertools.product(*(grid[n] for n in names))]


def point_loss(figures: Mapping[str, float]) -> float:
    """The module docstring's loss of one point's seed-averaged assembly figures."""
    return float(sum(((figures[m] - mean) / std) ** 2 for m, (mean, std) in PAPER_ASSEMBLY.items()))


def choose(rows: Sequence[Mapping[str, str]], knobs: Sequence[str]) -> dict[str, object]:
    """The point of least loss among ``grid.csv`` rows (seed-averaged per point). Ties go to
    the point listed first. Returns ``{"knobs", "loss", "figures", "seeds"}``."""
    points: dict[tuple[float, ...], list[Mapping[str, str]]] = {}
    for row in rows:
        points.setdefault(tuple(float(row[k]) for k in knobs), []).append(row)
    best: dict[str, object] | None = None
    for key, runs in points.items():
        figures = {m: float(np.mean([float(r[m]) for r in runs])) for m in PAPER_ASSEMBLY}
        loss = point_loss(figures)
        if best is None or loss < best["loss"]:  # type: ignore[operator]
            best = {"knobs": dict(zip(knobs, key)), "loss": round(loss, 4), "figures": figures,
                    "seeds": sorted(int(r["seed"]) for r in runs)}
    if best is None:
        raise CalibrationError("no finished runs to choose from")
    return best


def calibrate(model: str | Path, out: str | Path, executor: Executor, grid: Mapping[str, Sequence[float]] = DEFAULT_GRID,
              seeds: Sequence[int] = CALIBRATION_SEEDS, factor: str = PAPER_FACTOR,
              base: TwinConfig | None = None, cache: Path | None = None,
              progress: Callable[[str], None] = lambda message: None, overwrite: bool = False,
              resume: bool = False) -> dict[str, object]:
    """Run the grid (module docstring) into ``out`` and return the chosen point; ``base``
    (default :class:`TwinConfig`'s defaults) holds the knobs outside the grid. ``out`` is
    claimed first (:func:`~factorasm.experiments.run_folders.claim_folder`): a fresh folder,
    ``overwrite`` (replace an earlier calibration) or ``resume`` (finish one: its finished runs
    are kept, and its settings must be these)."""
    model, out = resolve_model_path(model).resolve(), Path(out)
    base = base or TwinConfig()
    clash = sorted(set(seeds) & set(REPORTED_SEEDS))
    if clash:
        raise CalibrationError(f"calibration seeds {clash} are seeds the tables report ({list(REPORTED_SEEDS)}); "
                               "calibrate on other seeds")
    if not seeds:
        raise CalibrationError("calibrate needs at least one seed")
    chosen_factor(model, factor)
    knobs = list(grid)
    unknown = sorted(set(knobs) - set(vars(base)))
    if unknown:
        raise CalibrationError(f"unknown twin knob {unknown[0]!r} in the grid (--grid); knobs: {', '.join(vars(base))}")
    try:
        configs = [replace(base, **point) for point in grid_points(grid)]
    except (TypeError, ValueError) as error:
        raise CalibrationError(f"bad grid {dict(grid)}: {error}") from None
    claim_folder(out, overwrite, resume)
    _claim(out, {"base": config_dict(base), "factor": factor, "knobs": knobs,
                 "model_sha256": hashlib.sha256(model.read_bytes()).hexdigest(), "simulator": simulator_digest()})
    table = out / "grid.csv"
    rows = _read_rows(table)
    done = {(tuple(float(r[k]) for k in knobs), int(r["seed"])) for r in rows}
    for k, (point, config) in enumerate(zip(grid_points(grid), configs)):
        for seed in seeds:
            if (tuple(point.values()), seed) in done:
                continue
            data = cached_twin(seed, config, cache, progress)
            plan = CrossvalPlan(model, data, factor, settings=FoldSettings(), plots=False)
            summary = run_crossval(plan, out / "runs" / f"point_{k:02d}_seed_{seed}", executor, resume=True)
            row = {**{n: str(v) for n, v in point.items()}, "seed": str(seed),
                   **{m: f"{_mean(summary['assembly'][c]):.2f}" for m, c in COLUMNS.items()}}
            rows.append(row)
            _write_rows(table, knobs, rows)
            progress(f"grid point {k + 1}/{len(configs)} {point}, seed {seed}: "
                     + ", ".join(f"{m} {row[m]}" for m in COLUMNS))
    chosen = choose([r for r in rows if tuple(float(r[n]) for n in knobs) in
                     {tuple(p.values()) for p in grid_points(grid)} and int(r["seed"]) in seeds], knobs)
    (out / "chosen.json").write_text(json.dumps({**chosen, "factor": factor, "paper": PAPER_ASSEMBLY}, indent=1))
    return chosen


def _claim(out: Path, config: dict[str, object]) -> None:
    """Record what the runs in ``out`` were made with (``out/config.json``), or refuse to mix
    them with runs made otherwise: a finished row is reused only if every setting matches."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "config.json"
    if path.exists():
        recorded = json.loads(path.read_text())
        differs = sorted(k for k in set(recorded) | set(config) if recorded.get(k) != config.get(k))
        if differs:
            raise CalibrationError(f"{out} holds a calibration made with other settings (differs in: "
                                   f"{', '.join(differs)}); choose another --out")
        return
    path.write_text(json.dumps(config, indent=1))


def _mean(value: str) -> float:
    """``"69.6+/-13.5"`` -> 69.6."""
    return float(value.split("+/-")[0])


def _read_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _write_rows(path: Path, knobs: Sequence[str], rows: Sequence[Mapping[str, str]]) -> None:
    """Write atomically: a crash leaves the previous table, never half of one."""
    staging = path.with_suffix(".csv.tmp")
    with staging.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, [*knobs, "seed", *COLUMNS], lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(staging, path)
