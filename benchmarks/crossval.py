"""``factorasm bench crossval``: wall time of the full leave-one-video-out run per executor.

The twin (``seed``; ``knobs`` change it, as ``--knob`` does) is written once into a scratch
folder (timed apart, with :func:`factorasm.twins.simulate_ikea_chair`), then the whole
run (preparation, folds and outputs, plots included) runs once per executor (kind, workers)
of ``executors``, side by side in one process, into fresh folders; and whether every executor
gave the same predictions and metrics. Executors run in the order given: the first one's time
includes what the parent process loads once and keeps (the dataset), which ``dataset_load_s``
measures on its own. The target is the README's: the main job in under 2 minutes.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from factorasm.assembly import load_model
from factorasm.data.format.dataset import load_dataset
from factorasm.twins import TwinConfig, simulate_ikea_chair
from factorasm.experiments.crossval import CrossvalPlan, run_crossval
from factorasm.executors import make_executor
from factorasm.experiments.outputs import load_fold_results


def bench_crossval(model_path: str | Path, seed: int = 0, factor: str | None = None,
                   executors: Sequence[tuple[str, int]] = (("local", 1), ("local", 2), ("dask", 2)),
                   knobs: dict[str, str] | None = None) -> dict[str, object]:
    """The figures of the module docstring as one JSON-ready dict."""
    model_path = Path(model_path).resolve()
    factor = factor or next(iter(load_model(model_path).factor_specs))
    result: dict[str, object] = {"benchmark": "crossval", "seed": seed, "factor": factor}
    with tempfile.TemporaryDirectory() as scratch:
        start = time.perf_counter()
        data = simulate_ikea_chair(Path(scratch) / "twin", seed, TwinConfig.with_knobs(knobs or {}))
        result["twin_generation_s"] = round(time.perf_counter() - start, 2)
        start = time.perf_counter()
        load_dataset(data)
        result["dataset_load_s"] = round(time.perf_counter() - start, 2)
        plan = CrossvalPlan(model_path, Path(data).resolve(), factor)
        outcomes = {}
        for kind, workers in executors:
            name = f"{kind}_{workers}_workers"
            start = time.perf_counter()
            with make_executor(kind, workers) as executor:
                table = run_crossval(plan, Path(scratch) / name, executor)
            result[f"{name}_s"] = round(time.perf_counter() - start, 2)
            outcomes[name] = sorted((r["video"], r["predicted"], r["metrics"])
                                    for r in load_fold_results(Path(scratch) / name))
            result[f"{name}_summary"] = table
    names = list(outcomes)
    result["identical_across_executors"] = all(outcomes[n] == outcomes[names[0]] for n in names)
    if "local_1_workers_s" in result and "local_2_workers_s" in result:
        result["speedup_2_local_workers"] = round(result["local_1_workers_s"] / result["local_2_workers_s"], 2)
    result["target_s"] = 120
    return result
