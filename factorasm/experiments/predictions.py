"""Predictions a user can read: decoded states as label rows and tables with times.

A decoded video is a state per frame (indices into a vocabulary). As **label rows** in the
dataset format (:func:`predicted_label_rows`), each change of state between frames ``k-1`` and
``k`` becomes the action ``states[new] - states[old]`` (its edges and contacts), ending at frame
``k``'s time (a frame's state is the one after every action that ended by its time, as the
dataset's labels are read) and starting halfway between the two frames: the one connection or
disconnection that leads to the new state up to symmetry where there is one, else the
difference of the two. A change that both
removes and adds joints is written as a disconnect in the first half of the gap and a connect
in the second. A first frame that is not the empty assembly gets a zero-length action at its
time. So reading the written ``labels.csv`` back gives the decoded states (up to symmetry) at
every frame (tested).

:func:`write_predictions` writes one layout, shared by ``factorasm apply``, ``decode --out`` and
``crossval`` (under its ``predictions/``):

- ``states.csv``: ``state`` (the index frames use; a pipeline's states first, then any true
  state of a labelled video it cannot predict), ``name`` (its components of two or more
  parts, ``+`` within one, ``; `` between them; ``empty`` for none), ``num_joints``,
  ``num_components`` (single parts included) and ``joints`` (every joint,
  ``part.contact-part.contact@twist``, space-separated);
- ``actions.csv``: ``action`` (the index frames use; equal up to symmetry, numbered in order of
  first use, :class:`~factorasm.evaluation.actions.ActionVocabulary`), ``kind`` (connect,
  disconnect, compound), ``added`` and ``removed`` joints;
- ``VIDEO/frames.csv``: ``time`` (s), ``state``, ``name``, ``action`` (the step into the
  frame's segment), and where the video is labelled ``true_state``, ``true_name``,
  ``true_action``;
- ``VIDEO/labels.csv``: the predicted actions (above).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import Action, AssemblyState, StateVocabulary
from factorasm.assembly.joints import Joint
from factorasm.assembly.labels import LabelRow, rows_for_action, write_labels
from factorasm.evaluation.actions import ActionVocabulary, single_steps
from factorasm.files import atomic_write, csv_text


@dataclass(frozen=True)
class PredictedVideo:
    """One decoded video: ``times`` (T,) s, ``predicted`` (T,) state indices, and ``truth``
    (T,) the labelled states' indices (``None`` for an unlabelled video), into one vocabulary."""

    name: str
    times: NDArray[np.float64]
    predicted: NDArray[np.intp]
    truth: NDArray[np.intp] | None = None


def predicted_label_rows(states: StateVocabulary, times: NDArray[np.float64], predicted: NDArray[np.intp]) -> list[LabelRow]:
    """Label rows whose replay gives, at each frame time ``times[k]``, a state equivalent (up
    to symmetry) to ``states[predicted[k]]`` (module docstring); ``times`` (T,) increasing,
    ``predicted`` (T,) indices into ``states``. Each change is written as one connection or
    disconnection where one leads from the replayed state to the new class (the step the
    ``action`` column names), else as the difference of the two."""
    rows: list[LabelRow] = []
    model = states.model
    replayed = AssemblyState.empty(model)
    for k, index in enumerate(predicted):
        target = states[int(index)]
        if replayed.equivalent(target):
            continue
        key = target.canonical_key()
        action = next((a for a, after in single_steps(replayed) if after.canonical_key() == key), target - replayed)
        if k == 0:
            rows += rows_for_action(action, float(times[0]), float(times[0]))
        else:
            before, after = float(times[k - 1]), float(times[k])
            gap = after - before
            if action.removed and action.added:
                rows += rows_for_action(Action(model, removed=action.removed), before + gap / 4, before + gap / 2)
                rows += rows_for_action(Action(model, added=action.added), before + 3 * gap / 4, after)
            else:
                rows += rows_for_action(action, before + gap / 2, after)
        replayed = action.apply(replayed)
    return rows


def state_name(state: AssemblyState) -> str:
    """Its components of two or more parts (``a+b; c+d``), or ``empty``."""
    joined = [c for c in state.components if len(c) > 1]
    return "; ".join("+".join(c) for c in joined) or "empty"


def write_predictions(out: str | Path, states: StateVocabulary, videos: Iterable[PredictedVideo]) -> None:
    """The layout of the module docstring under ``out``, for ``videos`` decoded over ``states``."""
    out = Path(out)
    actions = ActionVocabulary(states)
    for video in videos:
        folder = out / video.name
        header = ["time", "state", "name", "action"]
        columns = [video.times.tolist(), video.predicted.tolist(), actions.frame_labels(video.predicted).tolist()]
        if video.truth is not None:
            header += ["true_state", "true_name", "true_action"]
            columns += [video.truth.tolist(), actions.frame_labels(video.truth).tolist()]
        rows = [header]
        for values in zip(*columns):
            row = [repr(float(values[0])), str(values[1]), state_name(states[values[1]]), str(values[2])]
            if video.truth is not None:
                row += [str(values[3]), state_name(states[values[3]]), str(values[4])]
            rows.append(row)
        atomic_write(folder / "frames.csv", csv_text(rows))
        write_labels(folder / "labels.csv", predicted_label_rows(states, video.times, video.predicted))
    table = [["state", "name", "num_joints", "num_components", "joints"]]
    table += [[str(k), state_name(s), str(len(s)), str(len(s.components)), _joints(s)] for k, s in enumerate(states)]
    atomic_write(out / "states.csv", csv_text(table))
    table = [["action", "kind", "added", "removed"]]
    table += [[str(k), actions[k].kind, _joints(actions[k].added), _joints(actions[k].removed)] for k in range(len(actions))]
    atomic_write(out / "actions.csv", csv_text(table))


def _joints(joints: Iterable[Joint]) -> str:
    return " ".join(f"{j.part_a}.{j.contact_a}-{j.part_b}.{j.contact_b}@{j.twist_deg}" for j in sorted(joints))


def with_truth(states: StateVocabulary, truth: Sequence[AssemblyState]) -> tuple[StateVocabulary, NDArray[np.intp]]:
    """``states`` extended by the true states it lacks (appended, so its indices stay), and the
    truth's indices into it."""
    extended = StateVocabulary(states.model, states)
    return extended, np.array([extended.add(state) for state in truth], dtype=np.intp)
