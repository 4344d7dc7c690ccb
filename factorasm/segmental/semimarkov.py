"""A semi-Markov (segmental) CRF over assembly states: the paper's Eqs. 3-4.

A labelling of frames ``0..T-1`` is a sequence of segments ``(s_m, b_m, e_m)`` (inclusive
ends, consecutive segments in different states). Its score is

    sum_m [ w_obs * sum_{t=b_m}^{e_m} x[t, s_m] + w_dur * log p(d_m | s_m) ]
    + w_seq * [ log pi_start(s_1) + sum_m log A(s_m, s_{m+1}) + log pi_end(s_M) ]

with ``d_m = e_m - b_m + 1 <= D_{s_m}`` (Sarawagi & Cohen, NIPS 2004). One forward recursion,
written once and run in the log semiring (log-partition) or the max semiring (Viterbi):

    C[t, s]      = w_obs * sum_{t' < t} x[t', s]                         (T+1, S)
    end[t, s]    = (+)_{d=1..D_s} enter[t-d+1, s] (x) C[t+1, s] - C[t-d+1, s] (x) dur[s, d]
    enter[t, s]  = (+)_{s'} end[t-1, s'] (x) w_seq A[s', s]     (enter[0] = w_seq pi_start)
    log Z        = (+)_s end[T-1, s] (x) w_seq pi_end[s]

Time O(T * S + T * E) with uniform durations (van Herk windows), O(T * D * S + T * E) with a
duration table (compiled windows, in scaled exponential space for the log semiring; see
:mod:`~factorasm.segmental.windows`), for E allowed transitions, whose product each semiring
supplies (:mod:`~factorasm.segmental.semiring`); memory O(T * S): the tables above, never a
T x D x S array and no back-pointer tables (the Viterbi path is recovered by recomputing the
arg-max of the cells on the path, O(M * (D + S)) for M segments). A batch of B sequences of
different lengths runs through the same loop, one (B, S) row a step. The backward tables are
the forward ones of the time-reversed problem (transposed transitions, start and end swapped).

This module is the bottom of the segmental layer's model code: the recursion and its result
types. The exact posteriors built on it are in :mod:`factorasm.segmental.posterior`
(:class:`~factorasm.segmental.posterior.Posterior`, :func:`~factorasm.segmental.posterior.marginals`),
estimation from labels in :mod:`factorasm.segmental.fitting` (``fit_crf``) and weight learning
in :mod:`factorasm.segmental.learning`; they import this module, never the reverse.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import SegmentalInputError
from factorasm.segmental.segments import Segment, segments_to_labels
from factorasm.segmental.semiring import Array, LogSemiring, MaxSemiring, Semiring
from factorasm.segmental.transitions import Transitions
from factorasm.segmental.windows import MAX_BLOCK_GROUPS, BlockedWindows, table_windows

IntArray = NDArray[np.intp]


class Batch(NamedTuple):
    """Validated scores: ``scores`` (B, T, S) with padding set to 0, ``lengths`` (B,), and
    whether the caller passed a batch (else results are unwrapped to one sequence)."""

    scores: Array
    lengths: IntArray
    batched: bool


class ForwardTables(NamedTuple):
    """The forward recursion's tables (see the module docstring), all (B, T, S) unless noted.

    ``enter[b, t, s]``: paths whose segment in ``s`` starts at frame ``t``; ``end[b, t, s]``:
    paths whose segment in ``s`` ends at ``t``; ``total`` (B,): log Z (or the Viterbi score);
    ``cumulative`` (B, T+1, S): C above; ``impossible``: where scores are ``-inf`` (or None).
    """

    enter: Array
    end: Array
    total: Array
    cumulative: Array
    impossible: NDArray[np.bool_] | None


@dataclass(frozen=True)
class SemiMarkovCRF:
    """Semi-Markov CRF over ``S`` states (see the module docstring for the score).

    Parameters
    ----------
    transitions : Transitions or (S, S) array
        Segment-to-segment log-probabilities, ``-inf`` for impossible moves and on the diagonal.
    start, end : (S,) arrays
        Log-priors of the first and last segment's state.
    max_duration : int or (S,) ints
        Longest segment per state, ``D_s >= 1`` (frames).
    duration_log_prob : (S, D) array or None
        ``log p(d | s)`` for ``d = 1..D`` (column ``d - 1``); ``None`` is uniform (0) up to ``D_s``.
        :mod:`factorasm.segmental.durations` builds histogram and parametric tables.
    w_obs, w_seq, w_dur : float
        Weights of the observation scores, of the sequence terms (transitions and priors), and of
        the duration term (the paper's W_obs and W_seq; ``w_dur`` extends it).

    Every inference method takes one (T, S) array, or a (B, T, S) batch with ``lengths`` (B,)
    (default: all T); batch results are per sequence. Posteriors are
    :class:`~factorasm.segmental.posterior.Posterior` ``(crf, log_scores)`` and
    :func:`~factorasm.segmental.posterior.marginals`; :func:`~factorasm.segmental.fitting.fit_crf`
    estimates a model from labels. The model is frozen (it caches the ``w_seq``-scaled
    transitions): :meth:`with_weights` or ``dataclasses.replace`` makes a changed copy,
    validated like a new one.
    """

    transitions: Transitions
    start: Array
    end: Array
    max_duration: IntArray
    duration_log_prob: Array | None = None
    w_obs: float = 1.0
    w_seq: float = 1.0
    w_dur: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.transitions, Transitions):
            object.__setattr__(self, "transitions", Transitions.dense(self.transitions))
        num_states = self.transitions.num_states
        object.__setattr__(self, "start", _vector(self.start, num_states, "start"))
        object.__setattr__(self, "end", _vector(self.end, num_states, "end"))
        bounds = np.broadcast_to(np.asarray(self.max_duration), (num_states,))
        if not np.issubdtype(bounds.dtype, np.integer) or (bounds < 1).any():
            raise SegmentalInputError(
                f"max_duration must be integers >= 1 (frames), got {np.asarray(self.max_duration).tolist()}"
            )
        object.__setattr__(self, "max_duration", bounds.astype(np.intp))
        if self.duration_log_prob is not None:
            durations = np.asarray(self.duration_log_prob, dtype=np.float64)
            if durations.ndim != 2 or durations.shape[0] != num_states:
                raise SegmentalInputError(
                    f"duration_log_prob must be (S={num_states}, D), got shape {durations.shape}"
                )
            if durations.shape[1] < self.max_duration.max():
                raise SegmentalInputError(
                    f"duration_log_prob has {durations.shape[1]} columns, fewer than the largest "
                    f"max_duration {self.max_duration.max()}"
                )
            if np.isnan(durations).any() or np.isposinf(durations).any():
                raise SegmentalInputError("duration_log_prob contains NaN or +inf")
            object.__setattr__(self, "duration_log_prob", durations)
        for name in ("w_obs", "w_seq", "w_dur"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value < 0:
                raise SegmentalInputError(f"{name} must be finite and >= 0, got {value}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_scaled_transitions", self.transitions.scaled(self.w_seq))

    @property
    def num_states(self) -> int:
        """S."""
        return self.transitions.num_states

    @property
    def weights(self) -> tuple[float, float, float]:
        """``(w_obs, w_seq, w_dur)``."""
        return self.w_obs, self.w_seq, self.w_dur

    def with_weights(self, w_obs: float | None = None, w_seq: float | None = None,
                     w_dur: float | None = None) -> SemiMarkovCRF:
        """A copy with some weights replaced."""
        given = {"w_obs": w_obs, "w_seq": w_seq, "w_dur": w_dur}
        return dataclasses.replace(self, **{k: v for k, v in given.items() if v is not None})

    @property
    def scaled_transitions(self) -> Transitions:
        """``w_seq * log A``."""
        return self._scaled_transitions

    # ---------------------------------------------------------------- inference
    def log_partition(self, log_scores: ArrayLike, lengths: ArrayLike | None = None) -> float | Array:
        """log Z (``-inf`` if no labelling is possible); (B,) for a batch."""
        batch = self.check_scores(log_scores, lengths)
        total = self.forward(batch, LogSemiring).total
        return total if batch.batched else float(total[0])

    def decode_segments(self, log_scores: ArrayLike, lengths: ArrayLike | None = None) -> list[Segment] | list[list[Segment]]:
        """The highest-scoring segmentation (Viterbi), as segments in time order (one list per
        sequence for a batch)."""
        batch = self.check_scores(log_scores, lengths)
        tables = self.forward(batch, MaxSemiring)
        self.check_alive(tables, batch)
        paths = [self._backtrack(tables, item, int(length)) for item, length in enumerate(batch.lengths)]
        return paths if batch.batched else paths[0]

    def decode(self, log_scores: ArrayLike, lengths: ArrayLike | None = None) -> IntArray | list[IntArray]:
        """(T,) Viterbi frame labels for a (T, S) array (a list of (T_b,) arrays for a batch)."""
        paths = self.decode_segments(log_scores, lengths)
        if np.asarray(log_scores).ndim == 3:
            return [segments_to_labels(path) for path in paths]
        return segments_to_labels(paths)

    def score(self, log_scores: ArrayLike, segments: Sequence[Segment]) -> float:
        """The score of one given segmentation of a (T, S) array (``-inf`` if the model forbids it)."""
        scores = self.check_scores(log_scores, None).scores[0]
        if segments[0].start != 0 or segments[-1].end != scores.shape[0] - 1:
            raise SegmentalInputError(f"segments must cover frames 0..{scores.shape[0] - 1}")
        total = 0.0
        dense = self.transitions.to_dense()
        for m, (state, first, last) in enumerate(segments):
            duration = last - first + 1
            if duration > self.max_duration[state]:
                return -np.inf
            total += weighted(self.w_obs, scores[first:last + 1, state].sum())
            if self.duration_log_prob is not None:
                total += weighted(self.w_dur, self.duration_log_prob[state, duration - 1])
            total += weighted(self.w_seq, self.start[state] if m == 0 else dense[segments[m - 1].state, state])
        return float(total + weighted(self.w_seq, self.end)[segments[-1].state])

    def reversed(self) -> SemiMarkovCRF:
        """The same model read backwards in time: transposed transitions, start and end swapped."""
        return SemiMarkovCRF(
            self.transitions.transposed(), self.end, self.start, self.max_duration, self.duration_log_prob,
            self.w_obs, self.w_seq, self.w_dur,
        )

    # -------------------------------------------------------- known segments
    def classify_segments(self, log_scores: ArrayLike, boundaries: Sequence[tuple[int, int]]) -> IntArray:
        """Best state per given segment (the paper's blocks experiment: boundaries known).

        ``boundaries`` are consecutive inclusive ``(start, end)`` frame ranges covering
        ``0..T-1``. Viterbi over segments, O(M * E): consecutive segments must differ in state.
        """
        scores = self.check_scores(log_scores, None).scores[0]
        first = [b for b, _ in boundaries]
        last = [e for _, e in boundaries]
        if not boundaries or first[0] != 0 or last[-1] != scores.shape[0] - 1 or any(
            b != e + 1 for e, b in zip(last, first[1:])
        ) or any(e < b for b, e in boundaries):
            raise SegmentalInputError(
                f"boundaries must be consecutive (start, end) ranges covering frames 0..{scores.shape[0] - 1}"
            )
        lengths = np.array(last) - np.array(first) + 1
        segment_scores = weighted(self.w_obs, np.add.reduceat(scores, np.array(first), axis=0))
        segment_scores[lengths[:, None] > self.max_duration[None, :]] = -np.inf
        if self.duration_log_prob is not None:
            allowed = lengths <= self.duration_log_prob.shape[1]
            durations = np.full(segment_scores.shape, -np.inf)
            durations[allowed] = self.duration_log_prob[:, lengths[allowed] - 1].T
            segment_scores = segment_scores + weighted(self.w_dur, durations)
        values = np.empty_like(segment_scores)
        values[0] = weighted(self.w_seq, self.start) + segment_scores[0]
        for m in range(1, len(boundaries)):
            values[m] = MaxSemiring.matmul(values[m - 1][None], self._scaled_transitions)[0] + segment_scores[m]
        final = values[-1] + weighted(self.w_seq, self.end)
        if not np.isfinite(final).any():
            raise SegmentalInputError("no state sequence is possible for these segments")
        states = np.empty(len(boundaries), dtype=np.intp)
        states[-1] = int(np.argmax(final))
        for m in range(len(boundaries) - 1, 0, -1):
            states[m - 1] = self._scaled_transitions.best_predecessor(values[m - 1], int(states[m]))
        return states

    # ------------------------------------------------------------ the recursion
    def forward(self, batch: Batch, semiring: Semiring) -> ForwardTables:
        """Run the forward recursion in ``semiring`` over a checked batch (module docstring)."""
        scores, lengths = batch.scores, batch.lengths
        size, num_frames, num_states = scores.shape
        longest = int(self.max_duration.max())
        # Frames scored -inf are kept out of the cumulative sums (-inf - -inf is NaN); instead a
        # segment may not reach back past them: their openings are cut off once passed.
        impossible = np.isneginf(scores)
        any_impossible = impossible.any(axis=(0, 2))
        cumulative = np.zeros((size, num_frames + 1, num_states))
        np.cumsum(np.where(impossible, 0.0, self.w_obs * scores), axis=1, out=cumulative[:, 1:])
        enter = np.full(scores.shape, -np.inf)
        end = np.full(scores.shape, -np.inf)
        opened = np.full(scores.shape, -np.inf)
        enter[:, 0] = weighted(self.w_seq, self.start)
        window = (
            BlockedWindows(semiring, opened, self.max_duration)
            if self.duration_log_prob is None and len(np.unique(self.max_duration)) <= MAX_BLOCK_GROUPS
            else table_windows(semiring, opened, self.duration_table(longest), self.max_duration)
        )
        transitions = self._scaled_transitions
        for t in range(num_frames):
            np.subtract(enter[:, t], cumulative[:, t], out=opened[:, t])
            window.push(t)
            if any_impossible[t]:
                mask = impossible[:, t]
                recent = opened[:, max(0, t - longest + 1):t + 1]
                recent[np.broadcast_to(mask[:, None, :], recent.shape)] = -np.inf
                window.cut(mask)
            np.add(window.reduce(t), cumulative[:, t + 1], out=end[:, t])
            if t + 1 < num_frames:
                enter[:, t + 1] = semiring.matmul(end[:, t], transitions)
        last = end[np.arange(size), lengths - 1]
        total = semiring.sum(last + weighted(self.w_seq, self.end)[None], axis=1)
        return ForwardTables(enter, end, total, cumulative, impossible if any_impossible.any() else None)

    def duration_table(self, longest: int) -> Array:
        """(D, S): ``w_dur * log p(d | s)`` in row ``d - 1``, ``-inf`` beyond ``D_s``."""
        duration = np.zeros((longest, self.num_states))
        if self.duration_log_prob is not None:
            duration = weighted(self.w_dur, self.duration_log_prob[:, :longest].T)
        duration[np.arange(longest)[:, None] >= self.max_duration[None, :]] = -np.inf
        return duration

    def segment_values(self, tables: ForwardTables, item: int, state: int, end_frame: int) -> tuple[IntArray, Array]:
        """Every segment of ``state`` ending at ``end_frame`` in sequence ``item``: its first
        frames ``i`` (for durations 1, 2, ...) and ``enter[i] (x) obs(i..end) (x) dur``, ``-inf``
        where the segment would cover an impossible frame."""
        bound = min(int(self.max_duration[state]), end_frame + 1)
        firsts = np.arange(end_frame, end_frame - bound, -1)
        cumulative = tables.cumulative[item, :, state]
        values = tables.enter[item, firsts, state] - cumulative[firsts] + cumulative[end_frame + 1]
        if self.duration_log_prob is not None:
            values = values + weighted(self.w_dur, self.duration_log_prob[state, :bound])
        if tables.impossible is not None:
            blocked = np.flatnonzero(tables.impossible[item, firsts[-1]:end_frame + 1, state])
            if blocked.size:
                values[firsts <= firsts[-1] + blocked[-1]] = -np.inf
        return firsts, values

    def _backtrack(self, tables: ForwardTables, item: int, length: int) -> list[Segment]:
        """Recover the Viterbi path by recomputing the arg-max at each cell on it."""
        state = int(np.argmax(tables.end[item, length - 1] + weighted(self.w_seq, self.end)))
        segments = []
        t = length - 1
        while t >= 0:
            firsts, values = self.segment_values(tables, item, state, t)
            first = int(firsts[np.argmax(values)])
            segments.append(Segment(state, first, t))
            if first:
                state = self._scaled_transitions.best_predecessor(tables.end[item, first - 1], state)
            t = first - 1
        return segments[::-1]

    # ----------------------------------------------------------------- checking
    def check_scores(self, log_scores: ArrayLike, lengths: ArrayLike | None) -> Batch:
        """Validate a (T, S) array or a (B, T, S) batch with optional (B,) ``lengths``."""
        scores = np.asarray(log_scores, dtype=np.float64)
        batched = scores.ndim == 3
        if scores.ndim not in (2, 3) or scores.shape[-1] != self.num_states or 0 in scores.shape or (
            lengths is not None and not batched
        ):
            raise SegmentalInputError(
                f"log_scores must be a (T, S={self.num_states}) array with T >= 1, or a (B, T, S) batch "
                f"(lengths only with a batch), got shape {scores.shape}"
            )
        if not batched:
            scores = scores[None]
        size, num_frames, _ = scores.shape
        if lengths is None:
            counts = np.full(size, num_frames, dtype=np.intp)
        else:
            counts = np.asarray(lengths)
            if counts.shape != (size,) or not np.issubdtype(counts.dtype, np.integer) or (
                (counts < 1) | (counts > num_frames)
            ).any():
                raise SegmentalInputError(
                    f"lengths must be ({size},) integers in 1..{num_frames}, got {counts.tolist()}"
                )
            counts = counts.astype(np.intp)
        padding = np.arange(num_frames)[None, :] >= counts[:, None]
        if padding.any():
            scores = np.where(padding[:, :, None], 0.0, scores)
        for bad, name in ((np.isnan(scores), "NaN"), (np.isposinf(scores), "+inf")):
            if bad.any():
                b, t, s = np.argwhere(bad)[0]
                where = f"[{b}, {t}, {s}]" if batched else f"[{t}, {s}]"
                raise SegmentalInputError(f"log_scores{where} is {name}")
        return Batch(scores, counts, batched)

    def check_alive(self, tables: ForwardTables, batch: Batch) -> None:
        """Raise when no labelling has finite score, naming the first frame where all paths die."""
        for item in np.flatnonzero(~np.isfinite(tables.total)):
            length = int(batch.lengths[item])
            which = f"sequence {item}: " if batch.batched else ""
            dead = np.flatnonzero(~np.isfinite(tables.end[item, :length]).any(axis=1))
            if dead.size:
                raise SegmentalInputError(
                    f"{which}every labelling is impossible: no segment can end at frame {dead[0]} (all "
                    f"paths die there; check the scores, transitions, start prior and max_duration)"
                )
            raise SegmentalInputError(
                f"{which}every labelling is impossible: the end prior rules out every state that can "
                f"end at the last frame {length - 1}"
            )


def weighted(weight: float, values: ArrayLike) -> Array:
    """``weight * values`` with ``-inf`` kept ``-inf`` (also for weight 0, where 0 * -inf is NaN)."""
    values = np.asarray(values, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.where(np.isneginf(values), -np.inf, weight * values)


def _vector(values: ArrayLike, size: int, name: str) -> Array:
    vector = np.asarray(values, dtype=np.float64)
    if vector.shape != (size,):
        raise SegmentalInputError(f"{name} must have shape ({size},), got {vector.shape}")
    if np.isnan(vector).any() or np.isposinf(vector).any():
        raise SegmentalInputError(f"{name} contains NaN or +inf")
    return vector
