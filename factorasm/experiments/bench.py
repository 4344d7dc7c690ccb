"""Benchmarks printed as one JSON object by ``factorasm bench NAME --json``.

Timings are wall-clock on whatever machine runs them: compare figures measured side by side in
one run (ratios), not absolute times across machines.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

from factorasm.assembly import AssemblyState, StateVocabulary, load_model, reachable_states, relabel, symmetry


def bench_symmetry(model_path: str | Path, max_states: int, seed: int = 0) -> dict[str, object]:
    """Throughput of canonical keys and of vocabulary look-ups up to symmetry.

    Enumerates up to ``max_states`` reachable states, then measures (i) building keys for
    fresh copies of every state with the component-fingerprint cache cleared, and (ii) looking
    up a randomly relabelled copy of each (a seeded random element of the symmetry group),
    which exercises the exact equivalence search.
    """
    model = load_model(model_path)
    rng = random.Random(seed)
    start = time.perf_counter()
    vocab = StateVocabulary(model, reachable_states(model, max_states=max_states))
    enumerate_s = time.perf_counter() - start

    fresh = [AssemblyState(model, state.joints) for state in vocab]
    symmetry._FINGERPRINT_CACHE.clear()
    start = time.perf_counter()
    for state in fresh:
        state.canonical_key()
    keys_s = time.perf_counter() - start

    relabelled = []
    for state in vocab:
        part_map: dict[str, str] = {}
        for type_name in model.part_types:
            parts = list(model.parts_of_type(type_name))
            part_map.update(zip(parts, rng.sample(parts, len(parts))))
        elements = {p: rng.choice(model.type_of(p).group) for p in model.part_names}
        relabelled.append(relabel(state, part_map, elements))
    start = time.perf_counter()
    hits = sum(vocab.index(state) == i for i, state in enumerate(relabelled))
    lookup_s = time.perf_counter() - start
    return {
        "benchmark": "symmetry",
        "model": model.name,
        "states": len(vocab),
        "enumerate_reachable_s": round(enumerate_s, 4),
        "keys_per_s": round(len(fresh) / keys_s, 1),
        "relabelled_lookups_per_s": round(len(relabelled) / lookup_s, 1),
        "relabelled_lookups_found": hits,
        "seed": seed,
    }


def bench_decode(num_frames: int, num_states: int, max_duration: int, successors: int, seed: int = 0) -> dict[str, object]:
    """Wall time and peak traced memory of Viterbi decoding and of the log-partition, for dense
    transitions and for sparse ones (``successors`` random successors per state), on seeded
    Gaussian scores. Peak memory is what ``tracemalloc`` sees (numpy allocations included) in
    a second, untimed run."""
    import tracemalloc

    import numpy as np

    from factorasm.segmental import SemiMarkovCRF, Transitions

    rng = np.random.default_rng(seed)
    scores = rng.normal(size=(num_frames, num_states))
    dense = np.full((num_states, num_states), -np.log(num_states - 1))
    np.fill_diagonal(dense, -np.inf)
    src = np.repeat(np.arange(num_states), successors)
    dst = np.concatenate([
        rng.choice(np.delete(np.arange(num_states), s), successors, replace=False) for s in range(num_states)
    ])
    cases = {
        "dense": Transitions.dense(dense),
        "sparse": Transitions.sparse(num_states, src, dst, np.full(src.size, -np.log(successors))),
    }
    result: dict[str, object] = {
        "benchmark": "decode", "T": num_frames, "S": num_states, "D": max_duration,
        "successors_sparse": successors, "seed": seed,
        "table_bytes_T_by_S_float64": num_frames * num_states * 8,
    }
    for name, transitions in cases.items():
        crf = SemiMarkovCRF(transitions, np.zeros(num_states), np.zeros(num_states), max_duration)
        for method in ("decode", "log_partition"):
            start = time.perf_counter()
            getattr(crf, method)(scores)
            elapsed = time.perf_counter() - start
            tracemalloc.start()  # a second, traced run: tracing slows it, so it is not timed
            getattr(crf, method)(scores)
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            result[f"{name}_{method}_s"] = round(elapsed, 3)
            result[f"{name}_{method}_peak_mb"] = round(peak / 2**20, 1)
    return result
