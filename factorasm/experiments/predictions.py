"""Predictions a user can read: decoded states as label rows and tables with times.

A decoded video is a state per frame (indices into a vocabulary). As **label rows** in the
dataset format (:func:`predicted_label_rows`), each change of state between frames ``k-1`` and
``k`` becomes the action ``states[new] - states[old]`` (its edges and contacts), ending at frame
``k``'s time (a frame's state is the one after every action that ended by its time, as the
dataset's labels are read) and starting halfway between the two frames. A change that both
removes and adds joints is written as a disconnect in the first half of the gap and a connect
in the second. A first frame that is not the empty assembly gets a zero-length action at its
time. So reading the written ``labels.csv`` back gives the decoded states at every frame (tested).

The **tables** (:func:`write_video_predictions`, :func:`write_states_table`), one layout shared
by ``factorasm apply``, ``decode`` and ``crossval``:

- ``states.csv``: ``state`` (the index frames use), ``name`` (its components of two or more
  parts, ``+`` within one, ``; `` between them; ``empty`` for none), ``num_joints``,
  ``num_components`` (including single parts) and ``joints`` (every joint, ``part.contact-
  part.contact@twist``, space-separated);
- ``VIDEO/frames.csv``: ``time`` (s), ``state``, ``name``, and where the video is labelled
  ``true_state`` (-1 when the true state is not in the vocabulary) and ``true_name``;
- ``VIDEO/labels.csv``: the predicted actions (above).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState, StateVocabulary
from factorasm.assembly.labels import LabelRow, rows_for_action, write_labels
from factorasm.experiments.outputs import atomic_write, csv_text


def predicted_label_rows(states: StateVocabulary, times: NDArray[np.float64], predicted: NDArray[np.intp]) -> list[LabelRow]:
    """Label rows whose replay gives ``states[predicted[k]]`` at each frame time ``times[k]``
    (module docstring); ``times`` (T,) increasing, ``predicted`` (T,) indices into ``states``."""
    rows: list[LabelRow] = []
    model = states.model
    previous = AssemblyState.empty(model)
    for k, index in enumerate(predicted):
        current = states[int(index)]
        if current == previous:
            continue
        action = current - previous
        if k == 0:
            rows += rows_for_action(action, float(times[0]), float(times[0]))
        else:
            before, after = float(times[k - 1]), float(times[k])
            gap = after - before
            if action.removed and action.added:
                rows += rows_for_action(type(action)(model, removed=action.removed), before + gap / 4, before + gap / 2)
                rows += rows_for_action(type(action)(model, added=action.added), before + 3 * gap / 4, after)
            else:
                rows += rows_for_action(action, before + gap / 2, after)
        previous = current
    return rows


def state_name(state: AssemblyState) -> str:
    """Its components of two or more parts (``a+b; c+d``), or ``empty``."""
    joined = [c for c in state.components if len(c) > 1]
    return "; ".join("+".join(c) for c in joined) or "empty"


def write_states_table(path: str | Path, states: StateVocabulary) -> None:
    """``states.csv`` (module docstring)."""
    rows = [["state", "name", "num_joints", "num_components", "joints"]]
    for index, state in enumerate(states):
        joints = " ".join(f"{j.part_a}.{j.contact_a}-{j.part_b}.{j.contact_b}@{j.twist_deg}" for j in sorted(state))
        rows.append([str(index), state_name(state), str(len(state)), str(len(state.components)), joints])
    atomic_write(Path(path), csv_text(rows))


def write_video_predictions(folder: str | Path, states: StateVocabulary, times: NDArray[np.float64],
                            predicted: NDArray[np.intp], truth: Sequence[AssemblyState] | None = None) -> None:
    """``folder/frames.csv`` and ``folder/labels.csv`` of one video (module docstring);
    ``truth`` (T,) the labelled state of each frame, where the video is labelled."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    header = ["time", "state", "name"] + (["true_state", "true_name"] if truth is not None else [])
    rows = [header]
    for k, (time, index) in enumerate(zip(times, predicted)):
        row = [repr(float(time)), str(int(index)), state_name(states[int(index)])]
        if truth is not None:
            true = truth[k]
            row += [str(states.index(true)) if true in states else "-1", state_name(true)]
        rows.append(row)
    atomic_write(folder / "frames.csv", csv_text(rows))
    write_labels(folder / "labels.csv", predicted_label_rows(states, times, predicted))
