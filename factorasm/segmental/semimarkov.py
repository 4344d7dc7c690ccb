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

Time O(T * D * S + T * E) for E allowed transitions; memory O(T * S) (the two tables, plus
back-pointers for Viterbi) and O(D * S) per step: never a T x D x S array. The backward tables
are the forward ones of the time-reversed problem (transposed transitions, start and end
swapped), which gives exact segment start/end and frame marginals in O(T * S) more.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import SegmentalInputError
from factorasm.segmental.semiring import Array, LogSemiring, MaxSemiring, Semiring
from factorasm.segmental.transitions import Transitions

IntArray = NDArray[np.intp]


class Segment(NamedTuple):
    """A segment of frames ``start..end`` (inclusive) in ``state``."""

    state: int
    start: int
    end: int


class ForwardTables(NamedTuple):
    """The forward recursion's tables (see the module docstring), all (T, S) unless noted.

    ``enter[t, s]``: paths whose segment in ``s`` starts at frame ``t``; ``end[t, s]``: paths
    whose segment in ``s`` ends at frame ``t``; ``total``: log Z (or the Viterbi score);
    ``best_duration`` / ``best_previous``: max-semiring back-pointers (else ``None``).
    """

    enter: Array
    end: Array
    total: float
    best_duration: IntArray | None
    best_previous: IntArray | None


class Marginals(NamedTuple):
    """Posterior marginals under the CRF.

    ``frames[t, s]``: P(frame t is in state s), rows sum to 1; ``starts[t, s]`` /
    ``ends[t, s]``: P(a segment of state s starts / ends at frame t); ``log_partition``: log Z.
    """

    frames: Array
    starts: Array
    ends: Array
    log_partition: float


@dataclass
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
    w_obs, w_seq, w_dur : float
        Weights of the observation scores, of the sequence terms (transitions and priors), and of
        the duration term (the paper's W_obs and W_seq; ``w_dur`` extends it).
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
            self.transitions = Transitions.dense(self.transitions)
        num_states = self.transitions.num_states
        self.start = _vector(self.start, num_states, "start")
        self.end = _vector(self.end, num_states, "end")
        bounds = np.broadcast_to(np.asarray(self.max_duration), (num_states,))
        if not np.issubdtype(bounds.dtype, np.integer) or (bounds < 1).any():
            raise SegmentalInputError(
                f"max_duration must be integers >= 1 (frames), got {np.asarray(self.max_duration).tolist()}"
            )
        self.max_duration = bounds.astype(np.intp)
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
            self.duration_log_prob = durations
        for name in ("w_obs", "w_seq", "w_dur"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value < 0:
                raise SegmentalInputError(f"{name} must be finite and >= 0, got {value}")
            setattr(self, name, value)

    @classmethod
    def fit(
        cls, label_sequences: Sequence[ArrayLike], num_states: int,
        max_duration: int | ArrayLike | None = None, **options: object,
    ) -> SemiMarkovCRF:
        """Estimate a CRF from labelled frame sequences; see :func:`fit_crf` for the options."""
        return fit_crf(label_sequences, num_states, max_duration, **options)

    @property
    def num_states(self) -> int:
        """S."""
        return self.transitions.num_states

    # ---------------------------------------------------------------- inference
    def log_partition(self, log_scores: ArrayLike) -> float:
        """log Z for a (T, S) array of per-frame log-scores (``-inf`` if no labelling is possible)."""
        return self.forward(log_scores, LogSemiring).total

    def decode_segments(self, log_scores: ArrayLike) -> list[Segment]:
        """The highest-scoring segmentation (Viterbi), as segments in time order."""
        scores = self._check_scores(log_scores)
        tables = self.forward(scores, MaxSemiring)
        self._check_alive(tables, scores)
        segments = []
        state = int(np.argmax(tables.end[-1] + _weighted(self.w_seq, self.end)))
        t = scores.shape[0] - 1
        while t >= 0:
            duration = int(tables.best_duration[t, state])
            first = t - duration + 1
            segments.append(Segment(state, first, t))
            state = int(tables.best_previous[first, state])
            t = first - 1
        return segments[::-1]

    def decode(self, log_scores: ArrayLike) -> IntArray:
        """(T,) Viterbi frame labels for a (T, S) array of log-scores."""
        segments = self.decode_segments(log_scores)
        return segments_to_labels(segments)

    def score(self, log_scores: ArrayLike, segments: Sequence[Segment]) -> float:
        """The score of one given segmentation (``-inf`` if the model forbids it)."""
        scores = self._check_scores(log_scores)
        total = 0.0
        dense = self.transitions.to_dense()
        for m, (state, first, last) in enumerate(segments):
            duration = last - first + 1
            if duration > self.max_duration[state]:
                return -np.inf
            total += _weighted(self.w_obs, scores[first:last + 1, state].sum())
            if self.duration_log_prob is not None:
                total += _weighted(self.w_dur, self.duration_log_prob[state, duration - 1])
            total += _weighted(self.w_seq, self.start[state] if m == 0 else dense[segments[m - 1].state, state])
        return float(total + _weighted(self.w_seq, self.end)[segments[-1].state])

    def marginals(self, log_scores: ArrayLike) -> Marginals:
        """Exact posterior marginals of frames and of segment starts and ends."""
        scores = self._check_scores(log_scores)
        forward = self.forward(scores, LogSemiring)
        self._check_alive(forward, scores)
        backward = self.reversed().forward(scores[::-1], LogSemiring)
        log_z = forward.total
        # backward.end[T-1-t, s]: paths from a segment of s *starting* at t to the end, and
        # backward.enter[T-1-t, s]: everything after a segment of s that ends at t.
        with np.errstate(invalid="ignore"):
            starts = np.exp(forward.enter + backward.end[::-1] - log_z)
            ends = np.exp(forward.end + backward.enter[::-1] - log_z)
        starts = np.nan_to_num(starts, nan=0.0)
        ends = np.nan_to_num(ends, nan=0.0)
        frames = np.cumsum(starts, axis=0) - np.vstack([np.zeros(self.num_states), np.cumsum(ends, axis=0)[:-1]])
        return Marginals(frames, starts, ends, log_z)

    def reversed(self) -> SemiMarkovCRF:
        """The same model read backwards in time: transposed transitions, start and end swapped."""
        t = self.transitions
        return SemiMarkovCRF(
            Transitions.sparse(t.num_states, t.dst, t.src, t.weight) if t.is_sparse
            else Transitions.dense(t.to_dense().T),
            self.end, self.start, self.max_duration, self.duration_log_prob,
            self.w_obs, self.w_seq, self.w_dur,
        )

    # -------------------------------------------------------- known segments
    def classify_segments(self, log_scores: ArrayLike, boundaries: Sequence[tuple[int, int]]) -> IntArray:
        """Best state per given segment (the paper's blocks experiment: boundaries known).

        ``boundaries`` are consecutive inclusive ``(start, end)`` frame ranges covering
        ``0..T-1``. Viterbi over segments, O(M * E): consecutive segments must differ in state.
        """
        scores = self._check_scores(log_scores)
        first = [b for b, _ in boundaries]
        last = [e for _, e in boundaries]
        if first[0] != 0 or last[-1] != scores.shape[0] - 1 or any(
            b != e + 1 for e, b in zip(last, first[1:])
        ) or any(e < b for b, e in boundaries):
            raise SegmentalInputError(
                f"boundaries must be consecutive (start, end) ranges covering frames 0..{scores.shape[0] - 1}"
            )
        lengths = np.array(last) - np.array(first) + 1
        segment_scores = _weighted(self.w_obs, np.add.reduceat(scores, np.array(first), axis=0))
        segment_scores[lengths[:, None] > self.max_duration[None, :]] = -np.inf
        if self.duration_log_prob is not None:
            allowed = lengths <= self.duration_log_prob.shape[1]
            durations = np.full(segment_scores.shape, -np.inf)
            durations[allowed] = self.duration_log_prob[:, lengths[allowed] - 1].T
            segment_scores = segment_scores + _weighted(self.w_dur, durations)
        transitions = self.transitions.scaled(self.w_seq)
        value = _weighted(self.w_seq, self.start) + segment_scores[0]
        previous = np.full(segment_scores.shape, -1, dtype=np.intp)
        for m in range(1, len(boundaries)):
            value, previous[m] = transitions.step(MaxSemiring, value)
            value = value + segment_scores[m]
        value = value + _weighted(self.w_seq, self.end)
        if not np.isfinite(value).any():
            raise SegmentalInputError("no state sequence is possible for these segments")
        states = np.empty(len(boundaries), dtype=np.intp)
        states[-1] = int(np.argmax(value))
        for m in range(len(boundaries) - 1, 0, -1):
            states[m - 1] = previous[m, states[m]]
        return states

    # ------------------------------------------------------------ the recursion
    def forward(self, log_scores: ArrayLike, semiring: Semiring) -> ForwardTables:
        """Run the forward recursion in ``semiring`` (see the module docstring).

        With no duration distribution, the window reduction over the last ``D_s`` segment
        openings uses the van Herk / Gil-Werman block decomposition (van Herk, Pattern Recognit.
        Lett. 1992): a window of length D is the suffix of one block of D frames plus the prefix
        of the next, so each step costs O(S), not O(D * S). It needs only associativity, so it
        serves the log semiring as well as the max one.
        """
        scores = self._check_scores(log_scores)
        num_frames, num_states = scores.shape
        longest = int(self.max_duration.max())
        # Frames scored -inf are kept out of the cumulative sums (-inf - -inf is NaN); instead a
        # segment may not reach back past them: their openings are cut off once passed.
        impossible = np.isneginf(scores)
        cumulative = np.vstack([np.zeros(num_states), np.cumsum(np.where(impossible, 0.0, self.w_obs * scores), axis=0)])
        transitions = self.transitions.scaled(self.w_seq)
        enter = np.full((num_frames, num_states), -np.inf)
        end = np.full((num_frames, num_states), -np.inf)
        keep = semiring.records_backpointers
        best_duration = np.zeros((num_frames, num_states), dtype=np.intp) if keep else None
        best_previous = np.full((num_frames, num_states), -1, dtype=np.intp) if keep else None
        enter[0] = _weighted(self.w_seq, self.start)
        # opened[i, s] = enter[i, s] - C[i, s]: a segment opened at i, minus the sums before it.
        opened = enter - cumulative[:-1]
        window = (
            _BlockedWindows(semiring, self.max_duration, num_states)
            if self.duration_log_prob is None and len(np.unique(self.max_duration)) <= _MAX_BLOCK_GROUPS
            else _DirectWindows(semiring, self.max_duration, self._duration_table(longest))
        )
        for t in range(num_frames):
            if impossible[t].any():
                cut = np.flatnonzero(impossible[t])
                opened[max(0, t - longest + 1):t + 1, cut] = -np.inf
                window.cut(t, cut)
            value, opening = window.reduce(t, opened)
            end[t] = value + cumulative[t + 1]
            if keep:
                best_duration[t] = t - opening + 1
            if t + 1 < num_frames:
                enter[t + 1], previous = transitions.step(semiring, end[t])
                opened[t + 1] = enter[t + 1] - cumulative[t + 1]
                if keep:
                    best_previous[t + 1] = previous
        total = float(semiring.sum(end[-1] + _weighted(self.w_seq, self.end), axis=0))
        return ForwardTables(enter, end, total, best_duration, best_previous)

    def _duration_table(self, longest: int) -> Array:
        """(D, S): ``w_dur * log p(d | s)`` in row ``d - 1``, ``-inf`` beyond ``D_s``."""
        duration = np.zeros((longest, self.num_states))
        if self.duration_log_prob is not None:
            duration = _weighted(self.w_dur, self.duration_log_prob[:, :longest].T)
        duration[np.arange(longest)[:, None] >= self.max_duration[None, :]] = -np.inf
        return duration

    # ----------------------------------------------------------------- checking
    def _check_scores(self, log_scores: ArrayLike) -> Array:
        scores = np.asarray(log_scores, dtype=np.float64)
        if scores.ndim != 2 or scores.shape[1] != self.num_states or scores.shape[0] == 0:
            raise SegmentalInputError(
                f"log_scores must be a (T, S={self.num_states}) array with T >= 1, got shape {scores.shape}"
            )
        if np.isnan(scores).any():
            t, s = np.argwhere(np.isnan(scores))[0]
            raise SegmentalInputError(f"log_scores[{t}, {s}] is NaN")
        if np.isposinf(scores).any():
            t, s = np.argwhere(np.isposinf(scores))[0]
            raise SegmentalInputError(f"log_scores[{t}, {s}] is +inf")
        return scores

    def _check_alive(self, tables: ForwardTables, scores: Array) -> None:
        """Raise when no labelling has finite score, naming the first frame where all paths die."""
        if np.isfinite(tables.total):
            return
        dead = np.flatnonzero(~np.isfinite(tables.end).any(axis=1))
        if dead.size:
            raise SegmentalInputError(
                f"every labelling is impossible: no segment can end at frame {dead[0]} (all paths "
                f"die there; check the scores, transitions, start prior and max_duration)"
            )
        raise SegmentalInputError(
            f"every labelling is impossible: the end prior rules out every state that can end at "
            f"the last frame {scores.shape[0] - 1}"
        )


_MAX_BLOCK_GROUPS = 8
"""Above this many distinct duration bounds, the direct O(D * S) window is used instead."""


class _DirectWindows:
    """Window reduction ``(+)_{i = t-D_s+1..t} opened[i, s] (x) dur[t - i, s]``, O(D * S) a step."""

    def __init__(self, semiring: Semiring, bounds: IntArray, duration: Array) -> None:
        self.semiring, self.duration = semiring, duration
        self.longest = duration.shape[0]

    def cut(self, t: int, states: IntArray) -> None:
        """Nothing to do: the caller cut ``opened`` itself."""

    def reduce(self, t: int, opened: Array) -> tuple[Array, IntArray | None]:
        first = max(0, t - self.longest + 1)
        window = opened[t::-1][: t - first + 1] + self.duration[: t - first + 1]
        value, arg = self.semiring.argsum(window, axis=0)
        return value, (None if arg is None else t - arg)


class _BlockedWindows:
    """The same reduction with uniform durations, in O(S) a step (van Herk / Gil-Werman).

    States are grouped by their bound ``D``; for a group, frames are cut into blocks of ``D``.
    The window ``[t-D+1, t]`` is the suffix of the previous block from ``t-D+1`` (tabulated
    once per block, when that block is complete) and the prefix of the current block up to
    ``t`` (kept as a running reduction).
    """

    def __init__(self, semiring: Semiring, bounds: IntArray, num_states: int) -> None:
        self.semiring = semiring
        self.groups = [(int(d), np.flatnonzero(bounds == d)) for d in np.unique(bounds)]
        self.prefix = np.full(num_states, -np.inf)
        self.prefix_at = np.zeros(num_states, dtype=np.intp)
        self.suffix: dict[int, tuple[Array, IntArray]] = {}

    def cut(self, t: int, states: IntArray) -> None:
        """Openings at or before ``t`` are no longer usable for ``states``."""
        self.prefix[states] = -np.inf
        for values, _ in self.suffix.values():
            values[:, states] = -np.inf

    def reduce(self, t: int, opened: Array) -> tuple[Array, IntArray | None]:
        value = np.empty(opened.shape[1])
        opening = np.empty(opened.shape[1], dtype=np.intp)
        for bound, states in self.groups:
            offset = t % bound
            if offset == 0:
                self._tabulate_previous_block(t, bound, states, opened)
                self.prefix[states] = opened[t, states]
                self.prefix_at[states] = t
            else:
                self._extend_prefix(t, states, opened)
            head, head_at = self.prefix[states], self.prefix_at[states]
            if offset == bound - 1 or t < bound:
                value[states], opening[states] = head, head_at
                continue
            tail, tail_at = self.suffix[bound]
            row = offset + 1  # window start t-D+1 is row offset+1 of the previous block
            both = np.stack([tail[row, states], head])
            combined, which = self.semiring.argsum(both, axis=0)
            value[states] = combined
            if which is not None:
                opening[states] = np.where(which == 0, tail_at[row, states], head_at)
        return value, (opening if self.semiring.records_backpointers else None)

    def _extend_prefix(self, t: int, states: IntArray, opened: Array) -> None:
        both = np.stack([self.prefix[states], opened[t, states]])
        combined, which = self.semiring.argsum(both, axis=0)
        self.prefix[states] = combined
        if which is not None:
            self.prefix_at[states] = np.where(which == 0, self.prefix_at[states], t)

    def _tabulate_previous_block(self, t: int, bound: int, states: IntArray, opened: Array) -> None:
        """Suffix reductions of the block ``[t - D, t - 1]`` (rows 0..D-1), per state."""
        if t == 0:
            return
        block = opened[t - bound:t]
        # Full-width tables (only this group's columns are filled), indexed by global state.
        values = np.full(block.shape, -np.inf)
        where = np.zeros(block.shape, dtype=np.intp)
        values[-1, states], where[-1, states] = block[-1, states], t - 1
        for row in range(bound - 2, -1, -1):
            combined, which = self.semiring.argsum(np.stack([block[row, states], values[row + 1, states]]), axis=0)
            values[row, states] = combined
            if which is not None:
                where[row, states] = np.where(which == 0, t - bound + row, where[row + 1, states])
        self.suffix[bound] = (values, where)


def _weighted(weight: float, values: ArrayLike) -> Array:
    """``weight * values`` with ``-inf`` kept ``-inf`` (also for weight 0, where 0 * -inf is NaN)."""
    values = np.asarray(values, dtype=np.float64)
    return np.where(np.isneginf(values), -np.inf, weight * values)


def _vector(values: ArrayLike, size: int, name: str) -> Array:
    vector = np.asarray(values, dtype=np.float64)
    if vector.shape != (size,):
        raise SegmentalInputError(f"{name} must have shape ({size},), got {vector.shape}")
    if np.isnan(vector).any() or np.isposinf(vector).any():
        raise SegmentalInputError(f"{name} contains NaN or +inf")
    return vector


def segments_to_labels(segments: Sequence[Segment]) -> IntArray:
    """(T,) frame labels of contiguous segments covering 0..T-1."""
    labels = np.empty(segments[-1].end + 1, dtype=np.intp)
    for state, first, last in segments:
        labels[first:last + 1] = state
    return labels


def labels_to_segments(labels: ArrayLike) -> list[Segment]:
    """Maximal runs of a (T,) integer label array."""
    array = np.asarray(labels)
    if array.ndim != 1 or array.size == 0:
        raise SegmentalInputError(f"labels must be a non-empty 1-D array, got shape {array.shape}")
    cuts = np.flatnonzero(np.diff(array)) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts - 1, [array.size - 1]])
    return [Segment(int(array[a]), int(a), int(b)) for a, b in zip(starts, ends)]


def fit_crf(
    label_sequences: Sequence[ArrayLike],
    num_states: int,
    max_duration: int | ArrayLike | None = None,
    transition_smoothing: float = 0.0,
    duration_smoothing: float | None = 1.0,
    allowed: NDArray[np.bool_] | None = None,
    **weights: float,
) -> SemiMarkovCRF:
    """Estimate transitions, start/end priors and durations from labelled frame sequences.

    Counts are taken over *segments* (maximal runs), never frames, so there are no self-loops
    (the authors' code counted frames, which mixes durations into the transitions). Smoothing
    is additive (Lidstone): ``p(s | s') = (n(s', s) + a) / (n(s') + a * K(s'))`` over the
    ``K(s')`` successors that ``allowed`` permits (default: every other state); the priors use the
    same ``a`` over all states. ``a = 0`` (default) gives the closed model of the paper: unseen
    moves are impossible (-inf). Durations: ``max_duration`` default is each state's longest
    observed segment (the overall longest for states never seen); ``duration_smoothing = b``
    gives a histogram ``p(d | s) = (n_s(d) + b) / (n_s + b * D_s)`` for ``d = 1..D_s``, and
    ``None`` a uniform duration term (0). ``weights`` are passed on (``w_obs``, ``w_seq``, ``w_dur``).
    """
    if transition_smoothing < 0 or (duration_smoothing is not None and duration_smoothing < 0):
        raise SegmentalInputError("smoothing constants must be >= 0")
    counts = np.zeros((num_states, num_states))
    starts = np.zeros(num_states)
    ends = np.zeros(num_states)
    observed: list[list[int]] = [[] for _ in range(num_states)]
    for index, labels in enumerate(label_sequences):
        array = np.asarray(labels)
        if array.size and (array.min() < 0 or array.max() >= num_states):
            raise SegmentalInputError(f"label sequence {index} has labels outside 0..{num_states - 1}")
        segments = labels_to_segments(array)
        starts[segments[0].state] += 1
        ends[segments[-1].state] += 1
        for previous, current in zip(segments, segments[1:]):
            counts[previous.state, current.state] += 1
        for state, first, last in segments:
            observed[state].append(last - first + 1)
    if not starts.sum():
        raise SegmentalInputError("fit needs at least one label sequence")
    permitted = ~np.eye(num_states, dtype=bool) if allowed is None else np.asarray(allowed, bool) & ~np.eye(num_states, dtype=bool)
    if (counts[~permitted] > 0).any():
        a, b = np.argwhere((counts > 0) & ~permitted)[0]
        raise SegmentalInputError(f"the labels move {a} -> {b}, which `allowed` forbids")
    smoothed = np.where(permitted, counts + transition_smoothing, 0.0)
    totals = smoothed.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        transitions = np.where(smoothed > 0, np.log(smoothed) - np.log(totals), -np.inf)
        start = np.log(starts + transition_smoothing) - np.log(starts.sum() + transition_smoothing * num_states)
        end = np.log(ends + transition_smoothing) - np.log(ends.sum() + transition_smoothing * num_states)
    longest_seen = max(max(d) for d in observed if d)
    if max_duration is None:
        bounds = np.array([max(d) if d else longest_seen for d in observed], dtype=np.intp)
    else:
        bounds = np.broadcast_to(np.asarray(max_duration, dtype=np.intp), (num_states,)).copy()
    durations = None
    if duration_smoothing is not None:
        longest = int(bounds.max())
        durations = np.full((num_states, longest), -np.inf)
        for state, lengths in enumerate(observed):
            histogram = np.bincount(np.minimum(lengths, bounds[state]), minlength=longest + 1)[1:bounds[state] + 1]
            histogram = histogram + duration_smoothing
            with np.errstate(divide="ignore"):
                durations[state, :bounds[state]] = np.log(histogram) - np.log(histogram.sum())
    return SemiMarkovCRF(Transitions.dense(transitions), start, end, bounds, durations, **weights)
