"""Which pairs of blocks are on one rigid body: the truth a state implies, a training-free
detector from the gyroscopes, and the connection metrics of the paper's table.

- **Pairs** (:func:`block_pairs`): every ``(i, j)``, ``i < j``, of the blocks on the clock,
  in order (28 for the paper's 8 blocks).
- **What a state implies** (:func:`connection_truth`): ``c_ij(s) = 1`` when ``i`` and ``j`` lie
  in one connected component of ``s`` (the paper's ``a_ij(s)``). From a video's labels, the
  state at ``t`` is the one after every labelled action that ended by ``t`` (the corpus
  convention of :mod:`factorasm.pipelines.corpus`).
- **A training-free detector** (:func:`speed_agreement`), the baseline beside the paper's
  classifier: two blocks on one body turn at one angular speed. Over a centred window of
  ``window_s``, at the samples where either block turns faster than ``moving_rad_s``, the
  median relative disagreement ``| |w_i| - |w_j| | / max(|w_i|, |w_j|)`` below ``tolerance``
  says *connected*, above it *apart*; where neither moves in the window nothing is seen, and
  the last decision holds (*apart* before the first). Defaults from the sensor, not from any
  video: 0.3 rad/s is 40 times the twin's gyro noise over a 50 Hz sample and well below a
  hand's turning speed; a quarter of disagreement allows the receive-time misalignment of two
  devices (tens of milliseconds) during a turn.
- **Metrics** (:func:`connection_metrics`): accuracy, precision, recall and F1 of the
  connected class over the valid samples of every pair (the paper's Sec. V-B table), in per
  cent.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.assembly.labels import LabelRow, actions_from_labels, state_sequence
from factorasm.factors.imu.signals import ImuSignalError, ImuSignals

Array = NDArray[np.float64]


def block_pairs(parts: Sequence[str]) -> list[tuple[str, str]]:
    """Every pair ``(parts[i], parts[j])``, ``i < j``, in order."""
    return [(a, b) for k, a in enumerate(parts) for b in parts[k + 1:]]


def connection_truth(states: Sequence[AssemblyState], pairs: Sequence[tuple[str, str]]) -> NDArray[np.bool_]:
    """(P, G) whether each pair lies in one connected component of the state at each of G times."""
    truth = np.zeros((len(pairs), len(states)), dtype=bool)
    cache: dict[AssemblyState, NDArray[np.bool_]] = {}
    for g, state in enumerate(states):
        if state not in cache:
            cache[state] = np.array([b in state.component_of(a) for a, b in pairs], dtype=bool)
        truth[:, g] = cache[state]
    return truth


def labelled_intervals(labels: Sequence[LabelRow], model: AssemblyModel, source: str = "<labels>"
                       ) -> tuple[list[AssemblyState], Array]:
    """The labels' states ``s_0 .. s_M`` and the end times (M,) of their M actions (rows with
    equal start and end are one action, :func:`~factorasm.assembly.labels.actions_from_labels`):
    ``s_k`` holds from the end of action ``k`` (``-inf`` for ``s_0``) to the end of the next."""
    actions = actions_from_labels(labels, model, source)
    ends = np.array([action.end for action in actions], dtype=np.float64)
    back = np.flatnonzero(np.diff(ends) < 0)
    if back.size:
        raise ImuSignalError(f"{source}, line {actions[back[0] + 1].lines[0]}: the action ends at {ends[back[0] + 1]} s, "
                             f"before the action before it ({ends[back[0]]} s); labelled states need actions in order")
    return state_sequence(labels, model, source=source), ends


def labelled_states(labels: Sequence[LabelRow], model: AssemblyModel, times: Array) -> list[AssemblyState]:
    """The state at each of ``times`` (G,): after every labelled action that ended by then."""
    states, ends = labelled_intervals(labels, model)
    return [states[int(np.searchsorted(ends, t, side="right"))] for t in np.asarray(times, dtype=np.float64)]


def speed_agreement(signals: ImuSignals, pairs: Sequence[tuple[str, str]], window_s: float = 0.5,
                    moving_rad_s: float = 0.3, tolerance: float = 0.25) -> NDArray[np.bool_]:
    """(P, G) the training-free detector's decision (module docstring) for each pair at each
    grid time; invalid samples count as not moving."""
    if not (window_s > 0 and moving_rad_s > 0 and 0 < tolerance < 1):
        raise ImuSignalError(f"speed agreement needs window_s > 0, moving_rad_s > 0 and 0 < tolerance < 1, "
                             f"got {window_s}, {moving_rad_s}, {tolerance}")
    period = float(np.median(np.diff(signals.times))) if len(signals.times) > 1 else 1.0
    half = max(1, int(round(window_s / period / 2)))
    speeds = np.linalg.norm(signals.gyro, axis=-1)  # (N, G)
    decisions = np.zeros((len(pairs), len(signals.times)), dtype=bool)
    for p, (a, b) in enumerate(pairs):
        i, j = signals.index(a), signals.index(b)
        valid = signals.valid[i] & signals.valid[j]
        fastest = np.maximum(speeds[i], speeds[j])
        moving = valid & (fastest > moving_rad_s)
        disagreement = np.where(moving, np.abs(speeds[i] - speeds[j]) / np.maximum(fastest, 1e-12), np.nan)
        windows = np.lib.stride_tricks.sliding_window_view(np.pad(disagreement, half, constant_values=np.nan),
                                                           2 * half + 1)
        seen = np.isfinite(windows).any(axis=1)
        median = np.full(len(signals.times), np.nan)
        median[seen] = np.nanmedian(windows[seen], axis=1)
        decided = np.where(seen, median < tolerance, False)
        last = np.maximum.accumulate(np.where(seen, np.arange(len(seen)), -1))  # the latest seen sample
        decisions[p] = np.where(last >= 0, decided[np.maximum(last, 0)], False)
    return decisions


def connection_metrics(predicted: NDArray[np.bool_], truth: NDArray[np.bool_],
                       valid: NDArray[np.bool_] | None = None) -> dict[str, float]:
    """Accuracy, precision, recall and F1 (per cent) of the connected class over the ``valid``
    entries (default all) of ``predicted`` and ``truth`` (same shape). Precision, recall or F1
    with nothing to count are NaN (a video without a connected pair has no recall)."""
    predicted, truth = np.asarray(predicted, dtype=bool), np.asarray(truth, dtype=bool)
    if predicted.shape != truth.shape:
        raise ImuSignalError(f"predictions {predicted.shape} and truth {truth.shape} differ in shape")
    keep = np.ones(truth.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    y, p = truth[keep], predicted[keep]
    tp, fp, fn = int((y & p).sum()), int((~y & p).sum()), int((y & ~p).sum())
    precision = 100.0 * tp / (tp + fp) if tp + fp else np.nan
    recall = 100.0 * tp / (tp + fn) if tp + fn else np.nan
    f1 = 2 * precision * recall / (precision + recall) if tp else (0.0 if tp + fp + fn else np.nan)
    return {"accuracy": 100.0 * float((y == p).mean()) if y.size else np.nan, "precision": precision,
            "recall": recall, "f1": f1}
