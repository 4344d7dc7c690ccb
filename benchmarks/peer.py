"""A peer implementation to check and time our semi-Markov CRF against: torch-struct.

Only the tests (``tests/test_peer_torch_struct.py``) and the decode benchmark
(:mod:`benchmarks.decode`) use this bridge, so it lives beside the library, not in it.

torch-struct (A. Rush, "Torch-Struct: Deep Structured Prediction Library", ACL 2020 demos;
https://github.com/harvardnlp/pytorch-struct) has a ``SemiMarkovCRF`` distribution whose
``partition`` is log Z and whose ``argmax`` is the Viterbi segmentation, computed by a
parallel (log-depth) scan over a chart of ``(K-1) * C`` "label, frames left" states. It is a
test-only dependency (``pip install torch-struct``; version 0.5, the one on PyPI, runs on
torch 2.x): this module imports it lazily.

torch-struct's convention (read from ``torch_struct/semimarkov.py``, version 0.5)
-------------------------------------------------------------------------------
Potentials are ``edge[b, n, k, c, c']`` of shape ``(batch, N-1, K, C, C)``:

* a sequence has ``N`` positions; position 0 is a boundary with a label of its own, and an
  edge ``(n, k, c, c')`` is a segment of label ``c`` ("to", ``z_{n+1}`` in its docstring)
  covering positions ``n+1 .. n+k``, entered from a segment of label ``c'`` ("from") that
  ends at position ``n`` (for ``n = 0``: from position 0's label). Edges must chain:
  ``n_{m+1} = n_m + k_m``, the first at ``n = 0``, the last ending at ``n + k = N - 1``;
* ``k`` is the duration, ``1 <= k <= K - 1``; the ``k = 0`` slice is never read;
* log Z sums over every label of position 0 and of the last segment; self-transitions
  ``c == c'`` are allowed (nothing in torch-struct forbids them);
* ``argmax`` is the gradient of the max-semiring score: a 0/1 tensor of the same shape with
  a 1 at each edge of the best path (one path even with ties: ``torch.max`` routes the
  gradient to one index);
* ``lengths`` (``(batch,)``, values ``N_b <= N``, at least one equal to ``N``) masks
  positions ``>= N_b - 1``. In 0.5 it is wrong for a batch of unequal lengths: the "frames
  left" count-down inside a segment is cut at ``min(lengths)`` for *every* sequence, so in the
  longer ones only one-frame segments may end past the shortest one's end and log Z comes out
  too small (issue harvardnlp/pytorch-struct#110, fixed upstream after the 0.5 release, which
  is still the latest on PyPI). :func:`torch_struct_batch_potentials` pads instead, exactly.
* there is no true -inf: the chart's zero is -1e5 (masks -1e9), so ``-inf`` potentials are
  fine and exact (log-sum-exp and max treat them as absent), but a problem with *no* possible
  labelling comes back as a large negative number (about -1e5 or below), not ``-inf``, and
  its argmax is a "path" through those zeros whose edges do not chain (ValueError here).

Our model in those terms
------------------------
Frames ``0..T-1`` are positions ``1..T`` (``N = T + 1``): our segment ``(s, b, e)`` is the
edge ``(n=b, k=e-b+1, c=s, c'=previous state)``. No extra label or position is needed:

* start prior: position 0's label is pinned to label 0 (edges at ``n = 0`` are ``-inf``
  unless ``c' = 0``) and ``w_seq * start[c]`` goes into those edges;
* end prior: ``w_seq * end[c]`` goes into every edge with ``n + k = T``;
* transitions: ``w_seq * A[c', c]`` into every edge with ``n > 0`` (so ``c == c'`` gets the
  diagonal's ``-inf``); durations: ``w_dur * log p(k | c)``, ``-inf`` for ``k > D_c`` and for
  segments that would run past the last frame; observations: ``w_obs * sum x[b..e, c]``.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from factorasm.segmental import Segment, SemiMarkovCRF
from factorasm.segmental.semimarkov import weighted

if TYPE_CHECKING:
    import torch

_INSTALL_HINT = "torch-struct is not installed: it is a test-only dependency; run `pip install torch-struct`"


def _torch_struct() -> Any:
    """The ``torch_struct`` module, or an ImportError saying how to install it."""
    try:
        import torch_struct
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(_INSTALL_HINT) from error
    return torch_struct


def _check(crf: SemiMarkovCRF, log_scores: ArrayLike) -> np.ndarray:
    scores = np.asarray(log_scores, dtype=np.float64)
    if scores.ndim != 2 or scores.shape[0] < 1 or scores.shape[1] != crf.num_states:
        raise ValueError(f"log_scores must be (T, S={crf.num_states}) with T >= 1, got shape {scores.shape}")
    if np.isnan(scores).any() or np.isposinf(scores).any():
        raise ValueError("log_scores contains NaN or +inf")
    return scores


def _edges(crf: SemiMarkovCRF, scores: np.ndarray, num_positions: int, width: int) -> np.ndarray:
    """(num_positions, width, S, S) edge potentials ``[n, k, to, from]`` for one sequence.

    ``num_positions >= T``: positions ``n >= T`` are padding that every path crosses in one
    way only, with score 0: a duration-1 step into label 0 (from any label at ``n = T``, from
    label 0 after that). ``width = K`` is the duration axis (``k = 0`` unused).
    """
    num_frames, num_states = scores.shape
    observed = weighted(crf.w_obs, scores)
    impossible = np.isneginf(observed)
    # Cumulative sums with -inf frames kept out (-inf - -inf is NaN) and counted apart.
    cumulative = np.vstack([np.zeros(num_states), np.cumsum(np.where(impossible, 0.0, observed), axis=0)])
    dead = np.vstack([np.zeros(num_states, dtype=np.intp), np.cumsum(impossible, axis=0)])

    first = np.arange(num_frames)[:, None]  # n
    duration = np.arange(width)[None, :]  # k
    last = np.minimum(first + duration, num_frames)  # n + k, clipped
    inside = (duration >= 1) & (first + duration <= num_frames)
    segment = cumulative[last] - cumulative[first]  # (T, K, S)
    segment[(dead[last] - dead[first]) > 0] = -np.inf
    segment[~inside] = -np.inf

    durations = np.zeros((width, num_states))  # row k: w_dur * log p(k | s)
    if crf.duration_log_prob is not None:
        columns = min(width - 1, crf.duration_log_prob.shape[1])
        durations[1:columns + 1] = weighted(crf.w_dur, crf.duration_log_prob[:, :columns].T)
        durations[columns + 1:] = -np.inf
    durations[np.arange(width)[:, None] > np.asarray(crf.max_duration)[None, :]] = -np.inf
    durations[0] = -np.inf
    segment = segment + durations[None]
    ends_last = (first + duration == num_frames)[:, :, None]
    segment = np.where(ends_last, segment + weighted(crf.w_seq, crf.end)[None, None], segment)

    moves = weighted(crf.w_seq, crf.transitions.to_dense()).T  # [to, from]
    opening = np.full((num_states, num_states), -np.inf)
    opening[:, 0] = weighted(crf.w_seq, crf.start)  # position 0's label pinned to 0
    edges = np.full((num_positions, width, num_states, num_states), -np.inf)
    edges[:num_frames] = segment[:, :, :, None] + moves[None, None]
    edges[0] = segment[0][:, :, None] + opening[None]
    if num_positions > num_frames:
        edges[num_frames, 1, 0, :] = 0.0
        edges[num_frames + 1:, 1, 0, 0] = 0.0
    return edges


def _width(crf: SemiMarkovCRF, num_frames: int) -> int:
    """K: one more than the longest possible segment (never longer than T)."""
    return int(min(int(np.max(crf.max_duration)), num_frames)) + 1


def torch_struct_potentials(crf: SemiMarkovCRF, log_scores: ArrayLike) -> torch.Tensor:
    """torch-struct's edge potentials for our CRF and a (T, S) float array of log-scores.

    Returns a float64 tensor of shape ``(1, T, K, S, S)`` with ``K = min(max D_s, T) + 1``,
    indexed ``[0, n, k, to, from]`` (see the module docstring): ``-inf`` marks what our model
    forbids (self-transitions, durations over ``D_s``, ``-inf`` scores and priors), which
    torch-struct's log-sum-exp and max take exactly. ``torch_struct.SemiMarkovCRF(potentials)``
    then has ``partition == crf.log_partition(log_scores)``.
    """
    import torch

    scores = _check(crf, log_scores)
    edges = _edges(crf, scores, scores.shape[0], _width(crf, scores.shape[0]))
    return torch.from_numpy(edges[None].copy())


def torch_struct_batch_potentials(
    crf: SemiMarkovCRF, batch_scores: Sequence[ArrayLike]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Potentials for a batch of (T_b, S) score arrays of different lengths, padded exactly.

    Returns ``(potentials, lengths)``: potentials float64 ``(B, T_max, K, S, S)``, lengths long
    ``(B,)`` with ``T_b + 1`` (torch-struct's ``N_b``). Padding positions ``T_b..T_max-1`` hold a
    single zero-score path of duration-1 steps in label 0, so ``SemiMarkovCRF(potentials)``
    *without* ``lengths`` is exact for every sequence; passing ``lengths`` as well should change
    nothing, but torch-struct 0.5 gets it wrong for unequal lengths (module docstring).
    """
    import torch

    arrays = [_check(crf, scores) for scores in batch_scores]
    if not arrays:
        raise ValueError("batch_scores is empty")
    longest = max(a.shape[0] for a in arrays)
    width = _width(crf, longest)
    edges = np.stack([_edges(crf, a, longest, width) for a in arrays])
    lengths = torch.tensor([a.shape[0] + 1 for a in arrays], dtype=torch.long)
    return torch.from_numpy(edges), lengths


def _distribution(potentials: torch.Tensor, lengths: torch.Tensor | None = None) -> Any:
    torch_struct = _torch_struct()
    with warnings.catch_warnings():
        # torch.distributions asks subclasses for arg_constraints; torch-struct 0.5 has none.
        warnings.simplefilter("ignore", UserWarning)
        return torch_struct.SemiMarkovCRF(potentials, lengths=lengths)


def _log_partitions(potentials: torch.Tensor) -> list[float]:
    import torch

    with torch.no_grad():
        return [float(v) for v in _distribution(potentials).partition]


def _argmax_segments(parts: torch.Tensor, num_frames: int) -> list[Segment]:
    """Our segments from one sequence's (N-1, K, C, C) 0/1 argmax tensor.

    Checks that its edges chain into one path: each starts where the last ended, and comes
    from the last one's label (from label 0 at ``n = 0``). When no labelling is possible the
    max-semiring path runs through torch-struct's finite chart "zeros" (-1e5, -1e9), which
    carry no edge, so the edges found then do not chain: ValueError.
    """
    on = sorted(tuple(int(i) for i in edge) for edge in parts.nonzero().tolist() if edge[0] < num_frames)
    segments = []
    covered, previous = 0, 0
    for n, k, label, origin in on:
        if n != covered or origin != previous:
            break
        segments.append(Segment(label, n, n + k - 1))
        covered, previous = n + k, label
    if covered != num_frames or len(segments) != len(on):
        raise ValueError("torch-struct's argmax is not one path over every frame: no labelling is possible")
    return segments


def torch_struct_log_partition(crf: SemiMarkovCRF, log_scores: ArrayLike) -> float:
    """log Z by torch-struct for our CRF and (T, S) log-scores (about -1e5 or below, not
    ``-inf``, when no labelling is possible: torch-struct's chart has no true zero)."""
    return _log_partitions(torch_struct_potentials(crf, log_scores))[0]


def torch_struct_decode_segments(crf: SemiMarkovCRF, log_scores: ArrayLike) -> list[Segment]:
    """torch-struct's argmax for our CRF and (T, S) log-scores, as our segments in time order.

    Raises ValueError when the argmax does not cover frames ``0..T-1`` (no possible labelling).
    """
    scores = _check(crf, log_scores)
    parts = _distribution(torch_struct_potentials(crf, scores)).argmax
    return _argmax_segments(parts[0], scores.shape[0])


def torch_struct_batch_log_partition(crf: SemiMarkovCRF, batch_scores: Sequence[ArrayLike]) -> list[float]:
    """log Z of each (T_b, S) array in one batched torch-struct call (exact padding, no ``lengths``)."""
    potentials, _ = torch_struct_batch_potentials(crf, batch_scores)
    return _log_partitions(potentials)


def torch_struct_batch_decode_segments(
    crf: SemiMarkovCRF, batch_scores: Sequence[ArrayLike]
) -> list[list[Segment]]:
    """The argmax segmentation of each (T_b, S) array in one batched torch-struct call."""
    potentials, lengths = torch_struct_batch_potentials(crf, batch_scores)
    parts = _distribution(potentials).argmax
    return [_argmax_segments(parts[b], int(lengths[b]) - 1) for b in range(len(lengths))]


# ------------------------------------------------------------------------------------ timing
def peer_problem(num_frames: int, num_states: int, max_duration: int, seed: int) -> tuple[SemiMarkovCRF, np.ndarray]:
    """The seeded random problem both sides are timed on: ``(crf, scores)``.

    ``rng = np.random.default_rng(seed)``; scores: (T, S) standard normal; transitions: dense,
    ``-log(S - 1)`` off the diagonal (uniform over the other states), ``-inf`` on it; zero start
    and end priors; one ``max_duration`` for every state; no duration distribution; unit weights.
    """
    if num_frames < 1 or num_states < 1 or max_duration < 1:
        raise ValueError("num_frames, num_states and max_duration must be >= 1")
    rng = np.random.default_rng(seed)
    scores = rng.normal(size=(num_frames, num_states))
    off = -np.log(num_states - 1) if num_states > 1 else -np.inf
    transitions = np.full((num_states, num_states), off)
    np.fill_diagonal(transitions, -np.inf)
    crf = SemiMarkovCRF(transitions, np.zeros(num_states), np.zeros(num_states), max_duration)
    return crf, scores


def _default_memory_limit() -> int:
    """Half the memory available now (bytes): the child must not push the machine into OOM."""
    try:
        available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        available = 8 << 30
    return int(available // 2)


def _measure_in_child(
    task: str, num_frames: int, num_states: int, max_duration: int, seed: int, repeats: int,
    timeout_s: float, memory_limit_bytes: int | None, startup_timeout_s: float,
) -> dict[str, Any] | None:
    """``{"seconds": [...], "value": v}`` of one torch-struct task in a fresh interpreter, or None
    (timeout, failure).

    The child builds the problem and the potentials, prints ``ready``, runs ``task`` once
    untimed (warm-up) and then ``repeats`` times, printing one line per call; it is killed when
    any call takes longer than ``timeout_s``.
    """
    root = str(Path(__file__).resolve().parents[1])  # the checkout holding benchmarks/ and factorasm/
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
    limit = _default_memory_limit() if memory_limit_bytes is None else memory_limit_bytes
    args = [sys.executable, "-m", "benchmarks.peer", task, str(num_frames), str(num_states),
            str(max_duration), str(seed), str(int(limit)), str(repeats)]
    child = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=root)
    lines: queue.Queue[str | None] = queue.Queue()
    errors: list[str] = []

    def pump_stdout() -> None:
        for line in child.stdout:
            lines.put(line)
        lines.put(None)

    def pump_stderr() -> None:
        errors.extend(child.stderr)

    threads = [threading.Thread(target=pump_stdout, daemon=True), threading.Thread(target=pump_stderr, daemon=True)]
    for thread in threads:
        thread.start()
    try:
        ready = lines.get(timeout=startup_timeout_s)
        if ready is None or ready.strip() != "ready":
            raise RuntimeError("did not start")
        seconds, value = [], None
        for _ in range(repeats + 1):  # the warm-up, then the timed calls
            line = lines.get(timeout=timeout_s + 1.0)
            if line is None:
                raise RuntimeError("died")
            record = json.loads(line)
            if float(record["seconds"]) > timeout_s:
                return None
            if record["warm_up"]:
                continue
            seconds.append(float(record["seconds"]))
            value = float(record["value"])
        return {"seconds": seconds, "value": value}
    except (queue.Empty, RuntimeError, ValueError, KeyError):
        return None
    finally:
        if child.poll() is None:
            child.kill()
        child.wait()
        for thread in threads:
            thread.join(timeout=5.0)
        if child.returncode not in (0, -9) and errors:
            tail = "".join(errors).strip().splitlines()[-1:]
            warnings.warn(f"torch-struct {task} (T={num_frames}, S={num_states}, D={max_duration}) failed: "
                          f"{tail[0] if tail else child.returncode}", RuntimeWarning, stacklevel=3)


def time_torch_struct(
    num_frames: int, num_states: int, max_duration: int, seed: int = 0, timeout_s: float = 60.0,
    *, repeats: int = 3, memory_limit_bytes: int | None = None, startup_timeout_s: float = 120.0,
) -> dict[str, Any] | None:
    """Time torch-struct's log-partition and argmax on :func:`peer_problem`, warm: each task in a
    fresh process, one untimed warm-up call, then ``repeats`` timed calls.

    Returns ``{"T", "S", "D", "log_partition_s", "log_partition_median_s", "argmax_s",
    "argmax_median_s", "log_partition", "argmax_score"}`` (wall seconds: the best and the median
    call; ``partition`` under ``torch.no_grad()``, ``argmax`` with the backward pass it needs;
    building the potentials is not timed; the values are torch-struct's log Z and the summed
    potentials of its argmax path, for checking), or None when any call did not finish within
    ``timeout_s`` or failed (a RuntimeWarning then gives the child's last error line).
    torch-struct's chart is O(T (K C)^2) and its scan materialises O(T (K C)^3) values at once,
    so memory can run out before time does: each child's address space is capped at
    ``memory_limit_bytes`` (default: half the memory available when called; 0: no cap), where
    it fails cleanly with a RuntimeWarning instead of swapping or OOM-killing other processes.
    """
    result: dict[str, Any] = {"T": num_frames, "S": num_states, "D": max_duration}
    for task, value_name in (("log_partition", "log_partition"), ("argmax", "argmax_score")):
        measured = _measure_in_child(task, num_frames, num_states, max_duration, seed, repeats, timeout_s,
                                     memory_limit_bytes, startup_timeout_s)
        if measured is None:
            return None
        runs = sorted(measured["seconds"])
        result[f"{task}_s"] = runs[0]
        result[f"{task}_median_s"] = float(np.median(runs))
        result[value_name] = measured["value"]
    return result


def _child(argv: Sequence[str]) -> None:
    """``python -m benchmarks.peer TASK T S D SEED LIMIT REPEATS``: a warm-up call of TASK, then
    REPEATS timed ones, one JSON line each (see above).

    ``LIMIT`` caps the address space in bytes (0: no cap), set before torch is imported.
    """
    task, num_frames, num_states, max_duration, seed, limit, repeats = argv[0], *map(int, argv[1:7])
    if task not in ("log_partition", "argmax"):
        raise SystemExit(f"unknown task {task!r}")
    if limit > 0:
        try:
            import resource
        except ImportError:  # pragma: no cover - not POSIX: no cap
            pass
        else:
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    import torch

    crf, scores = peer_problem(num_frames, num_states, max_duration, seed)
    potentials = torch_struct_potentials(crf, scores)
    print("ready", flush=True)
    for call in range(repeats + 1):
        distribution = _distribution(potentials)  # a fresh distribution: nothing memoised between calls
        start = time.perf_counter()
        if task == "log_partition":
            with torch.no_grad():
                value = float(distribution.partition[0])
            seconds = time.perf_counter() - start
        else:
            parts = distribution.argmax.detach()
            seconds = time.perf_counter() - start
            value = float(potentials[parts.bool()].sum())  # the path's score (untimed)
        print(json.dumps({"seconds": seconds, "value": value, "warm_up": call == 0}), flush=True)


if __name__ == "__main__":
    _child(sys.argv[1:])
