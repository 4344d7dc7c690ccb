"""Estimating a semi-Markov CRF's sequence and duration terms from labelled frame sequences."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import SegmentalInputError
from factorasm.segmental.durations import fit_duration_log_prob
from factorasm.segmental.segments import labels_to_segments
from factorasm.segmental.semimarkov import SemiMarkovCRF
from factorasm.segmental.transitions import Transitions

PRIORS = ("counted", "any")
"""How ``fit_crf`` sets the start and end priors."""


def fit_crf(
    label_sequences: Sequence[ArrayLike],
    num_states: int,
    max_duration: int | ArrayLike | None = None,
    transition_smoothing: float = 0.0,
    durations: str | None = "histogram",
    duration_smoothing: float = 1.0,
    allowed: NDArray[np.bool_] | None = None,
    start: str = "counted",
    end: str = "any",
    w_obs: float = 1.0,
    w_seq: float = 1.0,
    w_dur: float = 1.0,
) -> SemiMarkovCRF:
    """Estimate transitions, start/end priors and durations from labelled frame sequences.

    Counts are taken over *segments* (maximal runs), never frames, so there are no self-loops
    (the authors' code counted frames, which mixes durations into the transitions). Smoothing
    is additive (Lidstone): ``p(s | s') = (n(s', s) + a) / (n(s') + a * K(s'))`` over the
    ``K(s')`` successors that ``allowed`` permits (default: every other state); the priors use the
    same ``a`` over all states. ``a = 0`` (default) gives the closed model of the paper: unseen
    moves are impossible (-inf). ``start`` and ``end`` are ``"counted"`` (the priors above) or
    ``"any"`` (no prior: 0 for every state). By default a sequence starts as the training ones
    did but may end in any state: a new recording can stop mid-assembly. Durations:
    ``max_duration`` default is twice the longest observed segment, for every state (a new
    recording's segment may outlast every training one); ``durations`` names a family
    of :mod:`factorasm.segmental.durations` (``histogram``, ``poisson``, ``negative_binomial``,
    ``lognormal``) smoothed with ``duration_smoothing``, or ``None`` for a uniform duration term
    (0). ``w_obs``, ``w_seq`` and ``w_dur`` are the model's weights.
    """
    for name, value in (("start", start), ("end", end)):
        if value not in PRIORS:
            raise SegmentalInputError(f"{name} must be one of {', '.join(PRIORS)}, got {value!r}")
    if not np.isfinite(transition_smoothing) or transition_smoothing < 0:
        raise SegmentalInputError(f"transition_smoothing must be finite and >= 0, got {transition_smoothing}")
    counts = np.zeros((num_states, num_states))
    starts = np.zeros(num_states)
    ends = np.zeros(num_states)
    observed: list[list[int]] = [[] for _ in range(num_states)]
    for index, labels in enumerate(label_sequences):
        array = np.asarray(labels)
        if array.size and (not np.issubdtype(array.dtype, np.integer) or array.min() < 0 or array.max() >= num_states):
            raise SegmentalInputError(f"label sequence {index} has labels outside the integers 0..{num_states - 1}")
        segments = labels_to_segments(array)
        starts[segments[0].state] += 1
        ends[segments[-1].state] += 1
        for previous, current in itertools.pairwise(segments):
            counts[previous.state, current.state] += 1
        for state, first, last in segments:
            observed[state].append(last - first + 1)
    if not starts.sum():
        raise SegmentalInputError("fit needs at least one label sequence")
    no_self = ~np.eye(num_states, dtype=bool)
    permitted = no_self if allowed is None else np.asarray(allowed, bool) & no_self
    if (counts[~permitted] > 0).any():
        a, b = np.argwhere((counts > 0) & ~permitted)[0]
        raise SegmentalInputError(f"the labels move {a} -> {b}, which `allowed` forbids")
    smoothed = np.where(permitted, counts + transition_smoothing, 0.0)
    totals = smoothed.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        transitions = np.where(smoothed > 0, np.log(smoothed) - np.log(totals), -np.inf)
        start_prior = np.log(starts + transition_smoothing) - np.log(starts.sum() + transition_smoothing * num_states)
        end_prior = np.log(ends + transition_smoothing) - np.log(ends.sum() + transition_smoothing * num_states)
    longest_seen = max(max(d) for d in observed if d)
    if max_duration is None:
        bounds = np.full(num_states, 2 * longest_seen, dtype=np.intp)
    else:
        bounds = np.broadcast_to(np.asarray(max_duration, dtype=np.intp), (num_states,)).copy()
    table = None if durations is None else fit_duration_log_prob(observed, bounds, durations, duration_smoothing)
    return SemiMarkovCRF(Transitions.dense(transitions), start_prior if start == "counted" else np.zeros(num_states),
                         end_prior if end == "counted" else np.zeros(num_states), bounds, table,
                         w_obs=w_obs, w_seq=w_seq, w_dur=w_dur)
