"""Benchmarks printed as one JSON object by ``factorasm bench NAME --json``.

Timings are wall-clock on whatever machine runs them: compare figures measured side by side in
one run (ratios), not absolute times across machines.
"""

from __future__ import annotations

import random
import time
from collections.abc import Sequence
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


def bench_score(seed: int = 0, naive_frames: int = 4, gtsam_frames: int = 30,
                sizes: tuple[tuple[int, int, int], ...] = ((6, 10, 3000), (10, 300, 1000)),
                parallel_gtsam_frames: int = 40, repeats: int = 3) -> dict[str, object]:
    """(frame x hypothesis) scores per second of the pose-graph factor, side by side: naive
    GTSAM (one graph per frame and state), component-cached GTSAM and the closed-form fast path,
    at each (N parts, S states, T frames) of ``sizes`` (default N=6, S=10, T=3000 and N=10,
    S=300, T=1000), on random models and states (see :func:`random_problem`). The GTSAM paths
    run on the first ``naive_frames`` / ``gtsam_frames`` frames (rates, not totals); the fast
    path on all. Each path runs ``repeats`` times, interleaved; the rate is the best run's
    (``*_median_scores_per_s`` the median's: shared machines are noisy). Then, at the last size,
    the fast path (all frames) and cached GTSAM (the first ``parallel_gtsam_frames``) on 1 and
    2 worker processes (warm pools), with the largest difference from the serial scores."""
    import numpy as np

    from factorasm.factors import PoseGraphFactor
    from factorasm.factors.parallel import ParallelScorer

    result: dict[str, object] = {"benchmark": "score", "seed": seed}
    fast, cached = PoseGraphFactor(backend="fast"), PoseGraphFactor(backend="gtsam")
    for num_parts, num_states, num_frames in sizes:
        states, observations, shown_states = random_problem(num_parts, num_states, num_frames, seed)
        tag = f"N{num_parts}_S{num_states}_T{num_frames}"
        runs: dict[str, list[float]] = {}
        for _ in range(repeats):
            for name, factor, frames, method in (
                ("naive_gtsam", cached, naive_frames, "score_per_hypothesis"),
                ("cached_gtsam", cached, gtsam_frames, "score"),
                ("fast", fast, num_frames, "score"),
            ):
                subset = observations.frames(slice(0, frames))
                start = time.perf_counter()
                scores = getattr(factor, method)(subset, states)
                runs.setdefault(name, []).append(frames * num_states / (time.perf_counter() - start))
                if name == "naive_gtsam":
                    reference = scores
        rates = {name: max(values) for name, values in runs.items()}
        result[f"{tag}_scores_per_s"] = {k: round(v, 1) for k, v in rates.items()}
        result[f"{tag}_median_scores_per_s"] = {k: round(float(np.median(v)), 1) for k, v in runs.items()}
        result[f"{tag}_fast_over_naive_gtsam"] = round(rates["fast"] / rates["naive_gtsam"], 1)
        result[f"{tag}_cached_over_naive_gtsam"] = round(rates["cached_gtsam"] / rates["naive_gtsam"], 1)
        # Agreement where the hypothesis is the frame's true state (plausible), and everywhere.
        check = fast.score(observations.frames(slice(0, naive_frames)), states)
        difference = np.abs(check - reference) / np.maximum(1.0, np.abs(reference))
        shown = [states.index(s) for s in shown_states[:naive_frames]]
        result[f"{tag}_fast_vs_naive_relative_difference_true_states_max"] = float(difference[np.arange(naive_frames), shown].max())
        result[f"{tag}_fast_vs_naive_relative_difference_all_median"] = float(np.median(difference))
    num_parts, num_states, num_frames = sizes[-1]
    states, observations, _ = random_problem(num_parts, num_states, num_frames, seed)
    for name, factor, frames in (("fast", fast, num_frames), ("cached_gtsam", cached, parallel_gtsam_frames)):
        subset = observations.frames(slice(0, frames))
        serial = factor.score(subset, states)
        for workers in (1, 2):
            with ParallelScorer(workers) as pool:
                pool.score(factor, subset.frames(slice(0, workers)), states[:2])  # warm the workers
                start = time.perf_counter()
                scores = pool.score(factor, subset, states)
                elapsed = time.perf_counter() - start
            result[f"parallel_{name}_{workers}_workers_s"] = round(elapsed, 3)
            result[f"parallel_{name}_{workers}_workers_max_abs_difference"] = float(np.abs(scores - serial).max())
        result[f"parallel_{name}_speedup_2_workers"] = round(
            result[f"parallel_{name}_1_workers_s"] / result[f"parallel_{name}_2_workers_s"], 2)
    return result


def random_problem(num_parts: int, num_states: int, num_frames: int, seed: int):
    """A seeded random model (``num_parts`` parts of distinct types, three holes each at random
    on a 40 cm body), ``num_states`` distinct states from random build walks (each walk adds
    feasible connections one at a time until it is one component), and simulated observations
    (2 degrees, 1 cm noise, 10% of parts missing), frame t showing a random one of the states:
    ``(states, observations, shown)``."""
    import numpy as np

    from factorasm.assembly import AssemblyState, StateVocabulary, feasible_connections, model_from_dict
    from factorasm.data.simulated_poses import simulate_pose_observations

    rng = np.random.default_rng(seed)

    def unit(vector):
        return (vector / np.linalg.norm(vector)).tolist()

    types = {}
    for k in range(num_parts):
        contacts = {}
        for c in range(3):
            normal = rng.normal(size=3)
            contacts[f"hole_{c + 1}"] = {"kind": "hole", "position": rng.uniform(-0.2, 0.2, 3).tolist(),
                                         "normal": unit(normal), "x_axis": unit(np.cross(normal, rng.normal(size=3)))}
        types[f"type_{k}"] = {"contacts": contacts}
    model = model_from_dict({
        "name": f"random_{num_parts}", "parts": {f"part_{k}": f"type_{k}" for k in range(num_parts)},
        "part_types": types, "mating": [{"kinds": ["hole", "hole"], "twists_deg": [0]}],
    }, "<random model>")
    vocab = StateVocabulary(model, [AssemblyState.empty(model)])
    for _ in range(100 * num_states):
        if len(vocab) >= num_states:
            break
        state = AssemblyState.empty(model)
        while len(state.components) > 1 and len(vocab) < num_states:
            options = list(feasible_connections(state))
            if not options:
                break
            state = options[rng.integers(len(options))][1]
            vocab.add(state)
    states = list(vocab)[:num_states]
    shown = [states[i] for i in rng.integers(len(states), size=num_frames)]
    return states, simulate_pose_observations(shown, seed=seed + 1, missing=0.1), shown


def bench_crossval(model_path: str | Path, seed: int = 0, factor: str | None = None,
                   executors: Sequence[tuple[str, int]] = (("local", 1), ("local", 2), ("dask", 2)),
                   knobs: dict[str, str] | None = None) -> dict[str, object]:
    """Wall time of the full leave-one-video-out run on the default twin (``seed``; ``knobs``
    change it, as ``--knob`` does), once per
    executor in ``executors`` (kind, workers), side by side in one process, into fresh folders:
    preparation, folds and outputs (plots included), with the twin generated once beforehand
    (timed apart). Also whether every executor gave the same predictions and metrics."""
    import tempfile

    from factorasm.data.synthetic import TwinConfig, cached_twin
    from factorasm.experiments.crossval import CrossvalPlan, run_crossval
    from factorasm.experiments.executors import make_executor
    from factorasm.experiments.outputs import load_fold_results

    model_path = Path(model_path).resolve()
    factor = factor or next(iter(load_model(model_path).factor_specs))
    result: dict[str, object] = {"benchmark": "crossval", "seed": seed, "factor": factor}
    with tempfile.TemporaryDirectory() as scratch:
        start = time.perf_counter()
        data = cached_twin(seed, TwinConfig.with_knobs(knobs or {}), Path(scratch) / "cache")
        result["twin_generation_s"] = round(time.perf_counter() - start, 2)
        plan = CrossvalPlan(model_path, data, factor)
        outcomes = {}
        for kind, workers in executors:
            name = f"{kind}_{workers}_workers"
            start = time.perf_counter()
            with make_executor(kind, workers) as executor:
                table = run_crossval(plan, Path(scratch) / name, executor)
            result[f"{name}_s"] = round(time.perf_counter() - start, 2)
            outcomes[name] = sorted((r["video"], r["predicted"], r["metrics"]) for r in load_fold_results(Path(scratch) / name))
            result[f"{name}_summary"] = table
    names = list(outcomes)
    result["identical_across_executors"] = all(outcomes[n] == outcomes[names[0]] for n in names)
    if "local_1_workers_s" in result and "local_2_workers_s" in result:
        result["speedup_2_local_workers"] = round(result["local_1_workers_s"] / result["local_2_workers_s"], 2)
    result["target_s"] = 120
    return result
