"""The plain O(T·D·S²) semi-Markov dynamic program: the algorithmic reference for decoding.

This is the textbook recursion of Sarawagi & Cohen ("Semi-Markov conditional random fields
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
sliding windows: O(T·S + T·E) for E allowed transitions.) Nothing here is shared with the
library's code but the :class:`SemiMarkovCRF` fields it reads, so agreement is a real check.
"""

from __future__ import annotations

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


def reference_dp(crf: SemiMarkovCRF, log_scores: Array, semiring: str = "log") -> ReferenceResult:
    """log Z (``semiring="log"``) or Viterbi (``"max"``) of ``crf`` on (T, S) ``log_scores``
    by the plain O(T·D·S²) recursion of the module docstring (D = the longest ``max_duration``,
    at most T). ``-inf`` scores are allowed; with no possible labelling the value is ``-inf``
    and the segments are None."""
    if semiring not in ("log", "max"):
        raise ValueError(f"semiring must be 'log' or 'max', got {semiring!r}")
    scores = _weighted(crf.w_obs, np.asarray(log_scores, dtype=np.float64))
    num_frames, num_states = scores.shape
    longest = int(min(np.max(crf.max_duration), num_frames))
    moves, start, end, durations = model_arrays(crf, longest)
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
    final = alpha[num_frames] + end
    if semiring == "log":
        return ReferenceResult(float(_log_sum_exp(final, axis=(0,))), None)
    last = int(final.argmax())
    value = float(final[last])
    if np.isneginf(value):
        return ReferenceResult(value, None)
    segments, t, state = [], num_frames, last
    while t > 0:
        duration, previous = int(back_duration[t, state]), int(back_state[t, state])
        segments.append(Segment(state, t - duration, t - 1))
        t, state = t - duration, previous
    return ReferenceResult(value, segments[::-1])
