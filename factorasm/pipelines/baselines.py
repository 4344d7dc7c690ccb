"""The baselines ``factorasm segment`` runs beside the semi-Markov segmenter, on the same scores.

* :func:`argmax_labels`: the classifier's raw top-1 per frame.
* :class:`CountedHMM`: a first-order HMM decoded by hmmlearn (the maintained HMM library;
  ``pip install factorasm[baselines]``) with the classifier's log-scores as emissions scaled by a
  weight ``w``, ``log p(x_t | c) = w x[t, c]`` (the hybrid-HMM emission scale), and start and
  frame-to-frame transition probabilities counted over the training videos' frames with
  Lidstone smoothing, self-transitions included (so its durations are geometric). ``w`` comes
  from the same grid, with 1 (the scores as they are) added, and the same training objective as
  the segmenter's observation weight (:func:`~factorasm.pipelines.segmenter.segmentation_objective`),
  so the HMM gets the same tuning as the model it is compared with. Dividing the scores by the class priors (the
  hybrid's scaled likelihoods) is not used: on IKEA ASM it lowered every figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.data.readers.scores import ScoredVideo
from factorasm.errors import FactorasmError
from factorasm.pipelines.segmenter import SegmenterSettings, check_scores, segmentation_objective


def argmax_labels(log_scores: NDArray[np.float64]) -> NDArray[np.intp]:
    """(T,) the top-1 class of each frame of a (T, C) array."""
    return np.argmax(log_scores, axis=1).astype(np.intp)


@dataclass(frozen=True)
class CountedHMM:
    """``start`` (C,) and ``transitions`` (C, C) probabilities (rows: from) and the emission
    weight ``weight`` (module docstring)."""

    start: NDArray[np.float64]
    transitions: NDArray[np.float64]
    weight: float

    def predict(self, log_scores: NDArray[np.float64], floor: float) -> NDArray[np.intp]:
        """(T,) Viterbi labels by hmmlearn of a (T, C) array (scores below ``floor`` raised to it)."""
        model = hmmlearn_model(len(self.start))
        model.startprob_, model.transmat_ = self.start, self.transitions
        return model.decode(self.weight * np.maximum(log_scores, floor), algorithm="viterbi")[1].astype(np.intp)


def fit_counted_hmm(videos: Sequence[ScoredVideo], num_classes: int, background: int | None,
                    settings: SegmenterSettings) -> CountedHMM:
    """Count start and transition frequencies over ``videos`` (smoothing
    ``settings.transition_smoothing``) and choose the weight from ``settings.w_frame_grid`` and 1
    (ties: the one nearest 1)."""
    transitions = np.full((num_classes, num_classes), settings.transition_smoothing)
    start = np.full(num_classes, settings.transition_smoothing)
    for video in videos:
        np.add.at(transitions, (video.truth[:-1], video.truth[1:]), 1.0)
        start[video.truth[0]] += 1.0
    hmm = CountedHMM(start / start.sum(), transitions / transitions.sum(axis=1, keepdims=True), 1.0)
    scores = [check_scores(v.log_scores, num_classes) for v in videos]
    truth = [v.truth for v in videos]
    grid = sorted({*settings.w_frame_grid, 1.0})
    objective = {w: segmentation_objective([CountedHMM(hmm.start, hmm.transitions, w).predict(x, settings.floor)
                                            for x in scores], truth, background) for w in grid}
    best = max(grid, key=lambda w: (objective[w], -abs(np.log(w))))
    return CountedHMM(hmm.start, hmm.transitions, best)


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
