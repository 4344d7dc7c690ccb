"""A semi-Markov segmenter over a framewise classifier's scores: fit on labelled videos, save,
load, and segment videos nobody labelled.

It has the estimators' shape (:mod:`factorasm.pipelines`): :func:`fit_segmenter` returns a
frozen :class:`Segmenter`, whose :meth:`~Segmenter.predict` segments a (T, C) array of
log-scores and :meth:`~Segmenter.save` writes it; :func:`load_segmenter` (or
:func:`factorasm.pipelines.load`, for any kind) reads it back.

Given per-frame log-scores ``x[t, c]`` of ``C`` classes (:mod:`factorasm.data.readers.scores`), the
segmenter decodes the semi-Markov CRF of :mod:`factorasm.segmental` over blocks of ``K``
frames (``K = downsample``):

    x_K[u, c] = mean_{t in block u} max(x[t, c], floor)  +  b[c]

with the CRF's observation weight ``w_obs = K * w_frame`` for a per-FRAME observation weight
``w_frame`` (so a block weighs what its frames weigh; not the segment-level ``w_obs`` that
:class:`~factorasm.pipelines.protocol.FoldSettings` grids for assembly pipelines), and expands
the decoded block labels back to frames. Everything is fitted on the training videos only
(:func:`fit_segmenter`):

1. transitions, start and end priors counted over segments with Lidstone smoothing, and
   ``max_duration`` twice the longest training segment (:func:`~factorasm.segmental.fit_crf`);
2. the duration family (:data:`~factorasm.segmental.DURATION_FAMILIES`) of the highest held-out
   log-likelihood of segment lengths, over ``duration_folds`` splits of the training videos;
3. the per-class bias ``b`` (the classifier's class priors recalibrated to these data) and
   ``w_dur`` by maximising the conditional log-likelihood (:func:`~factorasm.segmental.learning.fit_weights`,
   L-BFGS with exact posterior gradients, L2 ``l2`` on ``b`` and on the log of each learned
   weight), at the median per-frame weight of the grid, on at most ``learn_videos`` training
   videos (a seeded choice);
4. ``w_frame`` from ``w_frame_grid`` (default :data:`W_FRAME_GRID`) by the training videos'
   segmentation score (the mean of the per-video edit score and the pooled F1@50, background
   excluded) under Viterbi decoding; or, with ``learn_w_obs``, the CRF's ``w_obs`` by the CLL
   of step 3 together with ``b`` and ``w_dur``;
5. a temperature for the per-frame posterior marginals (:meth:`Segmenter.marginals`), by the
   negative log-likelihood of the true frame labels on the videos of step 3
   (:func:`~factorasm.evaluation.calibration.fit_temperature`); decoding does not use it.

Why ``w_frame`` is not learned by the CLL as well (``learn_w_obs`` does it, for comparison): a
framewise classifier's consecutive frames are far from independent, so the CLL is maximised by a
very small weight (the calibrated model trusts durations and transitions, not the repeated
evidence), whose Viterbi segmentation collapses to a few long segments. Measured on IKEA ASM's
ST-GCN outputs, 5 folds, 25-frame blocks: the CLL gives ``w_frame`` = 0.0013 to 0.0015 and edit
6.4, F1@50 1.8; the grid chooses 0.1 and gives edit 35.8, F1@50 25.8 (README).

A segmenter saves in the fitted-pipeline format (:mod:`~factorasm.pipelines.files`,
kind ``segmenter``): ``pipeline.json`` holds the class names, the background, the settings, the
chosen family and weights and the videos it was fitted on; ``arrays.npz`` the CRF and ``bias``.
Segmenters saved before issue 20 name the grid ``w_obs_grid`` and the fitted weight
``w_obs_per_frame`` (:data:`RENAMED`); they load under today's names.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from factorasm.data.readers.scores import ScoredVideo
from factorasm.errors import SegmentalInputError
from factorasm.evaluation.calibration import fit_temperature, tempered
from factorasm.evaluation.metrics import edit_score, pooled_f1_at_k
from factorasm.files import library_versions
from factorasm.pipelines.files import PipelineError, read_fitted, read_segmental, write_fitted
from factorasm.segmental import (
    DURATION_FAMILIES,
    SemiMarkovCRF,
    fit_crf,
    fit_duration_log_prob,
    labels_to_segments,
    marginals,
)
from factorasm.segmental.learning import fit_weights

Progress = Callable[[str], None]
DURATION_CHOICES = ("auto", *DURATION_FAMILIES, "uniform")
"""``auto``: the family of the best held-out likelihood; ``uniform``: no duration term."""
W_FRAME_GRID = (0.025, 0.05, 0.1, 0.2, 0.4)
"""Per-frame observation weights ``w_frame`` tried when fitting (module docstring, step 4)."""
KIND = "segmenter"
"""The kind a segmenter's ``pipeline.json`` names (:data:`~factorasm.pipelines.files.KINDS`)."""
RENAMED = {"w_obs_grid": "w_frame_grid", "w_obs_per_frame": "w_frame", "w_obs_objective": "w_frame_objective"}
"""Names of settings and fitted values in segmenters saved before issue 20, and today's names."""


@dataclass(frozen=True)
class SegmenterSettings:
    """What :func:`fit_segmenter` fits and how (module docstring); validated on construction."""

    downsample: int = 10
    durations: str = "auto"
    duration_folds: int = 5
    duration_smoothing: float = 0.1
    transition_smoothing: float = 0.01
    w_frame_grid: tuple[float, ...] = W_FRAME_GRID
    learn_bias: bool = True
    learn_w_obs: bool = False
    learn_videos: int = 30
    l2: float = 0.01
    max_steps: int = 20
    floor: float = -100.0
    seed: int = 0

    def __post_init__(self) -> None:
        checks = [
            ("downsample", isinstance(self.downsample, int) and self.downsample >= 1, "an integer >= 1 (frames per block)"),
            ("durations", self.durations in DURATION_CHOICES, f"one of {', '.join(DURATION_CHOICES)}"),
            ("duration_folds", isinstance(self.duration_folds, int) and self.duration_folds >= 2, "an integer >= 2"),
            ("duration_smoothing", np.isfinite(self.duration_smoothing) and self.duration_smoothing >= 0, "finite, >= 0"),
            ("transition_smoothing", np.isfinite(self.transition_smoothing) and self.transition_smoothing > 0,
             "finite, > 0 (a new video may make an unseen move)"),
            ("w_frame_grid", len(self.w_frame_grid) >= 1 and all(np.isfinite(w) and w > 0 for w in self.w_frame_grid),
             "one or more finite per-frame weights > 0"),
            ("learn_videos", isinstance(self.learn_videos, int) and self.learn_videos >= 1, "an integer >= 1"),
            ("l2", np.isfinite(self.l2) and self.l2 >= 0, "finite, >= 0"),
            ("max_steps", isinstance(self.max_steps, int) and self.max_steps >= 1, "an integer >= 1"),
            ("floor", np.isfinite(self.floor) and self.floor < 0, "a finite log-score < 0"),
        ]
        for name, valid, expected in checks:
            if not valid:
                raise SegmentalInputError(f"segmenter setting {name} = {getattr(self, name)!r}: must be {expected}")
        object.__setattr__(self, "w_frame_grid", tuple(sorted(float(w) for w in self.w_frame_grid)))

    @classmethod
    def from_saved(cls, saved: dict[str, object]) -> SegmenterSettings:
        """The settings a saved ``dataclasses.asdict`` of them describes, also under the names
        of segmenters and segment runs saved before issue 20 (:data:`RENAMED`)."""
        return cls(**_renamed(saved))

    @property
    def middle_weight(self) -> float:
        """The grid's median (the lower middle of an even grid): where learning starts."""
        return self.w_frame_grid[(len(self.w_frame_grid) - 1) // 2]


@dataclass(frozen=True)
class Segmenter:
    """A fitted segmenter (module docstring): ``crf`` over the ``labels`` (C,) at block rate
    (its ``w_obs`` is ``downsample * w_frame``), ``bias`` (C,) added to the block scores, what
    was chosen while fitting (``fitted``: ``w_frame``, ``w_frame_objective`` per grid value,
    the duration family's held-out log-likelihoods, the CLL history), and (where the caller
    says) the classifier and data folder it was fitted on."""

    labels: tuple[str, ...]
    background: int | None
    crf: SemiMarkovCRF
    bias: NDArray[np.float64]
    settings: SegmenterSettings
    duration_family: str
    trained_on: tuple[str, ...]
    fitted: dict[str, object] = field(default_factory=dict)
    classifier: str = ""
    data: str = ""
    versions: dict[str, str] = field(default_factory=library_versions)

    def block_scores(self, log_scores: NDArray[np.float64]) -> NDArray[np.float64]:
        """(ceil(T/K), C) biased block scores of a (T, C) array (module docstring)."""
        return block_means(check_scores(log_scores, len(self.labels)), self.settings.downsample,
                           self.settings.floor) + self.bias

    def predict(self, log_scores: NDArray[np.float64]) -> NDArray[np.intp]:
        """(T,) class indices of a (T, C) array of log-scores."""
        blocks = self.crf.decode(self.block_scores(log_scores))
        return expand(blocks, self.settings.downsample, len(log_scores))

    @property
    def temperature(self) -> float:
        """The fitted temperature of the marginals (step 5; 1 for segmenters saved before it)."""
        return float(self.fitted.get("temperature", 1.0))

    def marginals(self, log_scores: NDArray[np.float64], calibrated: bool = True) -> NDArray[np.float64]:
        """(T, C) posterior P(frame t is in class c) of a (T, C) array of log-scores: the CRF's
        block marginals repeated over each block's frames, at the fitted :attr:`temperature`
        (``calibrated``) or as the model gives them."""
        blocks = marginals(self.crf, self.block_scores(log_scores))
        frames = np.repeat(blocks, self.settings.downsample, axis=0)[:len(log_scores)]
        return tempered(frames, self.temperature) if calibrated else frames

    def save(self, path: str | Path, overwrite: bool = False) -> Path:
        """Write the segmenter to the folder ``path`` (module docstring), atomically. An existing
        folder is refused unless ``overwrite``, and a folder that is not a pipeline's always."""
        document = {
            "labels": list(self.labels), "background": self.background,
            "settings": dataclasses.asdict(self.settings), "duration_family": self.duration_family,
            "trained_on": list(self.trained_on), "fitted": self.fitted,
            "classifier": self.classifier, "data": self.data,
        }
        return write_fitted(path, KIND, document, self.crf, {"bias": self.bias}, self.versions, overwrite)


def check_scores(log_scores: NDArray[np.float64], num_classes: int) -> NDArray[np.float64]:
    """A (T, C) float64 array without NaN or +inf, else a :class:`SegmentalInputError` naming the row."""
    scores = np.asarray(log_scores, dtype=np.float64)
    if scores.ndim != 2 or scores.shape[1] != num_classes or not len(scores):
        raise SegmentalInputError(f"log-scores must be (T >= 1, C={num_classes}), got shape {scores.shape}")
    bad = np.isnan(scores) | np.isposinf(scores)
    if bad.any():
        row, column = np.argwhere(bad)[0]
        raise SegmentalInputError(f"log-scores row {row}, class {column}: {scores[row, column]} (NaN and +inf are refused)")
    return scores


def block_means(log_scores: NDArray[np.float64], size: int, floor: float) -> NDArray[np.float64]:
    """(ceil(T/size), C): the mean of ``max(x, floor)`` over each block of ``size`` frames (the
    last block may be shorter)."""
    starts = np.arange(0, len(log_scores), size)
    counts = np.diff(np.append(starts, len(log_scores)))
    return np.add.reduceat(np.maximum(log_scores, floor), starts, axis=0) / counts[:, None]


def block_labels(labels: NDArray[np.intp], size: int) -> NDArray[np.intp]:
    """(ceil(T/size),): the label of each block's first frame."""
    return np.asarray(labels)[::size]


def expand(block_values: NDArray[np.intp], size: int, num_frames: int) -> NDArray[np.intp]:
    """(num_frames,): each block's label repeated over its frames."""
    return np.repeat(np.asarray(block_values), size)[:num_frames]


def segmentation_objective(predicted: Sequence[NDArray[np.intp]], truth: Sequence[NDArray[np.intp]],
                           background: int | None) -> float:
    """The mean of the per-video edit score and the pooled F1@50 (both in [0, 100])."""
    edit = float(np.mean([edit_score(p, t, background) for p, t in zip(predicted, truth)]))
    return (edit + pooled_f1_at_k(list(predicted), list(truth), 50, background)) / 2


def fit_segmenter(videos: Sequence[ScoredVideo], labels: Sequence[str], background: int | None,
                  settings: SegmenterSettings | None = None, progress: Progress = lambda message: None) -> Segmenter:
    """Fit on ``videos`` (all labelled; module docstring, steps 1-4). Reads nothing else."""
    settings = settings or SegmenterSettings()
    num_classes = len(labels)
    unlabelled = [v.name for v in videos if v.truth is None]
    if not videos:
        raise SegmentalInputError("fitting needs at least one labelled video; none was given")
    if unlabelled:
        raise SegmentalInputError(f"fitting needs labelled videos; {', '.join(unlabelled)} "
                                  f"{'has' if len(unlabelled) == 1 else 'have'} no labels")
    size = settings.downsample
    scores = [block_means(check_scores(v.log_scores, num_classes), size, settings.floor) for v in videos]
    truth = [block_labels(v.truth, size) for v in videos]
    family, family_scores = choose_duration_family(truth, num_classes, settings)
    middle = settings.middle_weight
    crf = fit_crf(truth, num_classes, durations=None if family == "uniform" else family, duration_smoothing=settings.duration_smoothing,
                  transition_smoothing=settings.transition_smoothing, start="counted", end="counted",
                  w_obs=middle * size)
    progress(f"durations: {family} (held-out log-likelihood per family: "
             + ", ".join(f"{k} {v if v is None else round(v, 1)}" for k, v in family_scores.items()) + ")")
    crf, bias, history = _learn_bias_and_durations(crf, scores, truth, settings)
    fitted: dict[str, object] = {"duration_log_likelihood": family_scores, "cll_history": history}
    names = tuple(v.name for v in videos)
    if settings.learn_w_obs:
        progress(f"w_frame {crf.w_obs / size:g} (learned by the CLL)")
        segmenter = Segmenter(tuple(labels), background, crf, bias, settings, family, names,
                              {**fitted, "w_frame": crf.w_obs / size})
        return _with_temperature(segmenter, videos, progress)
    choice = {}
    for weight in settings.w_frame_grid:
        model = crf.with_weights(w_obs=weight * size)
        choice[weight] = segmentation_objective(_decode_all(model, [x + bias for x in scores]), truth, background)
    best = max(settings.w_frame_grid, key=lambda w: (choice[w], -abs(w - middle)))
    progress(f"w_frame {best:g} (training objective per grid value: "
             + ", ".join(f"{k:g} {v:.1f}" for k, v in choice.items()) + ")")
    fitted.update({"w_frame_objective": {repr(k): v for k, v in choice.items()}, "w_frame": best})
    segmenter = Segmenter(tuple(labels), background, crf.with_weights(w_obs=best * size), bias, settings, family,
                          names, fitted)
    return _with_temperature(segmenter, videos, progress)


def learning_videos(count: int, settings: SegmenterSettings) -> NDArray[np.intp]:
    """Positions (ascending) of the at most ``settings.learn_videos`` training videos, of
    ``count``, that the CLL learning and the temperatures use: a choice seeded by ``settings.seed``."""
    rng = np.random.default_rng(settings.seed)
    return np.sort(rng.choice(count, min(settings.learn_videos, count), replace=False))


def _with_temperature(segmenter: Segmenter, videos: Sequence[ScoredVideo], progress: Progress) -> Segmenter:
    """``segmenter`` with the temperature of step 5 in its ``fitted``."""
    chosen = [videos[k] for k in learning_videos(len(videos), segmenter.settings)]
    temperature = fit_temperature([segmenter.marginals(v.log_scores, calibrated=False) for v in chosen],
                                  [v.truth for v in chosen])
    progress(f"marginals' temperature {temperature:.3g}")
    return dataclasses.replace(segmenter, fitted={**segmenter.fitted, "temperature": temperature})


def choose_duration_family(truth: Sequence[NDArray[np.intp]], num_classes: int,
                           settings: SegmenterSettings) -> tuple[str, dict[str, float]]:
    """The family of the highest held-out log-likelihood of segment lengths (``settings.durations``
    if it names one): videos are split round-robin into ``duration_folds`` groups, each family
    fitted on the others and scored on each group's segments, ``max_duration`` twice the
    longest segment of all (the bound :func:`~factorasm.segmental.fit_crf` uses)."""
    lengths = [[(s.state, s.end - s.start + 1) for s in labels_to_segments(y)] for y in truth]
    bound = 2 * max(d for video in lengths for _, d in video)
    if settings.durations != "auto":
        return settings.durations, {}
    groups = min(settings.duration_folds, len(truth))
    if groups < 2:
        return "histogram", {}
    totals = {}
    for family in DURATION_FAMILIES:
        total = 0.0
        for group in range(groups):
            observed: list[list[int]] = [[] for _ in range(num_classes)]
            for index, video in enumerate(lengths):
                if index % groups != group:
                    for state, duration in video:
                        observed[state].append(duration)
            table = fit_duration_log_prob(observed, np.full(num_classes, bound), family, settings.duration_smoothing)
            total += sum(table[state, duration - 1] for index, video in enumerate(lengths) if index % groups == group
                         for state, duration in video)
        totals[family] = float(total)
    best = max(totals, key=totals.get)
    return best, {family: value if np.isfinite(value) else None for family, value in totals.items()}


def _learn_bias_and_durations(crf: SemiMarkovCRF, scores: list[NDArray[np.float64]], truth: list[NDArray[np.intp]],
                              settings: SegmenterSettings) -> tuple[SemiMarkovCRF, NDArray[np.float64], list[float]]:
    """Step 3 of the module docstring: the CRF with the learned ``w_dur``, the bias, the CLL history."""
    learn = ["w_obs"] * settings.learn_w_obs + ["w_dur"] * (crf.duration_log_prob is not None)
    bias = torch.zeros(crf.num_states, dtype=torch.float64, requires_grad=True)
    if not settings.learn_bias and not learn:
        return crf, bias.detach().numpy(), []
    chosen = learning_videos(len(scores), settings)
    tensors = [torch.as_tensor(scores[k]) for k in chosen]
    parameters = [bias] if settings.learn_bias else []
    result = fit_weights(crf, (lambda: [x + bias for x in tensors]) if settings.learn_bias else tensors,
                         [truth[k] for k in chosen], learn=learn, parameters=parameters, l2=settings.l2,
                         max_steps=settings.max_steps)
    return result.crf, bias.detach().numpy().copy(), [float(v) for v in result.history]


def _decode_all(crf: SemiMarkovCRF, scores: Sequence[NDArray[np.float64]]) -> list[NDArray[np.intp]]:
    """Viterbi labels of each (T_n, C) array, as one batch."""
    lengths = np.array([len(x) for x in scores], dtype=np.intp)
    batch = np.zeros((len(scores), lengths.max(), crf.num_states))
    for k, x in enumerate(scores):
        batch[k, :len(x)] = x
    return crf.decode(batch, lengths)


# ----------------------------------------------------------------------------------- on disk
def save_segmenter(segmenter: Segmenter, path: str | Path, overwrite: bool = False) -> Path:
    """:meth:`Segmenter.save`: write ``segmenter`` to the folder ``path``."""
    return segmenter.save(path, overwrite)


def load_segmenter(path: str | Path) -> Segmenter:
    """Read a segmenter written by :meth:`Segmenter.save` (or before issue 20, :data:`RENAMED`);
    a :class:`PipelineError` names the file of any problem."""
    return read_fitted(path, KIND, _from_document)


def _from_document(folder: Path, document: dict[str, object]) -> Segmenter:
    """The segmenter ``document`` (the folder's ``pipeline.json``) describes, with its arrays."""
    labels = tuple(str(name) for name in document["labels"])
    settings = SegmenterSettings.from_saved(document["settings"])
    crf, arrays = read_segmental(folder, document, len(labels))
    if crf is None or "bias" not in arrays or arrays["bias"].shape != (len(labels),):
        raise PipelineError(f"{folder / 'arrays.npz'}: no segmental model with a bias array of shape ({len(labels)},)")
    background = document["background"]
    if background is not None and not (isinstance(background, int) and 0 <= background < len(labels)):
        raise PipelineError(f"{folder / 'pipeline.json'}: background {background!r} is not a class index "
                            f"0..{len(labels) - 1}")
    return Segmenter(labels, background, crf, arrays["bias"].astype(np.float64), settings,
                     str(document["duration_family"]), tuple(document["trained_on"]), _renamed(document["fitted"]),
                     str(document["classifier"]), str(document["data"]), dict(document["versions"]))


def _renamed(saved: dict[str, object]) -> dict[str, object]:
    """``saved`` with the names of :data:`RENAMED` replaced by today's."""
    return {RENAMED.get(name, name): value for name, value in saved.items()}
