"""Known-segment fusion: the paper's blocks protocol (Jones et al., Sec. V-B) as one model.

With the segment boundaries known (ground-truth segments and keyframes: "sequential
classification"), a video is a sequence of M segments. Each observation factor gives its
evidence as (M, C) arrays ``phi_k`` over the corpus candidates (the IMU factor summed over the
classifier samples inside each segment; the image factors at each segment's keyframe), and the
fused score of a labelling ``y`` is

    sum_m sum_k w_k phi_k[m, y_m] + w_seq [log pi_start(y_1) + sum_m log A(y_m-1, y_m) + log pi_end(y_M)]

the library's semi-Markov CRF (:class:`~factorasm.segmental.SemiMarkovCRF`) with one frame per
segment and segments of length one, so consecutive segments take different states, as the
labels do (each segment is the interval between two actions). Without the sequence model (the
ablation's rows without SEQ) each segment takes its own best state.

Everything a fold uses is fitted on its training videos only (:func:`fit_fusion`):

- **vocabulary** (:func:`fold_columns`): the states the training labels pass through (the
  paper's closed vocabulary; a test state never seen in training cannot be predicted), the
  most frequent first;
- **transitions and start/end priors**: counted over the training segment sequences with
  additive smoothing ``a`` over every pair of vocabulary states, ``a`` from :data:`SMOOTHING_GRID`
  by the leave-one-training-video-out likelihood of the training videos' own sequences (a
  counted model scores its own training moves as if every one were common);
- **the weights** ``w_k`` and ``w_seq``: the maximum conditional log-likelihood of the training
  labels, ``sum_n log p(y_n | x_n)``, with L-BFGS on ``log w`` (so ``w > 0``; a term listed in
  ``signed`` keeps its sign free), each ``phi_k`` divided by its spread over the training
  segments first (a conditioning of the optimiser only). Each training video is scored under
  transitions counted on the *other* training videos (cross-fitting): counted with itself
  every one of its moves is attested, the test video's often are not (most of the blocks'
  states occur in one or two videos), and ``w_seq`` fitted in-sample would trust the
  transitions far more than a test video can.

Exact ties go to the lowest column: the state the training videos show most often, then the
lowest candidate index. Ties are common: the IMU factor sees only each state's partition of the
blocks into rigid bodies, so every state of one partition scores alike, and without a sequence
model the training frequency is then the only thing that can tell them apart.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence, Sized
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from factorasm.errors import FactorConfigError
from factorasm.evaluation.actions import assembly_and_action_report
from factorasm.pipelines.protocol import FoldResult
from factorasm.segmental import SemiMarkovCRF, fit_crf
from factorasm.segmental.chain import ChainBatch

Array = NDArray[np.float64]
SMOOTHING_GRID = (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)
"""Additive transition smoothing tried per fold (module docstring)."""
MAX_STEPS = 100
"""L-BFGS iterations of the weight fit."""


class ActionLabels(Protocol):
    """What labels the steps between candidate states: its ``states`` (C of them) and
    ``frame_labels``, the (T,) action labels of a (T,) state labelling."""

    states: Sized

    def frame_labels(self, state_labels: NDArray[np.intp]) -> NDArray[np.int64]: ...


class LabelledVideo(Protocol):
    """A test video as :func:`fold_results` reads it: ``name``, ``truth`` (N,) and ``times`` (N,)."""

    name: str
    truth: NDArray[np.intp]
    times: Array


@dataclass(frozen=True)
class SegmentVideo:
    """A video cut at its known segments: ``truth`` (M,) candidate indices, ``features``
    ``{term: (M, C) float64}`` over all C candidates, the segments' keyframe ``times`` (M,)
    in seconds."""

    name: str
    truth: NDArray[np.intp]
    features: dict[str, Array]
    times: Array

    def __post_init__(self) -> None:
        for term, values in self.features.items():
            if values.ndim != 2 or values.shape[0] != len(self.truth):
                raise FactorConfigError(f"video {self.name}: term {term!r} has shape {values.shape}, want "
                                        f"({len(self.truth)}, C), one row per segment")
            if not np.isfinite(values).all():
                row, column = np.argwhere(~np.isfinite(values))[0]
                raise FactorConfigError(f"video {self.name}: term {term!r} is {values[row, column]} at segment "
                                        f"{row}, candidate {column}; segment evidence must be finite")


@dataclass(frozen=True)
class FusionSettings:
    """Which ``terms`` a cell fuses, ``signed`` those of them whose weight may take either sign,
    and whether the sequence model decodes (``False``: each segment its own best state)."""

    terms: tuple[str, ...]
    sequence_model: bool = True
    signed: tuple[str, ...] = ()
    smoothing_grid: tuple[float, ...] = SMOOTHING_GRID

    def __post_init__(self) -> None:
        if not self.terms:
            raise FactorConfigError("a fusion needs at least one term", "terms")
        stray = sorted(set(self.signed) - set(self.terms))
        if stray:
            raise FactorConfigError(f"signed term {stray[0]!r} is not one of the fused terms {list(self.terms)}", "signed")
        if not self.smoothing_grid or any(not np.isfinite(a) or a <= 0 for a in self.smoothing_grid):
            raise FactorConfigError(f"smoothing_grid must list values > 0, got {list(self.smoothing_grid)}",
                                    "smoothing_grid")


@dataclass(frozen=True)
class FittedFusion:
    """What a fold learned: ``columns`` (V,) candidate indices, ``weights`` per term, and the
    sequence model over the columns (``None``: segments decoded one by one) with its
    ``smoothing``."""

    columns: NDArray[np.intp]
    weights: dict[str, float]
    crf: SemiMarkovCRF | None
    smoothing: float | None = None

    def scores(self, video: SegmentVideo) -> Array:
        """(M, V) the fused segment scores over the columns."""
        return sum(w * video.features[term][:, self.columns] for term, w in self.weights.items())

    def decode(self, video: SegmentVideo) -> NDArray[np.intp]:
        """(M,) the predicted candidate index of each segment."""
        scores = self.scores(video)
        positions = self.crf.decode(scores) if self.crf is not None else scores.argmax(axis=1)
        return self.columns[positions]

    def parameters(self) -> dict[str, float]:
        """The fitted values as a report lists them."""
        values = {f"w_{term}": w for term, w in self.weights.items()}
        if self.crf is not None:
            values.update(w_seq=self.crf.w_seq, smoothing=float(self.smoothing))
        return values


def fit_fusion(training: Sequence[SegmentVideo], settings: FusionSettings, start: Mapping[str, float] | None = None
               ) -> FittedFusion:
    """Fit a fold on ``training`` (module docstring); ``start`` the weights to start from
    (default 1 on each term divided by its spread)."""
    if not training:
        raise FactorConfigError("a fold needs training videos")
    missing = [t for t in settings.terms if t not in training[0].features]
    if missing:
        raise FactorConfigError(f"the videos carry no term {missing[0]!r}; they carry {', '.join(training[0].features)}")
    columns = fold_columns(training)
    position = np.full(max(int(columns.max()) + 1, 1), -1, dtype=np.intp)
    position[columns] = np.arange(len(columns))
    labels = [position[v.truth] for v in training]
    features = [np.stack([v.features[t][:, columns] for t in settings.terms]) for v in training]  # (K, M, V) each
    spread = _spread(features)
    scaled = [f / spread[:, None, None] for f in features]
    initial = _initial_theta(settings, spread, start)
    if not settings.sequence_model:
        theta = _fit_independent(scaled, labels, initial, settings)
        return FittedFusion(columns, _weights(theta, spread, settings), None, None)
    counts = [SegmentCounts.of(y, len(columns)) for y in labels]
    smoothing = choose_smoothing(counts, labels, settings.smoothing_grid)
    total = sum(counts[1:], counts[0])
    crossfitted = [(total - own).log_probs(smoothing) for own in counts]
    theta, w_seq = _fit_chain(scaled, labels, crossfitted, initial, settings)
    crf = _chain(labels, len(columns), smoothing).with_weights(w_seq=w_seq)
    return FittedFusion(columns, _weights(theta, spread, settings), crf, smoothing)


def fold_columns(training: Sequence[SegmentVideo]) -> NDArray[np.intp]:
    """(V,) the candidates the training labels pass through, the most frequent (in segments)
    first, equals by candidate index: the order in which exact score ties are broken."""
    seen, counts = np.unique(np.concatenate([v.truth for v in training]), return_counts=True)
    return seen[np.lexsort((seen, -counts))].astype(np.intp)


def choose_smoothing(counts: Sequence[SegmentCounts], labels: Sequence[NDArray[np.intp]],
                     grid: Sequence[float]) -> float:
    """The value of ``grid`` under which each labelled sequence's start, moves and end are most
    likely when counted on the other sequences (the first of equals); ``counts`` are each
    sequence's own."""
    if len(labels) < 2:
        return float(grid[0])
    total = sum(counts[1:], counts[0])
    likelihood = [sum(_sequence_log_prob((total - own).log_probs(smoothing), y) for own, y in zip(counts, labels))
                  for smoothing in grid]
    return float(grid[int(np.argmax(likelihood))])


@dataclass(frozen=True)
class SegmentCounts:
    """Counts over segment sequences of V states: ``start`` and ``end`` (V,), ``moves`` (V, V)."""

    start: Array
    end: Array
    moves: Array

    @classmethod
    def of(cls, labels: NDArray[np.intp], num_states: int) -> SegmentCounts:
        """One sequence's counts (consecutive labels differ: one label per segment)."""
        start, end, moves = np.zeros(num_states), np.zeros(num_states), np.zeros((num_states, num_states))
        start[labels[0]] += 1
        end[labels[-1]] += 1
        np.add.at(moves, (labels[:-1], labels[1:]), 1.0)
        return cls(start, end, moves)

    def __add__(self, other: SegmentCounts) -> SegmentCounts:
        return SegmentCounts(self.start + other.start, self.end + other.end, self.moves + other.moves)

    def __sub__(self, other: SegmentCounts) -> SegmentCounts:
        return SegmentCounts(self.start - other.start, self.end - other.end, self.moves - other.moves)

    def log_probs(self, smoothing: float) -> tuple[Array, Array, Array]:
        """``(A, pi_start, pi_end)``: Lidstone-smoothed log-probabilities, ``A`` over the other
        V - 1 states (``-inf`` on the diagonal), the priors over all V; the values of
        :func:`~factorasm.segmental.fit_crf` on the same sequences (tested)."""
        size = len(self.start)
        moves = np.where(np.eye(size, dtype=bool), 0.0, self.moves + smoothing)
        with np.errstate(divide="ignore"):
            transitions = np.log(moves) - np.log(moves.sum(axis=1, keepdims=True))

        def prior(counts: Array) -> Array:
            return np.log(counts + smoothing) - np.log(counts.sum() + smoothing * size)

        return transitions, prior(self.start), prior(self.end)


def run_known_fold(tests: Sequence[SegmentVideo], training: Sequence[SegmentVideo], settings: FusionSettings,
                   actions: ActionLabels, start: Mapping[str, float] | None = None) -> list[FoldResult]:
    """Fit on ``training`` (:func:`fit_fusion`) and decode each of ``tests``; ``actions`` labels
    the steps between the C candidates the videos' truth indexes (``len(actions.states)`` is C).
    Each result's ``w_obs`` is 1 (the term weights are in its ``parameters``)."""
    began = time.perf_counter()
    fitted = fit_fusion(training, settings, start)
    return fold_results(tests, fitted.decode, fitted.columns, fitted.parameters(), actions,
                        time.perf_counter() - began)


def fold_results(tests: Sequence[LabelledVideo], decode, columns: NDArray[np.intp],  # noqa: ANN001 - video -> labels
                 parameters: dict[str, float], actions: ActionLabels, fit_seconds: float) -> list[FoldResult]:
    """Each test video decoded by ``decode`` (its labels over ``truth``'s positions), scored
    against its truth, with the fold's vocabulary ``columns`` and fitted ``parameters``."""
    inside = np.zeros(len(actions.states), dtype=bool)
    inside[columns] = True
    results = []
    for test in tests:
        clock = time.perf_counter()
        predicted = decode(test)
        results.append(FoldResult(
            video=test.name, predicted=predicted, truth=test.truth, times=test.times,
            metrics=assembly_and_action_report(predicted, test.truth, actions),
            out_of_vocabulary=float(np.mean(~inside[test.truth])), vocabulary_size=len(columns),
            parameters=parameters, w_obs=1.0, seconds=fit_seconds + time.perf_counter() - clock))
    return results


def _chain(labels: Sequence[NDArray[np.intp]], num_states: int, smoothing: float) -> SemiMarkovCRF:
    """Smoothed counts over segment sequences: one frame per segment, segments of length one."""
    return fit_crf(labels, num_states, max_duration=1, transition_smoothing=smoothing, durations=None,
                   start="counted", end="counted")


def _sequence_log_prob(chain: tuple[Array, Array, Array], labels: NDArray[np.intp]) -> float:
    """``log pi_start(y_1) + sum log A(y_m-1, y_m) + log pi_end(y_M)`` under ``(A, pi_start, pi_end)``."""
    transitions, start, end = chain
    return float(start[labels[0]] + transitions[labels[:-1], labels[1:]].sum() + end[labels[-1]])


def _spread(features: Sequence[Array]) -> Array:
    """(K,) per term the standard deviation over the training segments and columns of its
    evidence less each segment's best (1 where a term does not vary)."""
    centred = np.concatenate([(f - f.max(axis=2, keepdims=True)).reshape(f.shape[0], -1) for f in features], axis=1)
    spread = centred.std(axis=1)
    return np.where(spread > 0, spread, 1.0)


def _weights(theta: Array, spread: Array, settings: FusionSettings) -> dict[str, float]:
    """The weights on the unscaled terms from the optimiser's ``theta``."""
    values = [t if term in settings.signed else np.exp(t) for t, term in zip(theta, settings.terms)]
    return {term: float(v / s) for term, v, s in zip(settings.terms, values, spread)}


def _term_weights(theta: torch.Tensor, settings: FusionSettings) -> torch.Tensor:
    signed = torch.tensor([t in settings.signed for t in settings.terms])
    return torch.where(signed, theta, torch.exp(theta))


def _fit_independent(features: Sequence[Array], labels: Sequence[NDArray[np.intp]], initial: Array,
                     settings: FusionSettings) -> Array:
    """``theta`` maximising ``sum_m [x[m, y_m] - logsumexp_s x[m, s]]`` over every training segment."""
    stacked = torch.as_tensor(np.concatenate(features, axis=1))  # (K, sum M, V)
    truth = torch.as_tensor(np.concatenate(labels))
    theta = torch.tensor(initial, dtype=torch.float64, requires_grad=True)

    path = stacked[:, torch.arange(len(truth)), truth].sum(dim=1)  # (K,)

    def objective() -> torch.Tensor:
        w = _term_weights(theta, settings)
        return w @ path - torch.logsumexp(torch.einsum("k,kmv->mv", w, stacked), dim=1).sum()

    return _maximise(theta, objective)


def _fit_chain(features: Sequence[Array], labels: Sequence[NDArray[np.intp]], chains: Sequence[tuple[Array, Array, Array]],
               initial: Array, settings: FusionSettings) -> tuple[Array, float]:
    """``theta`` and ``w_seq`` maximising the chain's CLL, each video under its own cross-fitted chain."""
    batch = ChainBatch.create([f.shape[1] for f in features], chains)
    padded = np.zeros((len(features), features[0].shape[0], batch.lengths.max(), features[0].shape[2]))
    for n, f in enumerate(features):
        padded[n, :, :f.shape[1]] = f
    padded = torch.as_tensor(padded)  # (B, K, M_max, V)
    path = torch.as_tensor(sum(f[:, np.arange(len(y)), y].sum(axis=1) for f, y in zip(features, labels)))  # (K,)
    sequence = sum(_sequence_log_prob(chain, y) for chain, y in zip(chains, labels))
    theta = torch.tensor(np.append(initial, 0.0), dtype=torch.float64, requires_grad=True)

    def objective() -> torch.Tensor:
        w, w_seq = _term_weights(theta[:-1], settings), torch.exp(theta[-1])
        scores = torch.einsum("k,bkmv->bmv", w, padded)
        return w @ path + w_seq * sequence - batch.log_partition(scores, w_seq).sum()

    solved = _maximise(theta, objective)
    return solved[:-1], float(np.exp(solved[-1]))


def _initial_theta(settings: FusionSettings, spread: Array, start: Mapping[str, float] | None) -> Array:
    """``theta`` at the starting weights on the scaled terms: ``start`` (weights on the unscaled
    terms) times the spread, by default 1 (0 for a signed term); log for the positive terms."""
    theta = []
    for term, scale in zip(settings.terms, spread):
        default = 0.0 if term in settings.signed else 1.0
        value = (start or {}).get(term, default / scale) * scale
        if term not in settings.signed and not value > 0:
            raise FactorConfigError(f"the starting weight of {term!r} must be > 0, got {value / scale}", term)
        theta.append(value if term in settings.signed else np.log(value))
    return np.array(theta, dtype=np.float64)


def _maximise(theta: torch.Tensor, objective) -> Array:  # noqa: ANN001 - a torch closure
    """L-BFGS (strong Wolfe) on ``-objective()`` from ``theta``; the solution."""
    optimiser = torch.optim.LBFGS([theta], max_iter=MAX_STEPS, tolerance_change=1e-9, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        optimiser.zero_grad()
        loss = -objective()
        loss.backward()
        return loss

    optimiser.step(closure)
    return theta.detach().numpy().copy()
