"""One cross-validation fold of the paper's protocol (Jones et al., Sec. V-A): fit on the
training videos, decode the held-out one.

Everything a fold learns comes from its training videos only:

- **Vocabulary** (:func:`fold_columns`): the fold's columns, indices into the corpus
  candidates (:mod:`factorasm.pipelines.corpus`, whose order and representatives depend on
  the model alone). ``"closed"`` (the paper's): the states attested in the training labels, in
  candidate order, so a test state never seen in training cannot be predicted (its frames are
  the test video's out-of-vocabulary rate; the authors' code built the vocabulary from all
  videos, test ones included, which leaks). ``"open"``: every candidate (the model's reachable
  states), the training-attested ones first, then the others, each group in candidate order,
  with transitions smoothed over single connect/disconnect steps. Column order matters: exact
  score ties (common: the pairwise factor masks unseen parts for every hypothesis) go to the
  lowest column in the framewise argmax and the Viterbi backtrack, so ties favour states the
  training videos show, and nothing about the test videos.
- **Factor parameters** (the paper's alpha and lambda, or the pose graph's prior volume): the
  parameters the factor's score is linear in (:mod:`factorasm.factors.terms`), by maximum
  framewise conditional likelihood on the training frames against the states the training
  labels attest (with either vocabulary: the same fit, and over 1,779 open states it would
  cost a hundred times more),
  ``max_theta sum_t [f_theta(y_t, s_t) - log sum_s exp f_theta(y_t, s)]``, with L-BFGS-B.
- **Sequence model**: transitions, start/end priors and durations counted over the training
  segments (:func:`~factorasm.segmental.fit_crf`), then the observation weight ``w_obs`` by
  the training conditional log-likelihood of the segmental model over a grid. The open
  vocabulary uses uniform durations: most of its states are never seen in training, so there
  is nothing to count, and a (1,779 x D) duration table takes the recursion's slow path.

**Outlier frames.** One badly fused part pose (a marker outlier no other estimate of the part
outvotes) can put the true state thousands of nats below the best in a frame, and a segment
sums its frames: one such frame decides a whole segment. Each frame's score is therefore a
mixture with an outlier process that explains the frame as well as its best state does, at
prior probability ``e^-C``: ``f'(t, s) = logaddexp(f(t, s), max_s' f(t, s') - C)``, so a frame
costs a state at most ``C`` nats (``outlier_nats``). The factor's parameters are fitted on the
training frames whose true state is within ``C`` of the best at the model file's values
(a trimmed likelihood: outlier frames would otherwise decide the fit).

**What a fold sees of its test videos: their factor terms, nothing else.** Their labels
(``truth``) are read only after decoding, for the metrics and the out-of-vocabulary rate.
Everything fitted (vocabulary, column order, factor parameters, trimmed inlier frames,
transitions, priors, durations, maximum duration, ``w_obs``) comes from the training videos;
candidate order and representatives come from the model. So replacing a test video's
``labels.csv`` leaves its predicted states bit-identical (tested, both vocabularies).

Scores are computed once per video for all candidate states (:class:`VideoData`); a fold
selects its vocabulary's columns. A state's score does not depend on which other states are
scored, so this is the same as scoring the fold's vocabulary only.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize
from scipy.special import logsumexp, softmax

from factorasm.assembly import StateVocabulary
from factorasm.errors import FactorConfigError
from factorasm.evaluation.actions import ActionVocabulary, assembly_and_action_report
from factorasm.factors.base import Factor
from factorasm.factors.terms import LinearTerms
from factorasm.segmental import SemiMarkovCRF, fit_crf
from factorasm.segmental.fitting import PRIORS
from factorasm.segmental.learning import grid_search

Array = NDArray[np.float64]
VOCABULARIES = ("closed", "open")
W_OBS_GRID = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
"""Observation weights tried per fold. Framewise-calibrated scores counted once per frame
overweight the observations of a segment whose frames are far from independent."""


@dataclass(frozen=True)
class VideoData:
    """A video ready for folds: frame ``times`` (T,), ``truth`` (T,) indices into the corpus
    candidates, and the factor's :class:`LinearTerms` over all candidates."""

    name: str
    times: Array
    truth: NDArray[np.intp]
    terms: LinearTerms


@dataclass(frozen=True)
class FoldSettings:
    """What a fold does: ``vocabulary`` ``"closed"`` or ``"open"``; ``sequence_model`` False
    decodes by framewise argmax (the ablation); ``fit_factor`` False keeps the model file's
    parameter values; ``durations`` a family of :mod:`factorasm.segmental.durations`;
    ``outlier_nats`` the most a frame can cost a state (module docstring; ``inf``: no floor);
    ``end_states`` ``"counted"`` (the end states of the training videos, as the paper counted
    them) or ``"any"`` (a recording may stop in any state). The protocol counts them: on
    complete recordings at the small ``w_obs`` the fit picks, an open end lets the decoder stop
    early (one state held to its duration bound) rather than pay for the remaining segments."""

    vocabulary: str = "closed"
    outlier_nats: float = 30.0
    sequence_model: bool = True
    fit_factor: bool = True
    durations: str = "histogram"
    w_obs_grid: tuple[float, ...] = W_OBS_GRID
    end_states: str = "counted"

    def __post_init__(self) -> None:
        if self.vocabulary not in VOCABULARIES:
            raise FactorConfigError(f"vocabulary must be one of {', '.join(VOCABULARIES)}, got {self.vocabulary!r}",
                                    "vocabulary")
        if self.end_states not in PRIORS:
            raise FactorConfigError(f"end_states must be one of {', '.join(PRIORS)}, got {self.end_states!r}", "end_states")
        grid = tuple(self.w_obs_grid)
        if not grid or any(not np.isfinite(w) or w <= 0 for w in grid):
            raise FactorConfigError(f"w_obs_grid must list observation weights > 0, got {list(grid)}", "w_obs_grid")


@dataclass
class FoldResult:
    """The held-out video's predictions and truth (corpus candidate indices) at its frame
    ``times`` (s), its metrics, and what the fold learned."""

    video: str
    predicted: NDArray[np.intp]
    truth: NDArray[np.intp]
    times: Array
    metrics: dict[str, dict[str, float]]
    out_of_vocabulary: float
    vocabulary_size: int
    parameters: dict[str, float]
    w_obs: float
    seconds: float


@dataclass(frozen=True)
class FittedFold:
    """What a fold learned from its training videos: ``columns`` (V,) the corpus candidates it
    decodes over, in column order; the factor's parameter ``values``; the segmental model
    (``None``: framewise argmax); and ``outlier_nats`` (the score floor)."""

    columns: NDArray[np.intp]
    values: dict[str, float]
    crf: SemiMarkovCRF | None
    outlier_nats: float

    def decode(self, terms: LinearTerms) -> NDArray[np.intp]:
        """(T,) positions into ``columns`` for a video's terms over exactly these columns."""
        scores = floor_scores(terms.scores(self.values), self.outlier_nats)
        return self.crf.decode(scores) if self.crf is not None else scores.argmax(axis=1)


def fit_fold(training: Sequence[VideoData], factor: Factor, num_candidates: int, settings: FoldSettings,
             allowed: NDArray[np.bool_] | None = None) -> FittedFold:
    """Fit everything a fold learns on ``training`` (module docstring). ``num_candidates`` is the
    size of the corpus the videos' ``truth`` and terms index; ``allowed`` (C, C) the single-step
    moves between them (used by the open vocabulary)."""
    attested = _attested(training)
    columns = fold_columns(num_candidates, attested, settings.vocabulary)
    position = np.full(num_candidates, -1, dtype=np.intp)
    position[columns] = np.arange(len(columns))
    train_labels = [position[v.truth] for v in training]
    train_terms = [v.terms.select(states=columns) for v in training]
    values = factor.linear_values()
    if settings.fit_factor:
        values = _fit_on_attested(factor, training, attested, num_candidates, settings.outlier_nats)
    crf = None
    if settings.sequence_model:
        open_moves = allowed is not None and settings.vocabulary == "open"
        longest = max(_longest_segment(y) for y in train_labels)
        durations = None if settings.vocabulary == "open" else settings.durations
        crf = fit_crf(train_labels, len(columns), max_duration=2 * longest, durations=durations,
                      transition_smoothing=0.1 if open_moves else 0.0,
                      allowed=allowed[np.ix_(columns, columns)] if open_moves else None, end=settings.end_states)
        train_scores = [floor_scores(t.scores(values), settings.outlier_nats) for t in train_terms]
        crf = grid_search(crf, train_scores, train_labels, {"w_obs": settings.w_obs_grid}).crf
    return FittedFold(columns, dict(values), crf, settings.outlier_nats)


def run_fold(tests: Sequence[VideoData], training: Sequence[VideoData], factor: Factor,
             candidates: StateVocabulary, settings: FoldSettings,
             allowed: NDArray[np.bool_] | None = None) -> list[FoldResult]:
    """Fit on ``training`` (:func:`fit_fold`), decode each of ``tests``. ``candidates`` are the
    corpus states the videos' ``truth`` and terms index."""
    start = time.perf_counter()
    fitted = fit_fold(training, factor, len(candidates), settings, allowed)
    position = np.full(len(candidates), -1, dtype=np.intp)
    position[fitted.columns] = np.arange(len(fitted.columns))
    seconds = time.perf_counter() - start
    actions = ActionVocabulary(candidates)
    results = []
    for test in tests:
        began = time.perf_counter()
        predicted = fitted.columns[fitted.decode(test.terms.select(states=fitted.columns))]
        results.append(FoldResult(
            video=test.name, predicted=predicted, truth=test.truth, times=test.times,
            metrics=assembly_and_action_report(predicted, test.truth, actions),
            out_of_vocabulary=float(np.mean(position[test.truth] < 0)), vocabulary_size=len(fitted.columns),
            parameters=dict(fitted.values), w_obs=fitted.crf.w_obs if fitted.crf is not None else 1.0,
            seconds=seconds + time.perf_counter() - began))
    return results


def _fit_on_attested(factor: Factor, training: Sequence[VideoData], attested: NDArray[np.intp],
                     num_candidates: int, outlier_nats: float) -> dict[str, float]:
    """The factor's parameters fitted on the training frames against the training states
    (module docstring): the inlier frames of each video, over the ``attested`` columns."""
    position = np.full(num_candidates, -1, dtype=np.intp)
    position[attested] = np.arange(len(attested))
    terms = [v.terms.select(states=attested) for v in training]
    labels = [position[v.truth] for v in training]
    inliers = [_within(t.scores(factor.linear_values()), y, outlier_nats) for t, y in zip(terms, labels)]
    return fit_linear_values(factor, [t.select(frames=k) for t, k in zip(terms, inliers)],
                             [y[k] for y, k in zip(labels, inliers)])


def fit_linear_values(factor: Factor, terms: Sequence[LinearTerms], labels: Sequence[NDArray[np.intp]]) -> dict[str, float]:
    """The factor's linear parameters maximising the framewise conditional log-likelihood of
    ``labels`` (module docstring), from its current values, with L-BFGS-B; a factor's
    positive parameters (the pairwise ``lam``) are kept above 1e-9. The objective is exact
    for ``max`` over variants (its gradient is that of the best variant's terms)."""
    names = list(factor.linear)
    if not names:
        return {}
    start = np.array([factor.linear_values()[n] for n in names])
    bounds = [(1e-9, None) if n in factor.linear_positive else (None, None) for n in names]

    def objective(theta: Array) -> tuple[float, Array]:
        total, gradient = 0.0, np.zeros(len(names))
        for term, y in zip(terms, labels):
            value, grad = _framewise_cll(term, y, dict(zip(names, theta)), names)
            total += value
            gradient += grad
        return -total, -gradient

    result = minimize(objective, start, jac=True, method="L-BFGS-B", bounds=bounds)
    return dict(zip(names, map(float, result.x)))


def _framewise_cll(terms: LinearTerms, labels: NDArray[np.intp], values: Mapping[str, float],
                   names: Sequence[str]) -> tuple[float, Array]:
    """``sum_t f(y_t, s_t) - logsumexp_s f(y_t, s)`` and its gradient in ``names``."""
    per_variant = terms.variant_scores(values)  # (T, S, K)
    if terms.symmetry == "max":
        best = per_variant.argmax(axis=-1)
        scores = np.take_along_axis(per_variant, best[..., None], axis=-1)[..., 0]
        weights = np.zeros_like(per_variant)
        np.put_along_axis(weights, best[..., None], 1.0, axis=-1)
    else:
        scores = logsumexp(per_variant, axis=-1) - np.log(terms.variants)
        weights = softmax(per_variant, axis=-1)
    frames = np.arange(len(labels))
    value = float((scores[frames, labels] - logsumexp(scores, axis=1)).sum())
    posterior = softmax(scores, axis=1)  # (T, S)
    gradient = np.empty(len(names))
    for k, name in enumerate(names):
        per_state = (weights * terms.terms[name]).sum(axis=-1)  # d f(t, s) / d theta_k
        gradient[k] = (per_state[frames, labels] - (posterior * per_state).sum(axis=1)).sum()
    return value, gradient


SCORE_DECIMALS = 9
"""Scores reach the decoder rounded to 1e-9 nats (:func:`floor_scores`)."""


def floor_scores(scores: Array, outlier_nats: float) -> Array:
    """(T, S) ``logaddexp(f, max_s f - C)`` (module docstring; ``C = inf`` leaves ``f``), rounded
    to ``SCORE_DECIMALS`` decimals. The rounding keeps ties exact: states that score alike
    (joints of hidden parts) differ only in the last bits of a float, and those bits depend on
    the BLAS kernels of the machine (OpenBLAS picks them by CPU), so without it the decoder
    broke such ties differently from one machine to the next (the main job's assembly accuracy
    ranged over 74.3-77.7 with ``OPENBLAS_CORETYPE`` alone); rounded, a tie goes to the lowest
    index everywhere. 1e-9 nats is far below any difference a score means."""
    if np.isfinite(outlier_nats):
        scores = np.logaddexp(scores, scores.max(axis=1, keepdims=True) - outlier_nats)
    return np.round(scores, SCORE_DECIMALS)


def _within(scores: Array, labels: NDArray[np.intp], outlier_nats: float) -> NDArray[np.intp]:
    """Frames whose labelled state scores within ``outlier_nats`` of the frame's best."""
    return np.flatnonzero(scores[np.arange(len(labels)), labels] >= scores.max(axis=1) - outlier_nats)


def fold_columns(num_candidates: int, attested: NDArray[np.intp], vocabulary: str) -> NDArray[np.intp]:
    """The fold's vocabulary as candidate indices, in the order its columns take (module
    docstring): ``"closed"``, the ``attested`` (training) candidates ascending; ``"open"``, those
    and then every other candidate, each group ascending. (S,) with S = ``len(attested)`` or
    ``num_candidates``; a function of the training labels and the candidate count only."""
    attested = np.unique(np.asarray(attested, dtype=np.intp))
    if vocabulary == "closed":
        return attested
    rest = np.setdiff1d(np.arange(num_candidates, dtype=np.intp), attested, assume_unique=True)
    return np.concatenate([attested, rest]).astype(np.intp)


def _attested(videos: Sequence[VideoData]) -> NDArray[np.intp]:
    """Candidate indices attested in the videos' truths, ascending."""
    if not videos:
        return np.zeros(0, dtype=np.intp)
    return np.unique(np.concatenate([v.truth for v in videos])).astype(np.intp)


def _longest_segment(labels: NDArray[np.intp]) -> int:
    """Length of the longest run of equal labels."""
    changes = np.flatnonzero(np.diff(labels)) + 1
    bounds = np.concatenate([[0], changes, [len(labels)]])
    return int(np.diff(bounds).max())
