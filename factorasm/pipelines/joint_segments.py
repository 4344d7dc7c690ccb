"""Joint segmentation and classification of the blocks streams: the known-segment fusion
(:mod:`.known_segments`) on a time grid, with the boundaries left to the semi-Markov layer.

A video is T bins of ``bin_s`` seconds. Each observation factor gives (T, C) evidence
``x_k`` over the corpus candidates: the IMU factor summed over the classifier samples in each
bin, the template registration summed over the stream frames in it (0 where none falls: the
stream is sparser than the grid). A labelling into segments ``(y_m, b_m, e_m)`` scores

    sum_m [ sum_k w_k sum_{t=b_m}^{e_m} x_k[t, y_m] + w_dur log p(e_m - b_m + 1) ]
        + w_seq [log pi_start(y_1) + sum_m log A(y_m-1, y_m) + log pi_end(y_M)]

the library's :class:`~factorasm.segmental.SemiMarkovCRF` (Sarawagi & Cohen, NIPS 2004). Its
segment evidence is exactly the known-segment model's with each segment's terms summed over its
bins, so that model, fitted on the training videos cut at their true segments, fixes the same
quantities here (:func:`fit_joint`, every one from the fold's training videos only):

- the vocabulary, the transitions and priors, their smoothing, the weights ``w_k`` and
  ``w_seq`` (:func:`~.known_segments.fit_fusion`: maximum conditional likelihood of the segment
  labels given the true boundaries, transitions cross-fitted);
- the duration distribution ``p(d)`` in bins, one for every state (most blocks states occur in
  one or two training videos, too few for a per-state table): the family and smoothing of
  :data:`DURATION_CHOICES` whose leave-one-training-video-out log-likelihood of the segment
  lengths is highest, bounded at twice the longest training segment;
- ``w_dur``: the maximum conditional log-likelihood of the training videos' bin labels under the
  full semi-Markov CRF with the other weights held, the one weight only the joint model has
  (:func:`fit_duration_weight`: the CLL is concave in ``w_dur``, so a bounded scalar search on
  ``log w_dur`` finds it from forward passes alone).

Without the sequence model (``FusionSettings.sequence_model`` false) the transitions and priors
are uniform (every move between two vocabulary states alike) and only the evidence and the
durations place the segments.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from factorasm.errors import FactorConfigError
from factorasm.pipelines.known_segments import (ActionLabels, FittedFusion, FusionSettings, SegmentVideo, fit_fusion,
                                                fold_results)
from factorasm.pipelines.protocol import FoldResult
from factorasm.segmental import SemiMarkovCRF
from factorasm.segmental.durations import fit_duration_log_prob
from factorasm.segmental.segments import labels_to_segments
from factorasm.segmental.transitions import Transitions

Array = NDArray[np.float64]
DURATION_CHOICES = tuple((family, smoothing) for family in ("lognormal", "negative_binomial", "histogram")
                         for smoothing in (0.01, 0.1, 1.0))
"""(family, pseudo-count per duration) pairs tried per fold (module docstring)."""
W_DUR_BOUNDS = (0.01, 100.0)
"""The range searched for ``w_dur``."""


@dataclass(frozen=True)
class StreamVideo:
    """A video on a time grid: ``truth`` (T,) the candidate index holding at each bin's centre,
    ``features`` ``{term: (T, C) float64}`` over all C candidates, and ``times`` (T,) the bins'
    centres in seconds."""

    name: str
    truth: NDArray[np.intp]
    features: dict[str, Array]
    times: Array

    def __post_init__(self) -> None:
        if len(self.truth) == 0 or len(self.times) != len(self.truth):
            raise FactorConfigError(f"video {self.name}: {len(self.truth)} labelled bins at {len(self.times)} times; "
                                    f"a stream needs at least one bin, each with a time")
        SegmentVideo(self.name, self.truth, self.features, self.times)  # the same checks of the terms

    def segments(self) -> SegmentVideo:
        """The video cut at its true segments (runs of ``truth``), each term summed over a
        segment's bins; a segment's time is its first bin's."""
        runs = labels_to_segments(self.truth)
        starts = np.array([first for _, first, _ in runs])
        return SegmentVideo(self.name, np.array([state for state, _, _ in runs], dtype=np.intp),
                            {term: np.add.reduceat(values, starts, axis=0) for term, values in self.features.items()},
                            self.times[starts])

    def durations(self) -> NDArray[np.int64]:
        """(M,) the true segments' lengths in bins."""
        return np.array([last - first + 1 for _, first, last in labels_to_segments(self.truth)], dtype=np.int64)


@dataclass(frozen=True)
class FittedJoint:
    """What a fold learned: the known-segment ``fusion`` (vocabulary, term weights, ``w_seq``),
    the ``crf`` over its columns with the fitted durations and ``w_dur``, and the duration
    ``family`` and ``duration_smoothing`` chosen."""

    fusion: FittedFusion
    crf: SemiMarkovCRF
    family: str
    duration_smoothing: float

    def scores(self, video: StreamVideo) -> Array:
        """(T, V) the fused bin scores over the columns."""
        columns = self.fusion.columns
        return sum(w * video.features[term][:, columns] for term, w in self.fusion.weights.items())

    def decode(self, video: StreamVideo) -> NDArray[np.intp]:
        """(T,) the predicted candidate index at each bin."""
        return self.fusion.columns[self.crf.decode(self.scores(video))]

    def parameters(self) -> dict[str, float]:
        """The fitted values as a report lists them."""
        return {**self.fusion.parameters(), "w_seq": self.crf.w_seq, "w_dur": self.crf.w_dur,
                "max_duration_bins": float(self.crf.max_duration.max()), "duration_smoothing": self.duration_smoothing}


def fit_joint(training: Sequence[StreamVideo], settings: FusionSettings,
              start: Mapping[str, float] | None = None) -> FittedJoint:
    """Fit a fold on ``training`` (module docstring)."""
    if not training:
        raise FactorConfigError("a fold needs training videos")
    fusion = fit_fusion([v.segments() for v in training], settings, start)
    columns = fusion.columns
    size = len(columns)
    lengths = [v.durations() for v in training]
    bound = 2 * int(max(d.max() for d in lengths))
    family, smoothing = choose_durations(lengths, bound)
    pooled = np.concatenate(lengths)
    table = np.broadcast_to(pooled_duration_log_prob(pooled, bound, family, smoothing), (size, bound)).copy()
    if fusion.crf is not None:
        chain = fusion.crf
        transitions, first, last, w_seq = chain.transitions, chain.start, chain.end, chain.w_seq
    else:
        transitions = Transitions.dense(np.where(np.eye(size, dtype=bool), -np.inf, 0.0))
        first, last, w_seq = np.zeros(size), np.zeros(size), 1.0
    crf = SemiMarkovCRF(transitions, first, last, np.full(size, bound, dtype=np.intp), table, w_obs=1.0,
                        w_seq=w_seq, w_dur=1.0)
    position = np.full(max(int(columns.max()) + 1, 1), -1, dtype=np.intp)
    position[columns] = np.arange(size)
    fitted = FittedJoint(fusion, crf, family, smoothing)
    scores = [fitted.scores(v) for v in training]
    w_dur = fit_duration_weight(crf, scores, [position[v.truth] for v in training])
    return FittedJoint(fusion, crf.with_weights(w_dur=w_dur), family, smoothing)


def fit_duration_weight(crf: SemiMarkovCRF, scores: Sequence[Array], labels: Sequence[NDArray[np.intp]],
                        bounds: tuple[float, float] = W_DUR_BOUNDS) -> float:
    """``w_dur`` in ``bounds`` maximising ``sum_n [score(y_n | x_n) - log Z(x_n)]`` over the (T_n, S)
    ``scores`` and (T_n,) ``labels``, the other weights held: the path score is
    ``a_n + w_dur * d_n`` (``d_n`` the labelling's duration log-probability), ``log Z`` one batched
    forward pass per trial."""
    paths = [labels_to_segments(y) for y in labels]
    free = crf.with_weights(w_dur=0.0)
    base = sum(free.score(x, p) for x, p in zip(scores, paths))
    duration = sum(crf.with_weights(w_dur=1.0).score(x, p) for x, p in zip(scores, paths)) - base
    lengths = np.array([len(x) for x in scores])
    batch = np.zeros((len(scores), lengths.max(), crf.num_states))
    for n, x in enumerate(scores):
        batch[n, :len(x)] = x

    def loss(log_w: float) -> float:
        w = float(np.exp(log_w))
        return -(base + w * duration - float(np.sum(crf.with_weights(w_dur=w).log_partition(batch, lengths))))

    found = minimize_scalar(loss, bounds=tuple(np.log(bounds)), method="bounded", options={"xatol": 5e-3})
    return float(np.exp(found.x))


def choose_durations(lengths: Sequence[NDArray[np.int64]], bound: int,
                     choices: Sequence[tuple[str, float]] = DURATION_CHOICES) -> tuple[str, float]:
    """The (family, smoothing) of ``choices`` under which each video's segment ``lengths`` are
    most likely when the distribution is fitted on the other videos' (the first of equals; with
    one video, its own)."""
    best, chosen = -np.inf, choices[0]
    for family, smoothing in choices:
        total = 0.0
        for n, own in enumerate(lengths):
            others = np.concatenate([d for m, d in enumerate(lengths) if m != n]) if len(lengths) > 1 else own
            total += float(pooled_duration_log_prob(others, bound, family, smoothing)[own - 1].sum())
        if total > best:
            best, chosen = total, (family, smoothing)
    return chosen


def pooled_duration_log_prob(lengths: NDArray[np.int64], bound: int, family: str, smoothing: float) -> Array:
    """(bound,) ``log p(d)``, d = 1..bound, of one distribution fitted to all ``lengths``
    (:func:`~factorasm.segmental.durations.fit_duration_log_prob` for a single state)."""
    return fit_duration_log_prob([lengths], [bound], family, smoothing)[0]


def run_joint_fold(tests: Sequence[StreamVideo], training: Sequence[StreamVideo], settings: FusionSettings,
                   actions: ActionLabels, start: Mapping[str, float] | None = None) -> list[FoldResult]:
    """Fit on ``training`` (:func:`fit_joint`) and segment each of ``tests``; ``actions`` labels
    the steps between the C candidates (``len(actions.states)`` is C). Metrics are over bins."""
    began = time.perf_counter()
    fitted = fit_joint(training, settings, start)
    return fold_results(tests, fitted.decode, fitted.fusion.columns, fitted.parameters(), actions,
                        time.perf_counter() - began)
