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
  state of a labelled video it cannot predict), ``name`` (:func:`state_name`: which contacts
  meet, sub-assembly by sub-assembly, in the labelled variant a video shows), ``num_joints``,
  ``num_components`` (single parts included) and ``joints`` (every joint,
  ``part.contact-part.contact@twist``, space-separated);
- ``actions.csv``: ``action`` (the index frames use; equal up to symmetry, numbered in order of
  first use, :class:`~factorasm.evaluation.actions.ActionVocabulary`), ``kind`` (connect,
  disconnect, compound), ``added`` and ``removed`` joints;
- ``VIDEO/frames.csv``: ``time`` (s), ``state``, ``name``, ``action`` (the step into the
  frame's segment), and where the video is labelled ``true_state``, ``true_name``,
  ``true_action``;
- ``VIDEO/labels.csv``: the predicted actions (above).

**Names.** A vocabulary stores one representative of each symmetry class (identical parts
swapped, symmetric parts turned), which need not be the variant a video's ``labels.csv``
shows: the representative may connect ``back_beam`` where the labels connect ``front_beam``.
So where the predictions come with the labelled states (:attr:`PredictedVideo.labelled`), a
state is named by the variant the labels show: in ``states.csv``, the first labelled variant
of its class over the videos (in order), else the representative; in a video's
``frames.csv``, ``true_name`` names the frame's labelled state, ``name`` too where the
predicted state is the true one, and otherwise the first variant of the predicted class that
video shows, else the ``states.csv`` name. A name lists every joint (:func:`state_name`), so
states that differ in any joint (or twist) get different names; the names of ``states.csv``
are unique (a repeated one, possible only where part or contact names hold dots that make
``part.contact`` ambiguous, gets `` [state K]``, in ``frames.csv`` too).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import Action, AssemblyState, StateVocabulary
from factorasm.assembly.joints import Joint
from factorasm.assembly.labels import LabelRow, rows_for_action, write_labels
from factorasm.errors import FactorasmError
from factorasm.evaluation.actions import ActionVocabulary, single_steps
from factorasm.files import atomic_write, csv_text


class PredictionsError(FactorasmError, ValueError):
    """Predictions that do not fit together: labelled states without truth indices, of another
    length, or not in the class their truth index names."""


@dataclass(frozen=True)
class PredictedVideo:
    """One decoded video: ``times`` (T,) s, ``predicted`` (T,) state indices, and ``truth``
    (T,) the labelled states' indices (``None`` for an unlabelled video), into one vocabulary;
    ``labelled`` (T,) the labelled states themselves, as the video's ``labels.csv`` gives them
    (``frame_states``), so that names follow the labels (module docstring; ``None``: name the
    vocabulary's representatives)."""

    name: str
    times: NDArray[np.float64]
    predicted: NDArray[np.intp]
    truth: NDArray[np.intp] | None = None
    labelled: Sequence[AssemblyState] | None = None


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
    """Which contacts meet, sub-assembly by sub-assembly: each component of two or more parts
    (in model part order) as its joints ``part.contact-part.contact`` (``@twist`` where the
    twist is not 0) in sorted order joined by ``+``, components joined by ``; ``; ``empty`` for
    none. A function of the joint set that lists every joint, so labelled states with different
    joints get different names (e.g. ``front_beam.hole_1-left_side.hole_1+...``)."""
    joined = [sorted({j for part in c for j in state.neighbours[part]}) for c in state.components if len(c) > 1]
    return "; ".join("+".join(str(j) for j in joints) for joints in joined) or "empty"


def write_predictions(out: str | Path, states: StateVocabulary, videos: Iterable[PredictedVideo]) -> None:
    """The layout of the module docstring under ``out``, for ``videos`` decoded over ``states``;
    names follow each video's :attr:`~PredictedVideo.labelled` states where it has them."""
    out = Path(out)
    videos = list(videos)
    actions = ActionVocabulary(states)
    shown = [_shown(states, video) for video in videos]
    first: dict[int, AssemblyState] = {}
    for variants in shown:
        for index, state in variants.items():
            first.setdefault(index, state)
    bases = [state_name(first.get(k, state)) for k, state in enumerate(states)]
    suffixes = _suffixes(bases)
    for video, variants in zip(videos, shown):
        names = [bases[k] if k not in variants else state_name(variants[k]) for k in range(len(states))]
        names = [name + suffix for name, suffix in zip(names, suffixes)]
        atomic_write(out / video.name / "frames.csv", csv_text(_frames_table(video, names, suffixes, actions)))
        write_labels(out / video.name / "labels.csv", predicted_label_rows(states, video.times, video.predicted))
    table = [["state", "name", "num_joints", "num_components", "joints"]]
    table += [[str(k), bases[k] + suffixes[k], str(len(s)), str(len(s.components)), _joints(s)]
              for k, s in enumerate(states)]
    atomic_write(out / "states.csv", csv_text(table))
    table = [["action", "kind", "added", "removed"]]
    table += [[str(k), actions[k].kind, _joints(actions[k].added), _joints(actions[k].removed)] for k in range(len(actions))]
    atomic_write(out / "actions.csv", csv_text(table))


def _shown(states: StateVocabulary, video: PredictedVideo) -> dict[int, AssemblyState]:
    """The labelled variant ``video`` first shows of each class it shows, by index (empty when it
    has no labelled states); checks that every labelled state is in the class its truth index names."""
    if video.labelled is None:
        return {}
    if video.truth is None or len(video.labelled) != len(video.truth):
        raise PredictionsError(
            f"video {video.name!r}: {len(video.labelled)} labelled states need as many truth indices, got "
            + ("none" if video.truth is None else str(len(video.truth))))
    shown: dict[int, AssemblyState] = {}
    checked: set[tuple[int, frozenset[Joint]]] = set()
    for frame, (index, state) in enumerate(zip(video.truth.tolist(), video.labelled)):
        if (index, state.joints) not in checked:
            if not state.equivalent(states[index]):
                raise PredictionsError(f"video {video.name!r}, frame {frame}: the labelled state {state} is not "
                                       f"in the class of state {index} ({states[index]})")
            checked.add((index, state.joints))
            shown.setdefault(index, state)
    return shown


def _suffixes(names: list[str]) -> list[str]:
    """`` [state K]`` for each of ``names`` that is not unique, ``""`` for the others (module docstring)."""
    counts = Counter(names)
    return ["" if counts[name] == 1 else f" [state {k}]" for k, name in enumerate(names)]


def _frames_table(video: PredictedVideo, names: list[str], suffixes: list[str],
                  actions: ActionVocabulary) -> list[list[str]]:
    """``frames.csv`` of one video (module docstring). ``names[k]``: state ``k``'s name in the
    first variant the video shows, else its ``states.csv`` name. Where the video is labelled, a
    frame's ``true_name`` names its labelled state, and so does its ``name`` where the predicted
    state is the true one."""
    header = ["time", "state", "name", "action"]
    columns = [video.times.tolist(), video.predicted.tolist(), actions.frame_labels(video.predicted).tolist()]
    if video.truth is not None:
        header += ["true_state", "true_name", "true_action"]
        columns += [video.truth.tolist(), actions.frame_labels(video.truth).tolist()]
    labelled: dict[frozenset[Joint], str] = {}
    rows = [header]
    for k, values in enumerate(zip(*columns)):
        name = names[values[1]]
        if video.truth is not None:
            true_name = names[values[3]]
            if video.labelled is not None:
                state = video.labelled[k]
                true_name = labelled.setdefault(state.joints, state_name(state) + suffixes[values[3]])
            name = true_name if values[1] == values[3] else name
        row = [repr(float(values[0])), str(values[1]), name, str(values[2])]
        if video.truth is not None:
            row += [str(values[3]), true_name, str(values[4])]
        rows.append(row)
    return rows


def _joints(joints: Iterable[Joint]) -> str:
    return " ".join(f"{j.part_a}.{j.contact_a}-{j.part_b}.{j.contact_b}@{j.twist_deg}" for j in sorted(joints))


def with_truth(states: StateVocabulary, truth: Sequence[AssemblyState]) -> tuple[StateVocabulary, NDArray[np.intp]]:
    """``states`` extended by the true states it lacks (appended, so its indices stay), and the
    truth's indices into it."""
    extended = StateVocabulary(states.model, states)
    return extended, np.array([extended.add(state) for state in truth], dtype=np.intp)
