"""Exact posteriors of the semi-Markov CRF: frames, segment starts and ends, whole segments,
expected transition counts and the expected value of each weighted term.

With ``alpha`` the forward tables and the backward quantities read off the forward tables of
the time-reversed model (see ``SemiMarkovCRF.reversed``),

    after[t, s]      = paths after a segment of s that ends at t   (its transition out, the rest)
    from_start[t, s] = paths from a segment of s that starts at t to the end

    P(segment of s starts at t)        = exp(enter[t, s] + from_start[t, s] - log Z)
    P(segment of s ends at t)          = exp(end[t, s] + after[t, s] - log Z)
    P(segment (s, i..e))               = exp(enter[i, s] + obs(i..e) + dur(e-i+1) + after[e, s] - log Z)
    P(s' ends at t, s starts at t + 1) = exp(end[t, s'] + w_seq A[s', s] + from_start[t+1, s] - log Z)
    P(frame t in s)                    = sum_{t' <= t} P(start at t') - sum_{t' < t} P(end at t')

These are the gradients of log Z: ``d log Z / d x[t, s] = w_obs P(frame t in s)`` and
``d log Z / d w`` is the posterior expectation of the term that ``w`` weighs
(:meth:`Posterior.expected_terms`), which is what ``factorasm.segmental.learning`` backpropagates.

Entry points: ``Posterior(crf, log_scores, lengths)`` for everything above and
``marginals(crf, log_scores, lengths)`` for the frame marginals alone. This module builds on
:mod:`factorasm.segmental.semimarkov` (the recursion), which never imports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from factorasm.errors import SegmentalInputError
from factorasm.segmental.segments import Segment
from factorasm.segmental.semimarkov import Batch, SemiMarkovCRF, weighted
from factorasm.segmental.semiring import Array, LogSemiring

_CHUNK_ELEMENTS = 1 << 22
"""Largest temporary of the chunked pair sums (about 32 MB of float64)."""


class Marginals(NamedTuple):
    """Posterior marginals under the CRF, (T, S) for one sequence, (B, T, S) for a batch
    (zero past each length).

    ``frames[t, s]``: P(frame t is in state s), rows sum to 1; ``starts[t, s]`` /
    ``ends[t, s]``: P(a segment of state s starts / ends at frame t); ``log_partition``: log Z.
    """

    frames: Array
    starts: Array
    ends: Array
    log_partition: float | Array


class Posterior:
    """Forward and backward tables of ``crf`` on one (T, S) array or a (B, T, S) batch with
    ``lengths`` (B,), and every exact posterior quantity they give.

    Raises :class:`SegmentalInputError` when a sequence has no possible labelling. Arrays are
    (B, T, S) (B = 1 for one sequence), zero past each sequence's length.
    """

    def __init__(self, crf: SemiMarkovCRF, log_scores: ArrayLike, lengths: ArrayLike | None = None) -> None:
        batch = crf.check_scores(log_scores, lengths)
        self.crf, self.batch = crf, batch
        self.tables = crf.forward(batch, LogSemiring)
        crf.check_alive(self.tables, batch)
        num_frames = batch.scores.shape[1]
        frames = np.arange(num_frames)[None, :]
        self.valid = frames < batch.lengths[:, None]  # (B, T)
        mirror = np.where(self.valid, batch.lengths[:, None] - 1 - frames, frames)[:, :, None]
        reversed_scores = np.take_along_axis(batch.scores, mirror, axis=1)
        backward = crf.reversed().forward(Batch(reversed_scores, batch.lengths, True), LogSemiring)
        self.after = np.take_along_axis(backward.enter, mirror, axis=1)
        self.from_start = np.take_along_axis(backward.end, mirror, axis=1)
        self.log_partition: Array = self.tables.total  # (B,)
        self._memo: dict[str, Array] = {}

    def _probability(self, log_values: Array) -> Array:
        """exp(log_values - log Z) on valid frames, 0 elsewhere, for (B, T, S) log values."""
        return np.exp(np.where(self.valid[:, :, None], log_values - self.log_partition[:, None, None], -np.inf))

    def starts(self) -> Array:
        """(B, T, S): P(a segment of s starts at t) (computed once; do not modify)."""
        if "starts" not in self._memo:
            self._memo["starts"] = self._probability(self.tables.enter + self.from_start)
        return self._memo["starts"]

    def ends(self) -> Array:
        """(B, T, S): P(a segment of s ends at t) (computed once; do not modify)."""
        if "ends" not in self._memo:
            self._memo["ends"] = self._probability(self.tables.end + self.after)
        return self._memo["ends"]

    def frames(self) -> Array:
        """(B, T, S): P(frame t is in state s) (computed once; do not modify): the segments
        started by ``t`` less those ended before it. The difference of the two running sums is
        exact to rounding in absolute terms (about 1e-11 at worst on long sequences, not relative
        to a tiny probability), so that rounding is clipped to [0, 1]: no probability is
        negative or above one."""
        if "frames" not in self._memo:
            frames = np.cumsum(self.starts(), axis=1)
            frames[:, 1:] -= np.cumsum(self.ends(), axis=1)[:, :-1]
            self._memo["frames"] = np.where(self.valid[:, :, None], np.clip(frames, 0.0, 1.0), 0.0)
        return self._memo["frames"]

    def marginals(self) -> Marginals:
        """Frame, start and end marginals (unwrapped to (T, S) for a single sequence)."""
        values = Marginals(self.frames(), self.starts(), self.ends(), self.log_partition)
        if self.batch.batched:
            return values
        return Marginals(values.frames[0], values.starts[0], values.ends[0], float(values.log_partition[0]))

    def segment_probability(self, segments: Sequence[Segment], item: int = 0) -> Array:
        """(M,): the posterior probability that each given segment (state, start, end inclusive)
        is one of the segments of sequence ``item``'s labelling (0 where the model forbids it)."""
        length = int(self.batch.lengths[item])
        result = np.zeros(len(segments))
        for k, (state, first, last) in enumerate(segments):
            if not (0 <= first <= last < length) or not 0 <= state < self.crf.num_states:
                raise SegmentalInputError(
                    f"segment {k} = {(state, first, last)} is not a segment of states 0..{self.crf.num_states - 1} "
                    f"within frames 0..{length - 1}"
                )
            if last - first + 1 > self.crf.max_duration[state]:
                continue
            _, values = self.crf.segment_values(self.tables, item, state, last)
            log_p = values[last - first] + self.after[item, last, state] - self.log_partition[item]
            result[k] = np.exp(log_p)
        return result

    def sample(self, num_samples: int, seed: int | np.random.Generator, item: int = 0) -> list[list[Segment]]:
        """Exact samples of sequence ``item``'s labelling from the posterior (forward filtering,
        backward sampling): the last state by ``end[T-1] (x) pi_end``, each segment's first frame
        by its share of ``end[t, s]``, each previous state by ``end[b-1, s'] (x) w_seq A[s', s]``."""
        rng = np.random.default_rng(seed)
        crf, tables = self.crf, self.tables
        length = int(self.batch.lengths[item])
        last_states = tables.end[item, length - 1] + weighted(crf.w_seq, crf.end)
        samples = []
        for _ in range(num_samples):
            state = _draw(rng, np.arange(crf.num_states), last_states)
            segments, t = [], length - 1
            while t >= 0:
                firsts, values = crf.segment_values(tables, item, state, t)
                first = _draw(rng, firsts, values)
                segments.append(Segment(state, first, t))
                if first:
                    sources, values = crf.scaled_transitions.predecessor_values(tables.end[item, first - 1], state)
                    state = _draw(rng, sources, values)
                t = first - 1
            samples.append(segments[::-1])
        return samples

    def transition_counts(self) -> Array:
        """(B, E): expected number of moves along each edge ``transitions.src[e] -> dst[e]``."""
        transitions = self.crf.scaled_transitions
        src, dst = transitions.src, transitions.dst
        size, num_frames, _ = self.batch.scores.shape
        counts = np.zeros((size, src.size))
        chunk = max(1, _CHUNK_ELEMENTS // max(1, size * src.size))
        for lo in range(0, num_frames - 1, chunk):
            hi = min(num_frames - 1, lo + chunk)
            pair = (self.tables.end[:, lo:hi, src] + transitions.weight + self.from_start[:, lo + 1:hi + 1, dst]
                    - self.log_partition[:, None, None])
            inside = self.valid[:, lo + 1:hi + 1, None]
            counts += np.exp(np.where(inside, pair, -np.inf)).sum(axis=1)
        return counts

    def expected_terms(self) -> Array:
        """(B, 3): posterior expectations of the unweighted observation, sequence and duration
        terms, i.e. ``d log Z / d (w_obs, w_seq, w_dur)``."""
        crf, scores = self.crf, self.batch.scores
        size = scores.shape[0]
        frames = self.frames()
        # A frame scored -inf has probability 0 in that state (the cumulative sums may leave a
        # rounding residue there), so it contributes nothing.
        finite_scores = np.where(np.isneginf(scores), 0.0, scores)
        observation = (frames * finite_scores).sum(axis=(1, 2))
        last = self.batch.lengths - 1
        starts, ends = self.starts()[:, 0], self.ends()[np.arange(size), last]
        sequence = (_expect(starts, crf.start[None]) + _expect(ends, crf.end[None])
                    + self.transition_counts() @ crf.transitions.weight)
        duration = np.zeros(size) if crf.duration_log_prob is None else self._expected_duration()
        return np.stack([observation, sequence, duration], axis=1)

    def _expected_duration(self) -> Array:
        """(B,): E[sum_m log p(d_m | s_m)], summing P(segment (s, t-d+1..t)) log p(d | s) over d."""
        crf, tables = self.crf, self.tables
        size, num_frames, num_states = self.batch.scores.shape
        log_prob = crf.duration_log_prob
        weighted_log_prob = weighted(crf.w_dur, log_prob)
        blocked = None
        if tables.impossible is not None:
            blocked = np.zeros((size, num_frames + 1, num_states), dtype=np.int64)
            np.cumsum(tables.impossible, axis=1, out=blocked[:, 1:])
        opened = tables.enter - tables.cumulative[:, :-1]
        total = np.zeros(size)
        for duration in range(1, min(int(crf.max_duration.max()), num_frames) + 1):
            allowed = crf.max_duration >= duration
            ends = np.arange(duration - 1, num_frames)
            log_p = (opened[:, ends - duration + 1] + tables.cumulative[:, ends + 1] + weighted_log_prob[:, duration - 1]
                     + self.after[:, ends] - self.log_partition[:, None, None])
            inside = self.valid[:, ends, None] & allowed[None, None, :]
            if blocked is not None:
                inside = inside & (blocked[:, ends + 1] == blocked[:, ends - duration + 1])
            probability = np.exp(np.where(inside, log_p, -np.inf))
            total += _expect(probability.reshape(size, -1), np.broadcast_to(
                log_prob[:, duration - 1], probability.shape).reshape(size, -1))
        return total


def marginals(crf: SemiMarkovCRF, log_scores: ArrayLike, lengths: ArrayLike | None = None) -> Array:
    """(T, S) exact posterior P(frame t is in state s), rows summing to 1 ((B, T, S) for a
    batch, zero past each length). :meth:`Posterior.marginals` adds segment starts and ends."""
    posterior = Posterior(crf, log_scores, lengths)
    return posterior.frames() if posterior.batch.batched else posterior.frames()[0]


def _draw(rng: np.random.Generator, choices: np.ndarray, log_weights: Array) -> int:
    """One of ``choices`` with probability proportional to ``exp(log_weights)``."""
    cumulative = np.cumsum(np.exp(log_weights - np.max(log_weights)))
    index = np.searchsorted(cumulative, rng.random() * cumulative[-1], side="right")
    return int(choices[min(index, len(choices) - 1)])


def _expect(probability: Array, values: Array) -> Array:
    """Row sums of ``probability * values`` over the cells of positive probability (an
    impossible cell has probability 0 and may hold ``-inf``)."""
    with np.errstate(invalid="ignore"):
        return np.where(probability > 0, probability * values, 0.0).sum(axis=1)
