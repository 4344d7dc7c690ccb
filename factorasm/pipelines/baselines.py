"""The baselines ``factorasm segment`` runs beside the semi-Markov segmenter, on the same scores.

* :func:`argmax_labels`: the classifier's raw top-1 per frame (rung 1 of the ladder).
* :class:`CountedHMM`: a first-order HMM decoded by hmmlearn (the maintained HMM library;
  ``pip install factorasm[baselines]``) with emissions ``log p(x_u | c) = w e[u, c]`` (the
  hybrid-HMM emission scale) for the emission scores ``e`` it is given, and start and
  step-to-step transition probabilities counted over the training sequences with Lidstone
  smoothing, self-transitions included (so its durations are geometric). ``w`` comes from the
  given grid (with the neutral weight added) by the same training objective as the segmenter's
  observation weight (:func:`~factorasm.pipelines.segmenter.segmentation_objective`), so the HMM
  gets the same tuning as the model it is compared with. Dividing the scores by the class priors
  (the hybrid's scaled likelihoods) is not used: on IKEA ASM it lowered every figure.

  Two rungs of the ladder use it. :func:`fit_frame_hmm` (rung 2, ``hmm``): the raw frames
  ``e = max(x, floor)``, grid ``w_frame_grid`` and 1. :func:`fit_block_hmm` (rung 3,
  ``hmm-blocks``): exactly the emission scores the fold's semi-Markov segmenter decodes, its
  block means with its learned per-class bias (:meth:`~factorasm.pipelines.segmenter.Segmenter.block_scores`),
  transitions counted between the training videos' blocks, grid ``K w_frame_grid`` and ``K``
  (a block weighs what its frames weigh, as the segmenter's ``w_obs = K w_frame``). What the
  semi-Markov rungs add above it is then the sequence model alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import softmax

from factorasm.data.readers.scores import ScoredVideo
from factorasm.errors import FactorasmError
from factorasm.pipelines.segmenter import (
    Segmenter,
    SegmenterSettings,
    block_labels,
    check_scores,
    expand,
    segmentation_objective,
)


def argmax_labels(log_scores: NDArray[np.float64]) -> NDArray[np.intp]:
    """(T,) the top-1 class of each frame of a (T, C) array."""
    return np.argmax(log_scores, axis=1).astype(np.intp)


def classifier_marginals(log_scores: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, C) the classifier's own per-frame distribution, ``softmax`` of its log-scores (rung 1's
    marginals)."""
    return softmax(np.asarray(log_scores, dtype=np.float64), axis=1)


@dataclass(frozen=True)
class CountedHMM:
    """``start`` (C,) and ``transitions`` (C, C) probabilities (rows: from) and the emission
    weight ``weight`` (module docstring)."""

    start: NDArray[np.float64]
    transitions: NDArray[np.float64]
    weight: float

    def predict(self, emissions: NDArray[np.float64]) -> NDArray[np.intp]:
        """(U,) Viterbi labels by hmmlearn of (U, C) emission scores (``weight`` times them)."""
        model = hmmlearn_model(len(self.start))
        model.startprob_, model.transmat_ = self.start, self.transitions
        return model.decode(self.weight * emissions, algorithm="viterbi")[1].astype(np.intp)

    def posteriors(self, emissions: NDArray[np.float64]) -> NDArray[np.float64]:
        """(U, C) forward-backward posteriors by hmmlearn of (U, C) emission scores."""
        model = hmmlearn_model(len(self.start))
        model.startprob_, model.transmat_ = self.start, self.transitions
        return model.predict_proba(self.weight * emissions)


def fit_counted_hmm(emissions: Sequence[NDArray[np.float64]], truth: Sequence[NDArray[np.intp]], num_classes: int,
                    background: int | None, grid: Sequence[float], neutral: float, smoothing: float) -> CountedHMM:
    """Count start and transition frequencies over the ``truth`` sequences (Lidstone
    ``smoothing``) and choose the weight from ``grid`` and ``neutral`` by the segmentation
    objective of the training sequences decoded from ``emissions`` (ties: the weight nearest
    ``neutral`` in log scale)."""
    transitions = np.full((num_classes, num_classes), smoothing)
    start = np.full(num_classes, smoothing)
    for labels in truth:
        np.add.at(transitions, (labels[:-1], labels[1:]), 1.0)
        start[labels[0]] += 1.0
    hmm = CountedHMM(start / start.sum(), transitions / transitions.sum(axis=1, keepdims=True), neutral)
    weights = sorted({*grid, neutral})
    objective = {w: segmentation_objective([CountedHMM(hmm.start, hmm.transitions, w).predict(e) for e in emissions],
                                           truth, background) for w in weights}
    best = max(weights, key=lambda w: (objective[w], -abs(np.log(w / neutral))))
    return CountedHMM(hmm.start, hmm.transitions, best)


@dataclass(frozen=True)
class FrameHMM:
    """Rung 2: the HMM on raw frames ``max(x, floor)`` (module docstring)."""

    hmm: CountedHMM
    floor: float

    def predict(self, log_scores: NDArray[np.float64]) -> NDArray[np.intp]:
        """(T,) labels of a (T, C) array of log-scores."""
        return self.hmm.predict(np.maximum(log_scores, self.floor))

    def marginals(self, log_scores: NDArray[np.float64]) -> NDArray[np.float64]:
        """(T, C) per-frame posteriors of a (T, C) array of log-scores."""
        return self.hmm.posteriors(np.maximum(log_scores, self.floor))


def fit_frame_hmm(videos: Sequence[ScoredVideo], num_classes: int, background: int | None,
                  settings: SegmenterSettings) -> FrameHMM:
    """Rung 2 fitted on ``videos``: frame-to-frame counts, grid ``settings.w_frame_grid`` and 1."""
    emissions = [np.maximum(check_scores(v.log_scores, num_classes), settings.floor) for v in videos]
    hmm = fit_counted_hmm(emissions, [v.truth for v in videos], num_classes, background, settings.w_frame_grid, 1.0,
                          settings.transition_smoothing)
    return FrameHMM(hmm, settings.floor)


@dataclass(frozen=True)
class BlockHMM:
    """Rung 3: the HMM on the emission scores of ``segmenter`` (its blocks and its bias; module
    docstring), decoded per block and expanded back to frames."""

    hmm: CountedHMM
    segmenter: Segmenter

    def predict(self, log_scores: NDArray[np.float64]) -> NDArray[np.intp]:
        """(T,) labels of a (T, C) array of log-scores."""
        blocks = self.hmm.predict(self.segmenter.block_scores(log_scores))
        return expand(blocks, self.segmenter.settings.downsample, len(log_scores))

    def marginals(self, log_scores: NDArray[np.float64]) -> NDArray[np.float64]:
        """(T, C) per-frame posteriors: each block's repeated over its frames."""
        blocks = self.hmm.posteriors(self.segmenter.block_scores(log_scores))
        return np.repeat(blocks, self.segmenter.settings.downsample, axis=0)[:len(log_scores)]


def fit_block_hmm(videos: Sequence[ScoredVideo], segmenter: Segmenter) -> BlockHMM:
    """Rung 3 fitted on ``videos`` (the ones ``segmenter`` was fitted on): block-to-block counts,
    grid ``K w_frame_grid`` and ``K``."""
    settings, size = segmenter.settings, segmenter.settings.downsample
    emissions = [segmenter.block_scores(v.log_scores) for v in videos]
    truth = [block_labels(v.truth, size) for v in videos]
    hmm = fit_counted_hmm(emissions, truth, len(segmenter.labels), segmenter.background,
                          [size * w for w in settings.w_frame_grid], float(size), settings.transition_smoothing)
    return BlockHMM(hmm, segmenter)


def hmmlearn_model(num_classes: int):
    """An hmmlearn HMM whose emission log-likelihoods are its input (scaled scores)."""
    try:
        from hmmlearn.base import BaseHMM
    except ImportError:
        raise FactorasmError("the HMM baseline needs hmmlearn: pip install 'factorasm[baselines]' "
                             "(or leave it out: --methods argmax,semi-markov)") from None

    class ScoreEmissionHMM(BaseHMM):
        def _compute_log_likelihood(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
            return X

    model = ScoreEmissionHMM(n_components=num_classes, implementation="log")
    model.n_features = num_classes
    return model
