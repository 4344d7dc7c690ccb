"""``factorasm bench crossval --model duplo_blocks``: wall time of the blocks experiment's run.

On a blocks dataset (``data``, default the cached default twin of ``seed``) the whole
known-segment run (reading the evidence, every cell's folds, the tables) runs once per
executor of ``executors``, side by side in one process, into fresh folders, from the cached
evidence of ``imu_run`` and ``image_run`` (a ``train-imu`` and an ``image-assembly`` run of
``data``); and whether every executor gave the same predictions. With ``full``, also the run
without cached image scores: the image runs (template scores and, where the model file declares
the pose graph, the detections) made from scratch into a fresh folder, then the folds, on
``uncached_workers`` local workers (default: the last of ``executors``; the IMU odds stay
cached: ``bench imu --full`` times their training); ``cached=False`` skips the cached runs
(their figures are another run's). The target is the issue's: the cached 61-fold run in under
10 minutes on 2 cores.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from factorasm.assembly import load_model
from factorasm.executors import make_executor
from factorasm.experiments.blocks_crossval import BlocksPlan, run_blocks_crossval
from factorasm.experiments.outputs import load_fold_results

TARGET_S = 600


def bench_blocks_crossval(model_path: str | Path, data: str | Path, imu_run: str | Path, image_run: str | Path,
                          executors: Sequence[tuple[str, int]] = (("local", 1), ("local", 2)),
                          full: bool = False, cached: bool = True,
                          uncached_workers: int | None = None) -> dict[str, object]:
    """The figures of the module docstring as one JSON-ready dict."""
    if not cached and not full:
        raise ValueError("nothing to time: the cached runs skipped and no uncached run (full)")
    model_path, data = Path(model_path).resolve(), Path(data).resolve()
    runs = {"imu": Path(imu_run).resolve(), "image": Path(image_run).resolve()}
    result: dict[str, object] = {"benchmark": "blocks crossval", "data": str(data), "model": str(model_path)}
    outcomes = {}
    with tempfile.TemporaryDirectory() as scratch:
        for kind, workers in executors if cached else ():
            name = f"{kind}_{workers}_workers"
            start = time.perf_counter()
            with make_executor(kind, workers) as executor:
                run_blocks_crossval(BlocksPlan(model_path, data, runs), Path(scratch) / name, executor)
            result[f"cached_{name}_s"] = round(time.perf_counter() - start, 2)
            outcomes[name] = _predictions(Path(scratch) / name)
        if full:
            spec = executors[-1] if uncached_workers is None else ("local", uncached_workers)
            result.update(_uncached(model_path, data, runs["imu"], Path(scratch), spec, runs["image"]))
            outcomes["uncached"] = _predictions(Path(scratch) / "uncached")
            name = "uncached"
        result["folds"] = len(json.loads((Path(scratch) / name / "config.json").read_text())["folds"])
        result["cells"] = len(json.loads((Path(scratch) / name / "config.json").read_text())["cells"])
        result["summary"] = (Path(scratch) / name / "summary.csv").read_text().splitlines()
    names = list(outcomes)
    if len(names) > 1:
        result["identical_across_executors"] = all(outcomes[n] == outcomes[names[0]] for n in names)
    if "cached_local_1_workers_s" in result and "cached_local_2_workers_s" in result:
        result["speedup_2_local_workers"] = round(result["cached_local_1_workers_s"] / result["cached_local_2_workers_s"], 2)
    result["target_s"] = TARGET_S
    return result


def _uncached(model_path: Path, data: Path, imu_run: Path, scratch: Path, executor_spec: tuple[str, int],
              cached: Path) -> dict:
    """The run with the image evidence made from scratch, timed in its two parts, and whether
    that evidence equals the ``cached`` run's."""
    from factorasm.experiments.blocks_runs import make_input

    kind, workers = executor_spec
    name = f"{kind}_{workers}_workers"
    image = scratch / "uncached_image"
    with make_executor(kind, workers) as executor:
        start = time.perf_counter()
        make_input("image", load_model(model_path), data, image, executor, False, lambda message: None)
        scoring = time.perf_counter() - start
        start = time.perf_counter()
        run_blocks_crossval(BlocksPlan(model_path, data, {"imu": imu_run, "image": image}), scratch / "uncached",
                            executor)
        folds = time.perf_counter() - start
    return {f"uncached_{name}_image_evidence_s": round(scoring, 2), f"uncached_{name}_folds_s": round(folds, 2),
            f"uncached_{name}_s": round(scoring + folds, 2), "uncached_evidence_equals_cached": _same_evidence(image, cached)}


TIMINGS = ("seconds", "pose_graph_s")
"""Arrays of the stored evidence that are timings (they differ run to run)."""


def _same_evidence(made: Path, cached: Path) -> bool:
    """Whether every array made afresh, but the :data:`TIMINGS`, equals the cached run's (the
    scorers are deterministic), NaN equal to NaN (unseen parts' covariances)."""
    for path in sorted(made.rglob("*.npz")):
        twin = cached / path.relative_to(made)
        if not twin.is_file():
            return False
        with np.load(path) as fresh, np.load(twin) as stored:
            keys = [k for k in fresh.files if k not in TIMINGS]
            if any(k not in stored.files or not np.array_equal(fresh[k], stored[k], equal_nan=True) for k in keys):
                return False
    return True


def _predictions(out: Path) -> list:
    """Every cell's (video, predicted states), sorted."""
    return sorted((cell.name, r["video"], r["predicted"]) for cell in sorted((out / "cells").iterdir())
                  for r in load_fold_results(cell))
