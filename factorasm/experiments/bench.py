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


def bench_decode(
    num_frames: int, num_states: int, max_duration: int, successors: int, seed: int = 0, batch: int = 8,
    peer_sizes: tuple[int, ...] = (25, 50, 100), peer_timeout_s: float = 60.0,
) -> dict[str, object]:
    """Semi-Markov inference, measured side by side in one run.

    * ``dense`` / ``sparse`` (``successors`` random successors per state) transitions with
      uniform durations up to D, and ``sparse_durations`` with a random (S, D) duration table:
      wall time of Viterbi decoding and of the log-partition, and the peak memory that
      ``tracemalloc`` sees (numpy included) in a second, untimed run, also as a multiple of one
      (T, S) float64 table;
    * ``batch``: the same T frames as ``batch`` sequences of T / batch frames, in one batched
      log-partition call and in a loop of single calls;
    * ``peer``: torch-struct's SemiMarkovCRF (if installed) on :func:`peer_problem` (S=10, D=30)
      at each of ``peer_sizes`` until one does not finish within ``peer_timeout_s`` or runs out
      of memory (its scan allocates O(T (D S)^3) at once), each in a fresh process capped at 3/4
      of the available memory; ours on the same problem at the largest size it completed; ratios.
    """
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
    sparse = Transitions.sparse(num_states, src, dst, np.full(src.size, -np.log(successors)))
    zeros = np.zeros(num_states)
    durations = np.log(rng.dirichlet(np.ones(max_duration), size=num_states))
    cases = {
        "dense": SemiMarkovCRF(Transitions.dense(dense), zeros, zeros, max_duration),
        "sparse": SemiMarkovCRF(sparse, zeros, zeros, max_duration),
        "sparse_durations": SemiMarkovCRF(sparse, zeros, zeros, max_duration, durations),
    }
    table_bytes = num_frames * num_states * 8
    result: dict[str, object] = {
        "benchmark": "decode", "T": num_frames, "S": num_states, "D": max_duration,
        "successors_sparse": successors, "seed": seed, "table_bytes_T_by_S_float64": table_bytes,
    }
    for name, crf in cases.items():
        for method in ("decode", "log_partition"):
            elapsed, peak = _timed_and_traced(lambda m=method, c=crf: getattr(c, m)(scores))
            result[f"{name}_{method}_s"] = round(elapsed, 3)
            result[f"{name}_{method}_peak_mb"] = round(peak / 2**20, 1)
            result[f"{name}_{method}_peak_over_TxS_table"] = round(peak / table_bytes, 2)
    result.update(_bench_batch(cases["sparse"], scores, batch))
    result.update(_bench_peer(peer_sizes, peer_timeout_s, seed))
    return result


def _timed_and_traced(call) -> tuple[float, int]:
    """Wall seconds of one call, and the traced peak bytes of a second (slower, untimed) one."""
    import tracemalloc

    start = time.perf_counter()
    call()
    elapsed = time.perf_counter() - start
    tracemalloc.start()
    call()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return elapsed, peak


def _bench_batch(crf, scores, batch: int) -> dict[str, object]:
    """One batched log-partition call over ``batch`` equal pieces of ``scores`` vs a loop."""
    pieces = scores[: len(scores) // batch * batch].reshape(batch, -1, scores.shape[1])
    start = time.perf_counter()
    batched = crf.log_partition(pieces)
    batched_s = time.perf_counter() - start
    start = time.perf_counter()
    looped = [crf.log_partition(piece) for piece in pieces]
    looped_s = time.perf_counter() - start
    return {
        "batch_sequences": batch, "batch_frames_each": pieces.shape[1],
        "batch_log_partition_s": round(batched_s, 3), "loop_log_partition_s": round(looped_s, 3),
        "batch_speedup": round(looped_s / batched_s, 2),
        "batch_max_abs_difference": float(abs(batched - looped).max()),
    }


def _bench_peer(sizes: tuple[int, ...], timeout_s: float, seed: int, num_states: int = 10,
                max_duration: int = 30) -> dict[str, object]:
    """torch-struct against ours on the same problems (see :func:`bench_decode`)."""
    import importlib.util
    import os

    from factorasm.experiments.peer import peer_problem, time_torch_struct

    if not sizes:
        return {"peer": "not run (no sizes)"}
    if importlib.util.find_spec("torch_struct") is None:
        return {"peer": "torch-struct not installed (pip install torch-struct)"}
    available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    completed, attempts = None, []
    for size in sizes:
        timing = time_torch_struct(size, num_states, max_duration, seed, timeout_s,
                                   memory_limit_bytes=int(available * 3 // 4))
        attempts.append({"T": size, "finished": timing is not None, **(timing or {})})
        if timing is None:
            break
        completed = timing
    result: dict[str, object] = {"peer": "torch-struct", "peer_S": num_states, "peer_D": max_duration,
                                 "peer_timeout_s": timeout_s, "peer_attempts": attempts}
    if completed is None:
        return result
    crf, scores = peer_problem(completed["T"], num_states, max_duration, seed)
    ours = {}
    for method in ("log_partition", "decode_segments"):
        repeats = 20
        start = time.perf_counter()
        for _ in range(repeats):
            getattr(crf, method)(scores)
        ours[method] = (time.perf_counter() - start) / repeats
    result.update({
        "peer_largest_completed_T": completed["T"],
        "peer_log_partition_s": round(completed["log_partition_s"], 3),
        "peer_argmax_s": round(completed["argmax_s"], 3),
        "ours_log_partition_s": round(ours["log_partition"], 5),
        "ours_decode_s": round(ours["decode_segments"], 5),
        "speedup_log_partition": round(completed["log_partition_s"] / ours["log_partition"], 1),
        "speedup_argmax": round(completed["argmax_s"] / ours["decode_segments"], 1),
    })
    return result
