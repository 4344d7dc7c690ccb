"""Learning the CRF's weights, and any factor parameter given as a torch tensor.

Conditional log-likelihood (Lafferty et al., ICML 2001; Sarawagi & Cohen, NIPS 2004) of
labelled sequences,

    CLL = sum_n [ score(y_n | x_n) - log Z(x_n) ],

maximised with torch autograd. ``log Z`` is one :class:`torch.autograd.Function` around the
module's single numpy recursion: its backward pass is the exact gradient from the posteriors
(``d log Z / d x[t, s] = w_obs P(frame t in s)``, ``d log Z / d w`` = the posterior
expectation of the term ``w`` weighs; see :mod:`factorasm.segmental.posterior`), so memory stays
O(T * S) where differentiating an unrolled recursion would store O(T * D * S). The path
score is plain torch, so gradients reach whatever produced the scores: a factor whose
parameters are tensors is learned jointly with the weights. The CLL is concave in the weights
(the score is linear in them); they are optimised as ``w = exp(theta)`` to stay positive.

:func:`grid_search` is the alternative the paper used: try every combination of given weight
values and keep the best by CLL or by decoding accuracy on the training sequences.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
import torch
from numpy.typing import ArrayLike

from factorasm.errors import SegmentalInputError
from factorasm.segmental.posterior import Posterior
from factorasm.segmental.segments import labels_to_segments
from factorasm.segmental.semimarkov import SemiMarkovCRF

WEIGHT_NAMES = ("w_obs", "w_seq", "w_dur")
ScoreSource = Sequence[torch.Tensor | ArrayLike] | Callable[[], Sequence[torch.Tensor]]


class _LogPartition(torch.autograd.Function):
    """log Z for a (B, T, S) float64 batch and (3,) weights; exact gradients from the posteriors."""

    @staticmethod
    def forward(ctx, scores: torch.Tensor, weights: torch.Tensor, crf: SemiMarkovCRF,
                lengths: np.ndarray) -> torch.Tensor:
        model = crf.with_weights(*weights.detach().tolist())
        if not any(ctx.needs_input_grad[:2]):  # no gradient wanted: the forward pass alone
            return torch.as_tensor(np.atleast_1d(model.log_partition(scores.detach().numpy(), lengths)))
        posterior = Posterior(model, scores.detach().numpy(), lengths)
        ctx.save_for_backward(torch.from_numpy(model.w_obs * posterior.frames()),
                              torch.from_numpy(posterior.expected_terms()))
        return torch.from_numpy(posterior.log_partition.copy())

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        frames, expected = ctx.saved_tensors
        return grad[:, None, None] * frames, (grad[:, None] * expected).sum(dim=0), None, None


def _as_tensor(scores: torch.Tensor | ArrayLike) -> torch.Tensor:
    return scores if isinstance(scores, torch.Tensor) else torch.as_tensor(np.asarray(scores, dtype=np.float64))


def _pad(sequences: Sequence[torch.Tensor]) -> tuple[torch.Tensor, np.ndarray]:
    lengths = np.array([len(x) for x in sequences], dtype=np.intp)
    return torch.nn.utils.rnn.pad_sequence(list(sequences), batch_first=True), lengths


def log_partition(crf: SemiMarkovCRF, scores: Sequence[torch.Tensor | ArrayLike],
                  weights: torch.Tensor | None = None) -> torch.Tensor:
    """(N,) differentiable log Z of each (T_n, S) score tensor; ``weights`` (3,) default the CRF's."""
    tensors = [_as_tensor(x).double() for x in scores]
    padded, lengths = _pad(tensors)
    w = torch.tensor(crf.weights, dtype=torch.float64) if weights is None else weights
    return _LogPartition.apply(padded, w, crf, lengths)


def path_terms(crf: SemiMarkovCRF, scores: torch.Tensor, labels: ArrayLike, index: int = 0) -> tuple[torch.Tensor, float, float]:
    """The unweighted (observation, sequence, duration) terms of labelling ``labels`` of one
    (T, S) score tensor (the observation term differentiable). Raises where the model gives the
    labelling probability 0, naming sequence ``index`` and the culprit."""
    y = np.asarray(labels)
    if y.shape != (scores.shape[0],):
        raise SegmentalInputError(f"sequence {index}: labels have shape {y.shape}, scores {tuple(scores.shape)}")
    picked = scores[torch.arange(len(y)), torch.as_tensor(y)]
    if torch.isneginf(picked).any():
        frame = int(torch.nonzero(torch.isneginf(picked))[0])
        raise SegmentalInputError(f"sequence {index}: frame {frame} is labelled {y[frame]}, whose score is -inf")
    segments = labels_to_segments(y)
    dense = crf.transitions.to_dense()
    sequence = crf.start[segments[0].state] + crf.end[segments[-1].state] + sum(
        dense[a.state, b.state] for a, b in itertools.pairwise(segments))
    duration = 0.0
    for state, first, last in segments:
        if last - first + 1 > crf.max_duration[state]:
            raise SegmentalInputError(
                f"sequence {index}: segment {(state, first, last)} is longer than max_duration {crf.max_duration[state]}")
        if crf.duration_log_prob is not None:
            duration += crf.duration_log_prob[state, last - first]
    if not np.isfinite(sequence) or not np.isfinite(duration):
        raise SegmentalInputError(
            f"sequence {index}: the model gives its labels probability 0 (an unseen transition, "
            f"start, end or duration; fit with smoothing)")
    return picked.sum(), float(sequence), float(duration)


def conditional_log_likelihood(crf: SemiMarkovCRF, scores: Sequence[torch.Tensor | ArrayLike],
                               labels: Sequence[ArrayLike], weights: torch.Tensor | None = None) -> torch.Tensor:
    """sum_n score(y_n | x_n) - log Z(x_n), differentiable in ``weights`` (3,) and the scores."""
    tensors = [_as_tensor(x).double() for x in scores]
    if len(tensors) != len(labels):
        raise SegmentalInputError(f"{len(tensors)} score arrays for {len(labels)} label sequences")
    w = torch.tensor(crf.weights, dtype=torch.float64) if weights is None else weights
    total = -log_partition(crf, tensors, w).sum()
    for index, (x, y) in enumerate(zip(tensors, labels)):
        observation, sequence, duration = path_terms(crf, x, y, index)
        total = total + w[0] * observation + w[1] * sequence + w[2] * duration
    return total


class FitResult(NamedTuple):
    """The CRF with learned weights, the final CLL, and the CLL after each optimiser step."""

    crf: SemiMarkovCRF
    log_likelihood: float
    history: list[float]


def fit_weights(
    crf: SemiMarkovCRF, scores: ScoreSource, labels: Sequence[ArrayLike],
    learn: Sequence[str] | None = None, parameters: Sequence[torch.Tensor] = (),
    l2: float = 0.0, max_steps: int = 50, tolerance: float = 1e-7,
) -> FitResult:
    """Maximise the CLL over the weights named in ``learn`` (default ``w_obs``, ``w_seq``, and
    ``w_dur`` when the model has a duration table) and over ``parameters``, tensors that a
    ``scores`` callable uses to produce the score tensors (updated in place), with L-BFGS
    (strong Wolfe line search). ``l2`` penalises ``theta = log w`` and the parameters."""
    names = list(learn) if learn is not None else ["w_obs", "w_seq"] + (["w_dur"] if crf.duration_log_prob is not None else [])
    unknown = [n for n in names if n not in WEIGHT_NAMES]
    if unknown:
        raise SegmentalInputError(f"cannot learn {unknown}; choose from {', '.join(WEIGHT_NAMES)}")
    if not names and not parameters:
        raise SegmentalInputError("nothing to learn: name weights in `learn` or pass `parameters`")
    zero = [n for n in names if getattr(crf, n) <= 0]
    if zero:
        raise SegmentalInputError(f"{zero} start at 0; learning works on log w, so start them > 0")
    theta = torch.tensor([np.log(getattr(crf, n)) for n in names], dtype=torch.float64, requires_grad=True)
    fixed = torch.tensor(crf.weights, dtype=torch.float64)
    mask = torch.tensor([n in names for n in WEIGHT_NAMES])
    slots = torch.tensor([names.index(n) if n in names else 0 for n in WEIGHT_NAMES])
    produce = scores if callable(scores) else (lambda: scores)
    optimiser = torch.optim.LBFGS([theta, *parameters] if names else list(parameters), max_iter=max_steps,
                                  tolerance_change=tolerance, line_search_fn="strong_wolfe")
    history: list[float] = []

    def weights() -> torch.Tensor:
        return torch.where(mask, torch.exp(theta[slots]), fixed) if names else fixed

    def closure() -> torch.Tensor:
        optimiser.zero_grad()
        objective = -conditional_log_likelihood(crf, produce(), labels, weights())
        penalty = theta.square().sum() + sum(p.square().sum() for p in parameters)
        loss = objective + l2 * penalty
        loss.backward()
        history.append(-float(objective.detach()))
        return loss

    optimiser.step(closure)
    learned = crf.with_weights(*weights().detach().tolist())
    final = float(conditional_log_likelihood(learned, [_as_tensor(x).detach() for x in produce()], labels))
    return FitResult(learned, final, history)


class GridResult(NamedTuple):
    """The best CRF, its objective value, and every (weights, value) tried, in grid order."""

    crf: SemiMarkovCRF
    value: float
    table: list[tuple[dict[str, float], float]]


def grid_search(
    crf: SemiMarkovCRF, scores: Sequence[ArrayLike], labels: Sequence[ArrayLike],
    grid: Mapping[str, Sequence[float]],
    objective: str | Callable[[list[np.ndarray], list[np.ndarray]], float] = "cll",
) -> GridResult:
    """Try every combination of the weight values in ``grid`` (names from ``w_obs``, ``w_seq``,
    ``w_dur``); keep the highest ``objective``: ``"cll"``, ``"accuracy"`` (framewise, of Viterbi
    decoding, over all frames), or a callable of (predicted, true) label lists. Ties keep the
    first in grid order."""
    unknown = [n for n in grid if n not in WEIGHT_NAMES]
    if unknown or not grid:
        raise SegmentalInputError(f"grid names {unknown or 'nothing'}; choose from {', '.join(WEIGHT_NAMES)}")
    if isinstance(objective, str) and objective not in ("cll", "accuracy"):
        raise SegmentalInputError(f"unknown objective {objective!r}; choose 'cll', 'accuracy' or a callable")
    truth = [np.asarray(y) for y in labels]
    table = []
    for values in itertools.product(*grid.values()):
        candidate = crf.with_weights(**dict(zip(grid, values)))
        if objective == "cll":
            with torch.no_grad():
                value = float(conditional_log_likelihood(candidate, scores, truth))
        else:
            predicted = [candidate.decode(x) for x in scores]
            value = (float(np.mean(np.concatenate([p == y for p, y in zip(predicted, truth)])))
                     if objective == "accuracy" else float(objective(predicted, truth)))
        table.append((dict(zip(grid, map(float, values))), value))
    best = max(range(len(table)), key=lambda k: table[k][1])
    return GridResult(crf.with_weights(**table[best][0]), table[best][1], table)
