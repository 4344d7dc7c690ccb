"""``factorasm bench decode``: semi-Markov inference, the plain DP and torch-struct side by side.

Four comparisons, each timed warm (one untimed call, then the best and the median of
``repeats`` interleaved calls, :mod:`benchmarks.timing`):

* ``library``: :class:`factorasm.segmental.SemiMarkovCRF` Viterbi (``decode``) and log-partition
  at T x S x D (default 10,000 x 300 x 300) with dense or sparse (``successors`` per state)
  transitions, uniform durations or an (S, D) log-normal duration table fitted
  (:func:`~factorasm.segmental.fit_duration_log_prob`) to segment lengths drawn per state, and the peak memory
  ``tracemalloc`` sees (numpy included) in one more, untimed call, also as a multiple of one
  (T, S) float64 table; ``batch``: one batched log-partition call against a loop of single ones.
* ``standard``: the standard plain recursion (:func:`benchmarks.reference_dp.standard_dp`,
  O(T·S² + T·D·S), O(T·E + T·D·S) over sparse edges; vectorised numpy) on the same problems as
  ``library``, in the same run (warmed up on the first 500 frames), both answers checked
  against the library's; ``standard_over_ours_*`` is the ratio the README reports.
* ``reference``: the textbook O(T·D·S²) dynamic program, kept as an oracle (:mod:`benchmarks.reference_dp`) against
  the library on :func:`benchmarks.peer.peer_problem` at each (T, S, D) of ``reference_sizes``
  and of the peer's sizes, with uniform durations (``"durations": "uniform"``) and with a
  random (S, D) duration table (``"table"``): both are exact, so log Z and the Viterbi score
  must agree (they are checked); the ratio is what the library's recursion (the ``s'`` sum
  factored out of the ``d`` sum, sliding-window maxima and sums for uniform durations:
  O(T·S + T·E); compiled O(T·D·S + T·E) windows for a table) saves over the textbook
  recursion, which is numpy.
* ``peer``: torch-struct's ``SemiMarkovCRF`` (Rush, ACL 2020 demos) at S=10, D=30 and each T of
  ``peer_sizes`` (until one fails or exceeds ``peer_timeout_s`` per call), each task in a fresh
  process (:func:`benchmarks.peer.time_torch_struct`). Its log-depth parallel scan does
  O(T (D S)^3) work to reach O(log T) depth, a GPU design; here it runs on the CPU, so
  ``torch_struct_over_reference`` is the price of that design on a CPU against the plain DP of
  the same model, not a verdict on torch-struct on a GPU.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import tracemalloc
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from benchmarks.peer import peer_problem, time_torch_struct
from benchmarks.reference_dp import reference_dp, standard_dp
from benchmarks.timing import Timing, interleaved, rounded
from factorasm.segmental import SemiMarkovCRF, Transitions, fit_duration_log_prob

PEER_STATES, PEER_DURATION = 10, 30
"""The peer's problem size besides T (torch-struct's chart grows as (D S)^2 per position)."""


def bench_decode(
    num_frames: int = 10_000, num_states: int = 300, max_duration: int = 300, successors: int = 10, seed: int = 0,
    batch: int = 8, repeats: int = 3, reference_sizes: Sequence[tuple[int, int, int]] = ((1000, 30, 30), (300, 100, 100)),
    peer_sizes: Sequence[int] = (25,), peer_timeout_s: float = 60.0,
) -> dict[str, object]:
    """The three comparisons of the module docstring, as one JSON-ready dict."""
    rng = np.random.default_rng(seed)
    scores = rng.normal(size=(num_frames, num_states))
    cases = library_cases(num_states, max_duration, successors, rng)
    result: dict[str, object] = {
        "benchmark": "decode", "T": num_frames, "S": num_states, "D": max_duration,
        "successors_sparse": successors, "seed": seed, "repeats": repeats,
        "timing": f"wall seconds, best and median of {repeats} interleaved runs after one warm-up run",
        "table_bytes_T_by_S_float64": num_frames * num_states * 8,
    }
    result["library"] = _bench_library(cases, scores, repeats)
    result["standard"] = _bench_standard(cases, scores, repeats, result["library"])
    result["batch"] = _bench_batch(cases["sparse"], scores, batch, repeats)
    peer = _bench_peer(peer_sizes, peer_timeout_s, seed, repeats)
    sizes = list(dict.fromkeys([*map(tuple, reference_sizes),
                                *((T, PEER_STATES, PEER_DURATION) for T in peer.pop("_completed", []))]))
    result["reference"] = [_bench_reference(*size, seed, repeats, table) for size in sizes for table in (False, True)]
    by_size = {(r["T"], r["S"], r["D"]): r for r in result["reference"] if r["durations"] == "uniform"}
    for record in peer.get("completed", []):
        record.update(_peer_ratios(record, by_size[(record["T"], PEER_STATES, PEER_DURATION)], seed))
    result["peer"] = peer
    result["ratios"] = {
        "standard.*.standard_over_ours_*": "standard O(T S^2 + T D S) numpy recursion time / library time, same "
                                           "problem, same answers",
        "reference.*.reference_over_ours_*": "textbook O(T D S^2) numpy DP time / library time, same model, same "
                                             "answers: what the library's recursion saves",
        "peer.completed.*.torch_struct_over_reference_*": "torch-struct (CPU, log-depth scan) time / plain DP "
                                                          "time on the same problem",
        "peer.completed.*.torch_struct_over_ours_*": "torch-struct (CPU) time / library time on the same problem",
    }
    return result


def library_cases(num_states: int, max_duration: int, successors: int,
                  rng: np.random.Generator) -> dict[str, SemiMarkovCRF]:
    """``dense`` (uniform over the other states), ``sparse`` (``successors`` random successors
    per state, uniform) with uniform durations up to D, and ``sparse_durations`` with an (S, D)
    log-normal table fitted to 40 lengths per state, drawn from a negative binomial of a random
    mean in [5, D/2]; zero start and end priors."""
    dense = np.full((num_states, num_states), -np.log(num_states - 1))
    np.fill_diagonal(dense, -np.inf)
    src = np.repeat(np.arange(num_states), successors)
    dst = np.concatenate([
        rng.choice(np.delete(np.arange(num_states), s), successors, replace=False) for s in range(num_states)
    ])
    sparse = Transitions.sparse(num_states, src, dst, np.full(src.size, -np.log(successors)))
    zeros = np.zeros(num_states)
    means = rng.uniform(5, max(6, max_duration / 2), size=num_states)
    lengths = [1 + rng.negative_binomial(4, 4 / (4 + mean - 1), size=40) for mean in means]
    durations = fit_duration_log_prob([np.minimum(d, max_duration) for d in lengths], np.full(num_states, max_duration),
                                      "lognormal", 0.1)
    return {
        "dense": SemiMarkovCRF(Transitions.dense(dense), zeros, zeros, max_duration),
        "sparse": SemiMarkovCRF(sparse, zeros, zeros, max_duration),
        "sparse_durations": SemiMarkovCRF(sparse, zeros, zeros, max_duration, durations),
    }


def _figures(timing: Timing) -> dict[str, float]:
    return {"best": rounded(timing.best), "median": rounded(timing.median)}


def _bench_library(cases: dict[str, SemiMarkovCRF], scores: np.ndarray, repeats: int) -> dict[str, object]:
    calls: dict[str, Callable[[], Any]] = {
        f"{name}.{method}": (lambda m=method, c=crf: getattr(c, m)(scores))
        for name, crf in cases.items() for method in ("decode", "log_partition")
    }
    timings, _ = interleaved(calls, repeats)
    table = scores.shape[0] * scores.shape[1] * 8
    out: dict[str, dict[str, object]] = {name: {} for name in cases}
    for key, call in calls.items():
        name, method = key.split(".")
        peak = _traced_peak(call)
        out[name][f"{method}_s"] = _figures(timings[key])
        out[name][f"{method}_peak_mb"] = round(peak / 2**20, 1)
        out[name][f"{method}_peak_over_TxS_table"] = round(peak / table, 2)
    return out


def _bench_standard(cases: dict[str, SemiMarkovCRF], scores: np.ndarray, repeats: int,
                    library: dict[str, dict[str, object]]) -> dict[str, object]:
    """The standard recursion on each library case: times, agreement with the library (log Z,
    Viterbi score and segmentation) and the ratios to the library's times of ``library``."""
    out: dict[str, object] = {}
    head = scores[:500]
    for name, crf in cases.items():
        timings, values = interleaved(
            {"log_partition": lambda c=crf: standard_dp(c, scores, "log"), "decode": lambda c=crf: standard_dp(c, scores, "max")},
            repeats, warm_up={"log_partition": lambda c=crf: standard_dp(c, head, "log"),
                              "decode": lambda c=crf: standard_dp(c, head, "max")})
        ours = crf.decode_segments(scores)
        out[name] = {
            "log_partition_s": _figures(timings["log_partition"]), "decode_s": _figures(timings["decode"]),
            "log_partition_abs_difference": abs(values["log_partition"].value - float(crf.log_partition(scores))),
            "viterbi_score_abs_difference": abs(values["decode"].value - crf.score(scores, ours)),
            "same_segmentation": values["decode"].segments == ours,
            **{f"standard_over_ours_{method}": rounded(timings[method].best / library[name][f"{method}_s"]["best"], 3)
               for method in ("log_partition", "decode")},
        }
    return out


def _traced_peak(call: Callable[[], Any]) -> int:
    """Peak bytes ``tracemalloc`` sees during one (slower, untimed) call."""
    tracemalloc.start()
    try:
        call()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _bench_batch(crf: SemiMarkovCRF, scores: np.ndarray, batch: int, repeats: int) -> dict[str, object]:
    """One batched log-partition call over ``batch`` equal pieces of ``scores`` vs a loop."""
    pieces = scores[: len(scores) // batch * batch].reshape(batch, -1, scores.shape[1])
    timings, values = interleaved({"batched": lambda: crf.log_partition(pieces),
                                   "loop": lambda: np.array([crf.log_partition(p) for p in pieces])}, repeats)
    return {
        "sequences": batch, "frames_each": pieces.shape[1],
        "batched_log_partition_s": _figures(timings["batched"]), "loop_log_partition_s": _figures(timings["loop"]),
        "speedup_best": rounded(timings["loop"].best / timings["batched"].best, 3),
        "max_abs_difference": float(np.abs(values["batched"] - values["loop"]).max()),
    }


def _bench_reference(num_frames: int, num_states: int, max_duration: int, seed: int, repeats: int,
                     table: bool) -> dict[str, object]:
    """The plain DP and the library on :func:`peer_problem` (T, S, D), with a random (S, D)
    duration table if ``table``: times and agreement."""
    crf, scores = peer_problem(num_frames, num_states, max_duration, seed)
    if table:
        durations = np.log(np.random.default_rng(seed).dirichlet(np.ones(max_duration), size=num_states))
        crf = dataclasses.replace(crf, duration_log_prob=durations)
    timings, values = interleaved({
        "reference_log_partition": lambda: reference_dp(crf, scores, "log"),
        "reference_viterbi": lambda: reference_dp(crf, scores, "max"),
        "ours_log_partition": lambda: crf.log_partition(scores),
        "ours_decode": lambda: crf.decode_segments(scores),
    }, repeats)
    ours_best = crf.score(scores, values["ours_decode"])
    return {
        "T": num_frames, "S": num_states, "D": max_duration, "durations": "table" if table else "uniform",
        **{f"{name}_s": _figures(timing) for name, timing in timings.items()},
        "log_partition_abs_difference": abs(values["reference_log_partition"].value - float(values["ours_log_partition"])),
        "viterbi_score_abs_difference": abs(values["reference_viterbi"].value - ours_best),
        "same_segmentation": values["reference_viterbi"].segments == values["ours_decode"],
        "reference_over_ours_log_partition": rounded(timings["reference_log_partition"].best
                                                     / timings["ours_log_partition"].best, 3),
        "reference_over_ours_decode": rounded(timings["reference_viterbi"].best / timings["ours_decode"].best, 3),
    }


def _bench_peer(sizes: Sequence[int], timeout_s: float, seed: int, repeats: int) -> dict[str, Any]:
    """torch-struct warm at each T of ``sizes`` (S=10, D=30) until one fails; ``_completed``
    lists the sizes that finished (for the reference and library runs at those sizes)."""
    if not sizes:
        return {"peer": "not run (no sizes)"}
    if importlib.util.find_spec("torch_struct") is None:
        return {"peer": "torch-struct not installed (pip install torch-struct)"}
    available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    completed, attempts = [], []
    for size in sizes:
        timing = time_torch_struct(size, PEER_STATES, PEER_DURATION, seed, timeout_s, repeats=repeats,
                                   memory_limit_bytes=int(available * 3 // 4))
        attempts.append({"T": size, "finished": timing is not None})
        if timing is None:
            break
        completed.append(timing)
    return {"peer": "torch-struct", "S": PEER_STATES, "D": PEER_DURATION, "timeout_s_per_call": timeout_s,
            "attempts": attempts, "completed": completed, "_completed": [t["T"] for t in completed]}


def _peer_ratios(peer: dict[str, Any], reference: dict[str, Any], seed: int) -> dict[str, object]:
    """torch-struct's figures (rounded), its agreement with the library (log Z, and the score of
    its argmax path against the Viterbi score) and its ratios to the plain DP and the library."""
    crf, scores = peer_problem(peer["T"], PEER_STATES, PEER_DURATION, seed)
    agreement = {
        "log_partition_abs_difference_vs_ours": abs(peer.pop("log_partition") - crf.log_partition(scores)),
        "argmax_score_abs_difference_vs_ours": abs(peer.pop("argmax_score")
                                                   - crf.score(scores, crf.decode_segments(scores))),
    }
    figures: dict[str, object] = {**agreement,
        "torch_struct_log_partition_s": {"best": rounded(peer.pop("log_partition_s")),
                                         "median": rounded(peer.pop("log_partition_median_s"))},
        "torch_struct_argmax_s": {"best": rounded(peer.pop("argmax_s")), "median": rounded(peer.pop("argmax_median_s"))},
    }
    ts_log, ts_arg = figures["torch_struct_log_partition_s"]["best"], figures["torch_struct_argmax_s"]["best"]
    figures.update({
        "torch_struct_over_reference_log_partition": rounded(ts_log / reference["reference_log_partition_s"]["best"], 3),
        "torch_struct_over_reference_viterbi": rounded(ts_arg / reference["reference_viterbi_s"]["best"], 3),
        "torch_struct_over_ours_log_partition": rounded(ts_log / reference["ours_log_partition_s"]["best"], 3),
        "torch_struct_over_ours_decode": rounded(ts_arg / reference["ours_decode_s"]["best"], 3),
    })
    return figures
