"""One fold of ``factorasm segment``: fit the methods of the baseline ladder on the training
videos, decode the test videos, and calibrate each method's per-frame marginals.

:func:`run_fold` is what a worker runs; everything it fits comes from the fold's training videos
(taken in name order), and of a test video it reads the scores alone until the metrics and the
calibration bins are taken.

**Marginals and their temperature.** Every method but the ``true-boundaries`` diagnostic gives
per-frame posterior marginals (T, C): ``argmax`` the classifier's own softmax, the HMM rungs
their forward-backward posteriors, the semi-Markov rungs the CRF's block marginals, each block's
repeated over its frames. A temperature per method is fitted on the training videos (at most
``learn_videos`` of them, the seeded choice the segmenter's CLL uses;
:func:`~factorasm.evaluation.calibration.fit_temperature`); the test videos' reliability bins
are kept before and after it (:class:`~factorasm.evaluation.calibration.ReliabilityBins`), and
the tempered marginals are what a run writes.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from factorasm.data.readers.scores import ScoredDataset, ScoredVideo
from factorasm.errors import FactorasmError
from factorasm.evaluation.calibration import ReliabilityBins, fit_temperature, tempered
from factorasm.pipelines.baselines import argmax_labels, classifier_marginals, fit_block_hmm, fit_frame_hmm
from factorasm.pipelines.segmenter import Segmenter, SegmenterSettings, fit_segmenter, learning_videos
from factorasm.pipelines.selection import SettingsGrid, select_settings
from factorasm.segmental import labels_to_segments

METHODS = ("argmax", "hmm", "hmm-blocks", "semi-markov-uniform", "semi-markov", "true-boundaries")
"""The baseline ladder, each rung given everything the rung before it has, every fitted quantity
from the fold's training videos only:

1. ``argmax``: the classifier's top-1 per frame;
2. ``hmm``: an HMM on the raw frames (:func:`~factorasm.pipelines.baselines.fit_frame_hmm`);
3. ``hmm-blocks``: an HMM on the semi-Markov segmenter's own inputs, its block means plus its
   learned per-class bias, with a tuned weight (:func:`~factorasm.pipelines.baselines.fit_block_hmm`);
4. ``semi-markov-uniform``: the semi-Markov segmenter with uniform durations (segment-level
   transitions only; its bias learned by its own CLL);
5. ``semi-markov``: the segmenter with the fitted duration model (the default).

``true-boundaries`` is a diagnostic, not a rung and not a bound: it reads the test video's true
segment boundaries and labels each segment with the class of the highest summed score, with no
bias and no transitions, i.e. what the classifier's raw evidence gives when the segmentation is
known; a segmenter with a learned bias and transitions can beat it."""
DEFAULT_METHODS = METHODS[:5]
Marginals = Callable[[NDArray[np.float64]], NDArray[np.float64]]


class SegmentRunError(FactorasmError):
    """A segmentation run that cannot start or finish; the message says why."""


@dataclasses.dataclass(frozen=True)
class _Fitted:
    """One method fitted on a fold: its labels and raw marginals of (T, C) log-scores, its
    marginals' temperature (``None``: fit it here) and what to record of it."""

    predict: Callable[[NDArray[np.float64]], NDArray[np.intp]]
    marginals: Marginals
    temperature: float | None
    record: object


def run_fold(dataset: ScoredDataset, test: Sequence[int], settings: SegmenterSettings,
             methods: Sequence[str], selection: SettingsGrid | None = None) -> dict[str, object]:
    """Fit ``methods`` on every video of ``dataset`` but ``test`` (taken in name order, so that no
    fit depends on the order a reader lists the videos in), with the settings chosen from
    ``selection`` by nested cross-validation on those videos where given
    (:func:`~factorasm.pipelines.selection.select_settings`; every rung then uses them), and
    predict the ``test`` ones:
    ``{"fitted": {...}, "predictions": {method: [(T_v,) labels per test video]}, "marginals":
    {method: [(T_v, C) tempered marginals]}, "calibration": {method: {"temperature", "before",
    "after"}}, "seconds": {...}}`` (module docstring)."""
    training = sorted((v for k, v in enumerate(dataset.videos) if k not in set(test)), key=lambda v: v.name)
    tested = [dataset.videos[k] for k in test]
    result: dict[str, dict] = {"fitted": {}, "predictions": {}, "marginals": {}, "calibration": {}, "seconds": {}}
    if selection is not None:
        start = time.perf_counter()
        chosen = select_settings(training, dataset.labels, dataset.background, settings, selection)
        settings = chosen.settings
        result["fitted"]["selection"] = chosen.to_json()
        result["seconds"]["selection"] = time.perf_counter() - start
    segmenters: dict[str, Segmenter] = {}
    for method in sorted(methods, key=lambda m: m != "semi-markov"):  # rung 3 decodes rung 5's inputs
        start = time.perf_counter()
        if method == "true-boundaries":
            result["predictions"][method] = [true_boundary_labels(v) for v in tested]
        else:
            fitted = _fit_method(method, training, dataset, settings, segmenters)
            if fitted.record is not None:
                result["fitted"][method] = fitted.record
            result["predictions"][method] = [fitted.predict(v.log_scores) for v in tested]
            result["calibration"][method], result["marginals"][method] = _calibrated(fitted, training, tested, settings)
        result["seconds"][method] = time.perf_counter() - start
    result["predictions"] = {m: result["predictions"][m] for m in methods}
    return result


def _fit_method(method: str, training: list[ScoredVideo], dataset: ScoredDataset, settings: SegmenterSettings,
                segmenters: dict[str, Segmenter]) -> _Fitted:
    """``method`` fitted on ``training``; ``segmenters`` caches the fold's semi-Markov fits."""
    if method == "argmax":
        return _Fitted(argmax_labels, classifier_marginals, None, None)
    if method == "hmm":
        frame_hmm = fit_frame_hmm(training, len(dataset.labels), dataset.background, settings)
        return _Fitted(frame_hmm.predict, frame_hmm.marginals, None, {"weight": frame_hmm.hmm.weight})
    if method == "hmm-blocks":
        if "semi-markov" not in segmenters:
            segmenters["semi-markov"] = fit_segmenter(training, dataset.labels, dataset.background, settings)
        block_hmm = fit_block_hmm(training, segmenters["semi-markov"])
        return _Fitted(block_hmm.predict, block_hmm.marginals, None,
                       {"weight": block_hmm.hmm.weight, "w_frame": block_hmm.hmm.weight / settings.downsample,
                        "bias": "the semi-markov segmenter's"})
    rung = settings if method == "semi-markov" else dataclasses.replace(settings, durations="uniform")
    segmenter = segmenters.get(method) or fit_segmenter(training, dataset.labels, dataset.background, rung)
    segmenters[method] = segmenter
    return _Fitted(segmenter.predict, lambda x: segmenter.marginals(x, calibrated=False), segmenter.temperature,
                   describe(segmenter))


def _calibrated(fitted: _Fitted, training: list[ScoredVideo], tested: list[ScoredVideo],
                settings: SegmenterSettings) -> tuple[dict[str, object], list[NDArray[np.float32]]]:
    """The method's temperature (fitted on the seeded choice of training videos unless it has
    one), the test videos' reliability bins before and after it, and their tempered marginals."""
    temperature = fitted.temperature
    if temperature is None:
        chosen = [training[k] for k in learning_videos(len(training), settings)]
        temperature = fit_temperature([fitted.marginals(v.log_scores) for v in chosen], [v.truth for v in chosen])
    before, after, written = tempered_marginals(fitted.marginals, temperature, tested)
    return {"temperature": temperature, "before": before.to_json(), "after": after.to_json()}, written


def tempered_marginals(raw_marginals: Marginals, temperature: float, videos: Sequence[ScoredVideo]
                       ) -> tuple[ReliabilityBins, ReliabilityBins, list[NDArray[np.float32]]]:
    """Each video's (T, C) marginals at ``temperature`` (float32), and the labelled videos'
    reliability bins before and after it."""
    before, after, written = ReliabilityBins.empty(), ReliabilityBins.empty(), []
    for video in videos:
        raw = raw_marginals(video.log_scores)
        calibrated = tempered(raw, temperature)
        written.append(calibrated.astype(np.float32))
        if video.truth is not None:
            before, after = before + ReliabilityBins.of(raw, video.truth), after + ReliabilityBins.of(calibrated, video.truth)
    return before, after, written


def true_boundary_labels(video: ScoredVideo) -> NDArray[np.intp]:
    """(T,): each true segment labelled with the class of its highest summed log-score (the
    ``true-boundaries`` diagnostic of :data:`METHODS`)."""
    if video.truth is None:
        raise SegmentRunError(f"video {video.name!r}: true-boundaries needs its labels")
    predicted = np.empty_like(video.truth)
    for segment in labels_to_segments(video.truth):
        frames = slice(segment.start, segment.end + 1)
        predicted[frames] = int(np.argmax(video.log_scores[frames].sum(axis=0)))
    return predicted


def describe(segmenter: Segmenter) -> dict[str, object]:
    """What a fitted segmenter chose, JSON-ready."""
    return {"duration_family": segmenter.duration_family, "w_obs": segmenter.crf.w_obs, "w_seq": segmenter.crf.w_seq,
            "w_dur": segmenter.crf.w_dur, "bias": segmenter.bias.tolist(), **segmenter.fitted}
