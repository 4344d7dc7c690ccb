"""Two plain semi-Markov dynamic programs: the textbook O(T·D·S²) oracle and the standard
O(T·S² + T·D·S) recursion the decode benchmark's ratios are taken against.

:func:`reference_dp` is the textbook recursion of Sarawagi & Cohen ("Semi-Markov conditional random fields
for information extraction", NIPS 2004), written as directly as numpy allows, for the model of
:class:`factorasm.segmental.SemiMarkovCRF` (see ``factorasm/segmental/semimarkov.py``):

    score(segments) = sum_m [ w_obs sum_{t=b_m}^{e_m} x[t, s_m] + w_dur log p(d_m | s_m) ]
                      + w_seq [ log pi_start(s_1) + sum_m log A(s_m, s_{m+1}) + log pi_end(s_M) ]

with ``d_m = e_m - b_m + 1 <= D_{s_m}``. With ``alpha[t, s]`` the (log-semiring) total of all
labellings of frames ``0..t-1`` whose last segment is in ``s`` and ends at frame ``t-1``:

    alpha[t, s] = (+)_{d=1..min(D, t)} seg(t, d, s) (x) dur(d, s) (x) into(t - d, s)
    into(0, s)  = w_seq log pi_start(s)
    into(b, s)  = (+)_{s'} alpha[b, s'] (x) w_seq log A(s', s)          (b > 0)
    log Z       = (+)_s alpha[T, s] (x) w_seq log pi_end(s)

where ``seg(t, d, s) = w_obs sum_{t'=t-d}^{t-1} x[t', s]``. ``(+)`` is log-sum-exp for the
log-partition and max for Viterbi (then ``argmax`` back-pointers give the segmentation).

``into(t - d, s)`` is recomputed for every ``d`` inside the step for ``t``, as in the
textbook form: each step forms the (D, S', S) array ``alpha[t-d, s'] + A[s', s]`` and reduces
it, so the work is O(T·D·S²) and the memory O(T·S + D·S²). (:mod:`factorasm.segmental`
factors the ``s'`` sum out of the ``d`` sum and, for uniform durations, the ``d`` sum into
sliding windows: O(T·S + T·E) for E allowed transitions.) It is kept as an oracle only.

:func:`standard_dp` is the recursion a practitioner writes (Sarawagi & Cohen's own
formulation; Yu, "Hidden semi-Markov models", Artificial Intelligence 2010, Sec. 3): ``into``
is computed once per boundary, with the transition sum over ``s'`` factored out of the
duration sum, and the segment sums come from prefix sums of the scores, vectorised with numpy:

    into[b, s]  = (+)_{s'} alpha[b, s'] (x) w_seq log A(s', s)      O(S²) dense, O(E) over edges
    alpha[t, s] = (+)_{d} (P[t, s] - P[t-d, s]) (x) dur(d, s) (x) into[t-d, s]          O(D·S)

with ``P[t, s] = w_obs sum_{t' < t} x[t', s]`` (``-inf`` scores are counted apart, so a
window holding one is ``-inf`` exactly). Sparse transitions take the edge list, so the
baseline is given the same structure the library exploits; what remains between the two is
the library's sliding windows (uniform durations), compiled duration windows and batched
transition products. Nothing here is shared with the library's code but the
:class:`SemiMarkovCRF` fields it reads, so agreement is a real check.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from factorasm.segmental import Segment, SemiMarkovCRF

Array = NDArray[np.float64]


class ReferenceResult(NamedTuple):
    """``value``: log Z (``semiring="log"``) or the best labelling's score (``"max"``);
    ``segments``: the Viterbi segmentation in time order (``"max"`` only, else None)."""

    value: float
    segments: list[Segment] | None


def _weighted(weight: float, values: Array) -> Array:
    """``weight * values`` keeping ``-inf`` as ``-inf`` (``0 * -inf`` would be NaN)."""
    with np.errstate(invalid="ignore"):
        return np.where(np.isneginf(values), -np.inf, weight * values)


def _log_sum_exp(values: Array, axis: tuple[int, ...]) -> Array:
    """log(sum(exp(values))) over ``axis``, exactly ``-inf`` where every term is ``-inf``."""
    top = values.max(axis=axis, keepdims=True)
    safe = np.where(np.isneginf(top), 0.0, top)
    with np.errstate(divide="ignore"):  # log 0 where every term is -inf, replaced below
        total = np.log(np.exp(values - safe).sum(axis=axis, keepdims=True)) + safe
    return np.squeeze(np.where(np.isneginf(top), -np.inf, total), axis=axis)


def model_arrays(crf: SemiMarkovCRF, longest: int) -> tuple[Array, Array, Array, Array]:
    """The CRF's terms as plain arrays for segments of at most ``longest`` frames:
    ``moves`` (S', S) ``w_seq log A``, ``start`` and ``end`` (S,) ``w_seq log pi``, and
    ``durations`` (longest + 1, S) with row ``d`` = ``w_dur log p(d | s)`` (0 when uniform),
    ``-inf`` for ``d > D_s`` and in row 0."""
    num_states = crf.num_states
    moves = _weighted(crf.w_seq, np.asarray(crf.transitions.to_dense(), dtype=np.float64))
    start = _weighted(crf.w_seq, np.asarray(crf.start, dtype=np.float64))
    end = _weighted(crf.w_seq, np.asarray(crf.end, dtype=np.float64))
    durations = np.zeros((longest + 1, num_states))
    if crf.duration_log_prob is not None:
        table = np.asarray(crf.duration_log_prob, dtype=np.float64)
        columns = min(longest, table.shape[1])
        durations[1:columns + 1] = _weighted(crf.w_dur, table[:, :columns].T)
    durations[np.arange(longest + 1)[:, None] > np.asarray(crf.max_duration)[None, :]] = -np.inf
    durations[0] = -np.inf
    return moves, start, end, durations


def _problem(crf: SemiMarkovCRF, log_scores: Array, semiring: str) -> tuple[Array, int, tuple[Array, Array, Array, Array]]:
    """The weighted (T, S) scores, the longest segment D (at most T) and :func:`model_arrays`;
    a ``ValueError`` for a semiring other than ``"log"`` and ``"max"``."""
    if semiring not in ("log", "max"):
        raise ValueError(f"semiring must be 'log' or 'max', got {semiring!r}")
    scores = _weighted(crf.w_obs, np.asarray(log_scores, dtype=np.float64))
    longest = int(min(np.max(crf.max_duration), scores.shape[0]))
    return scores, longest, model_arrays(crf, longest)


def reference_dp(crf: SemiMarkovCRF, log_scores: Array, semiring: str = "log") -> ReferenceResult:
    """log Z (``semiring="log"``) or Viterbi (``"max"``) of ``crf`` on (T, S) ``log_scores``
    by the plain O(T·D·S²) recursion of the module docstring (D = the longest ``max_duration``,
    at most T). ``-inf`` scores are allowed; with no possible labelling the value is ``-inf``
    and the segments are None."""
    scores, longest, (moves, start, end, durations) = _problem(crf, log_scores, semiring)
    num_frames, num_states = scores.shape
    alpha = np.full((num_frames + 1, num_states), -np.inf)  # alpha[0] unused: no segment ends before frame 0
    back_duration = np.zeros((num_frames + 1, num_states), dtype=np.intp)
    back_state = np.full((num_frames + 1, num_states), -1, dtype=np.intp)
    for t in range(1, num_frames + 1):
        reach = min(longest, t)
        d = np.arange(1, reach + 1)  # (D_t,)
        # seg[d-1, s]: the last d frames t-d..t-1 in state s (cumulative sum backwards in time).
        seg = np.cumsum(scores[t - reach:t][::-1], axis=0)
        # into[d-1, s', s]: entering s at frame t-d from a segment of s' ending at t-d-1.
        into = alpha[t - d][:, :, None] + moves[None]  # (D_t, S', S)
        if t - reach == 0:  # d = t: the first segment, entered from the start prior, which
            into[reach - 1] = -np.inf  # sits in the row s' = 0 (alpha[0] is all -inf)
            into[reach - 1, 0] = start
        total = into + (seg + durations[1:reach + 1])[:, None, :]
        if semiring == "log":
            alpha[t] = _log_sum_exp(total, axis=(0, 1))
        else:
            flat = total.reshape(reach * num_states, num_states)
            best = flat.argmax(axis=0)
            alpha[t] = flat[best, np.arange(num_states)]
            back_duration[t], back_state[t] = best // num_states + 1, best % num_states
    return _result(alpha[num_frames] + end, semiring, num_frames,
                   lambda t, state: (int(back_duration[t, state]), int(back_state[t, state])))


def _result(final: Array, semiring: str, num_frames: int, step: Callable[[int, int], tuple[int, int]]) -> ReferenceResult:
    """The :class:`ReferenceResult` of the (S,) totals ``final`` (``alpha[T] + end``): log Z, or
    the best value and its segmentation, traced back by ``step(t, s)`` = (duration, previous
    state) of the best segment of ``s`` ending at frame ``t - 1``."""
    if semiring == "log":
        return ReferenceResult(float(_log_sum_exp(final, axis=(0,))), None)
    last = int(final.argmax())
    value = float(final[last])
    if np.isneginf(value):
        return ReferenceResult(value, None)
    segments, t, state = [], num_frames, last
    while t > 0:
        duration, previous = step(t, state)
        segments.append(Segment(state, t - duration, t - 1))
        t, state = t - duration, previous
    return ReferenceResult(value, segments[::-1])


def standard_dp(crf: SemiMarkovCRF, log_scores: Array, semiring: str = "log") -> ReferenceResult:
    """log Z (``"log"``) or Viterbi (``"max"``) of ``crf`` on (T, S) ``log_scores`` by the
    standard O(T·S² + T·D·S) recursion of the module docstring (O(T·E + T·D·S) with sparse
    transitions); the same answers as :func:`reference_dp`."""
    scores, longest, (_, start, end, durations) = _problem(crf, log_scores, semiring)
    num_frames, num_states = scores.shape
    impossible = np.isneginf(scores)
    any_impossible = bool(impossible.any())
    prefix = np.zeros((num_frames + 1, num_states))
    prefix[1:] = np.cumsum(np.where(impossible, 0.0, scores), axis=0)
    blocked = np.zeros((num_frames + 1, num_states), dtype=np.intp)
    blocked[1:] = np.cumsum(impossible, axis=0)
    enter = _Entering(crf)
    alpha = np.full((num_frames + 1, num_states), -np.inf)
    into = np.full((num_frames + 1, num_states), -np.inf)
    into[0] = start
    back_duration = np.zeros((num_frames + 1, num_states), dtype=np.intp)
    back_state = np.full((num_frames + 1, num_states), -1, dtype=np.intp)
    for t in range(1, num_frames + 1):
        reach = min(longest, t)
        window = slice(t - 1, t - reach - 1 if t > reach else None, -1)  # segment starts t-1 down to t-reach
        seg = prefix[t] - prefix[window]  # (D_t, S) row d-1: frames t-d..t-1
        if any_impossible:
            seg[blocked[t] > blocked[window]] = -np.inf
        total = seg + durations[1:reach + 1] + into[window]  # (D_t, S)
        if semiring == "log":
            alpha[t] = _log_sum_exp(total, axis=(0,))
        else:
            best = total.argmax(axis=0)
            alpha[t] = total[best, np.arange(num_states)]
            back_duration[t] = best + 1
        if t < num_frames:
            into[t], back_state[t] = enter(alpha[t], semiring)
    return _result(alpha[num_frames] + end, semiring, num_frames,
                   lambda t, state: (int(back_duration[t, state]), int(back_state[t - back_duration[t, state], state])))


class _Entering:
    """``into[b] = (+)_{s'} alpha[b, s'] (x) w_seq log A(s', s)`` for one (S,) ``alpha``, with
    the arg-max predecessor in the max semiring: over the (S', S) matrix for dense transitions,
    over the edge list (sorted by destination) for sparse ones."""

    def __init__(self, crf: SemiMarkovCRF) -> None:
        transitions = crf.transitions
        self.num_states = crf.num_states
        self.sparse = transitions.is_sparse
        self.moves = _weighted(crf.w_seq, np.asarray(transitions.to_dense(), dtype=np.float64))
        order = np.argsort(transitions.dst, kind="stable")
        self.src, self.dst = transitions.src[order], transitions.dst[order]
        self.weight = _weighted(crf.w_seq, np.asarray(transitions.weight, dtype=np.float64)[order])
        self.targets, self.firsts = np.unique(self.dst, return_index=True)

    def __call__(self, alpha: Array, semiring: str) -> tuple[Array, NDArray[np.intp]]:
        """((S,) into, (S,) best predecessor, -1 where none or not ``"max"``)."""
        into = np.full(self.num_states, -np.inf)
        best = np.full(self.num_states, -1, dtype=np.intp)
        if not self.sparse:
            total = alpha[:, None] + self.moves  # (S', S)
            if semiring == "log":
                return _log_sum_exp(total, axis=(0,)), best
            best = total.argmax(axis=0)
            return total[best, np.arange(self.num_states)], best
        if not self.src.size:
            return into, best
        values = alpha[self.src] + self.weight  # (E,)
        peak = np.maximum.reduceat(values, self.firsts)
        if semiring == "log":
            safe = np.where(np.isneginf(peak), 0.0, peak)
            sums = np.add.reduceat(np.exp(values - np.repeat(safe, np.diff(np.append(self.firsts, values.size)))),
                                   self.firsts)
            with np.errstate(divide="ignore"):
                into[self.targets] = np.where(np.isneginf(peak), -np.inf, np.log(sums) + safe)
            return into, best
        into[self.targets] = peak
        winner = values == np.repeat(peak, np.diff(np.append(self.firsts, values.size)))
        first = np.minimum.reduceat(np.where(winner, np.arange(values.size), values.size), self.firsts)
        best[self.targets] = np.where(np.isneginf(peak), -1, self.src[np.minimum(first, values.size - 1)])
        return into, best
