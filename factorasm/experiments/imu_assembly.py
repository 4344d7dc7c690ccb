"""The IMU-only row of the paper's blocks ablation: assembly states from connection odds alone.

The paper's setting (Sec. V-B, "Experimental Setup"): the videos with keyframes, leave one
video out, ground-truth segments, no sequence model, edit score of the assembly states (its
IMU-only figure 40.3 +/- 18.1). Here (:func:`imu_only_rows`), for each test video:

- the **vocabulary** is every state the labels of the *other* keyframed videos pass through
  (the empty state included), in the order first seen;
- its **segments** are the labels' state intervals: the state before the first action's end,
  then after each action's end until the next's;
- each segment's **score** of a state is the ``imu_connection`` factor
  (:mod:`factorasm.factors.imu.factor`) summed over the classifier samples inside the segment;
  the state with the highest score is predicted (a tie goes to the state first in the
  vocabulary: the factor sees only connected components, so states with the same partition
  of the blocks tie);
- the **edit score** compares the predicted and the true per-segment state sequences
  (:func:`~factorasm.evaluation.scores.edit_score`, runs of one state merged).

The connection odds are a ``train-imu`` run's out-of-fold ``log_odds/VIDEO.npz``, so each
video's odds come from a classifier that never trained on it (checked first:
:func:`~factorasm.experiments.imu_connections.audit_out_of_fold`). Beside the TCN in both of the
factor's forms, the rows show the training-free detector through the same factor (its
decision as log-odds +-1) and the **partition oracle** (the true connections as log-odds
+-20): the ceiling of any connection-only evidence, since states of one partition tie.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.data.format.dataset import load_dataset
from factorasm.errors import FactorasmError
from factorasm.evaluation.scores import edit_score
from factorasm.evaluation.summaries import format_mean_std
from factorasm.experiments.imu_connections import audit_out_of_fold
from factorasm.factors.imu.connections import labelled_intervals
from factorasm.factors.imu.factor import ConnectionObservations, ImuConnectionFactor

PAPER_IMU_ONLY_EDIT = "40.3+/-18.1"
ORACLE_LOG_ODDS = 20.0
SOURCES = {
    "TCN, inner product (the paper's score)": ("log_odds", "inner_product"),
    "TCN, calibrated log-likelihood": ("log_odds", "log_likelihood"),
    "speed agreement (training-free), inner product": ("baseline", "inner_product"),
    "partition oracle (true connections)": ("truth", "inner_product"),
}
"""Each row: which stored odds feed the factor, and the factor's form."""


def imu_only_rows(data: str | Path, run: str | Path, videos: Sequence[str] | None = None) -> list[dict[str, object]]:
    """The rows of the module docstring over the keyframed videos of ``data`` (or ``videos``),
    from the ``train-imu`` run folder ``run``: name, edit (mean +/- std over videos), per-video
    edits, videos."""
    audit_out_of_fold(run)
    trained_on = json.loads((Path(run) / "config.json").read_text()).get("data")
    if trained_on is not None and Path(trained_on).resolve() != Path(data).resolve():
        raise FactorasmError(f"{run} holds the odds of {trained_on}, not of {data}: pass the dataset the run read")
    dataset = load_dataset(data)
    chosen = [v for v in dataset.videos if v.keyframes] if videos is None else \
        [v for v in dataset.videos if v.name in set(videos)]
    if len(chosen) < 2:
        raise FactorasmError(f"{data}: the IMU-only row needs at least two videos with keyframes, found {len(chosen)}")
    missing = [v.name for v in chosen if not (Path(run) / "log_odds" / f"{v.name}.npz").is_file()]
    if missing:
        raise FactorasmError(f"{run}: no out-of-fold connection odds for video '{missing[0]}' "
                             f"(log_odds/{missing[0]}.npz); run train-imu on {data} first")
    intervals = {v.name: labelled_intervals(v.labels, dataset.model, str(v.folder / "labels.csv")) for v in chosen}
    sequences = {name: states for name, (states, _) in intervals.items()}
    ends = {name: action_ends for name, (_, action_ends) in intervals.items()}
    edits: dict[str, list[float]] = {name: [] for name in SOURCES}
    for video in chosen:
        vocabulary = _vocabulary([sequences[v.name] for v in chosen if v.name != video.name])
        index = {state: s for s, state in enumerate(vocabulary)}
        truth = np.array([index.get(state, -1 - k) for k, state in enumerate(sequences[video.name])])
        with np.load(Path(run) / "log_odds" / f"{video.name}.npz") as stored:
            times, pairs, valid = stored["times"], [tuple(p) for p in stored["pairs"]], stored["valid"]
            odds = {"log_odds": stored["log_odds"], "baseline": np.where(stored["baseline"], 1.0, -1.0),
                    "truth": np.where(stored["truth"], ORACLE_LOG_ODDS, -ORACLE_LOG_ODDS)}
        segment = np.searchsorted(ends[video.name], times, side="right")  # (G,) segment of each sample
        for name, (source, form) in SOURCES.items():
            observations = ConnectionObservations.create(pairs, odds[source].T, valid.T)
            scores = ImuConnectionFactor(form=form).unweighted(observations, vocabulary)  # (G, S)
            predicted = _segment_argmax(scores, segment, len(truth))
            edits[name].append(edit_score(predicted, truth))
    rows = [{"name": name, "edit": format_mean_std(np.array(values)), "per_video": values,
             "videos": [v.name for v in chosen]} for name, values in edits.items()]
    rows.append({"name": "IMU only (paper)", "edit": PAPER_IMU_ONLY_EDIT, "per_video": [], "videos": []})
    return rows


def _vocabulary(sequences: Sequence[Sequence[AssemblyState]]) -> list[AssemblyState]:
    """Distinct states in the order first seen."""
    return list(dict.fromkeys(state for sequence in sequences for state in sequence))


def _segment_argmax(scores: NDArray[np.float64], segment: NDArray[np.intp], count: int) -> NDArray[np.int64]:
    """(count,) per segment the state of highest summed score (the first on ties); a segment
    with no sample scores every state 0, so it takes the vocabulary's first state."""
    summed = np.zeros((count, scores.shape[1]))
    inside = segment < count
    np.add.at(summed, segment[inside], scores[inside])
    return np.argmax(summed, axis=1).astype(np.int64)

