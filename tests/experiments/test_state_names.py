"""State names in predictions (states.csv, frames.csv): unique, they say the joints, and they
follow the labelled variant a video shows rather than the vocabulary's representative."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from factorasm.assembly import AssemblyModel, AssemblyState, Joint, StateVocabulary, model_from_dict
from factorasm.assembly.symmetry import state_variants
from factorasm.experiments.predictions import PredictedVideo, PredictionsError, state_name, write_predictions

FRONT_LEFT = Joint("left_side", "hole_1", "front_beam", "hole_1")
FRONT_RIGHT = Joint("right_side", "hole_1", "front_beam", "hole_2")


def table(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def parts_only_name(state: AssemblyState) -> str:
    """The name states.csv used before: the parts of each component, without the joints."""
    return "; ".join("+".join(c) for c in state.components if len(c) > 1) or "empty"


@pytest.fixture(scope="module")
def reachable(chair: AssemblyModel) -> StateVocabulary:
    return StateVocabulary.from_reachable(chair)


def test_names_are_unique_on_the_chairs_reachable_vocabulary_and_its_variants(reachable):
    assert len(reachable) == 1779
    names = [state_name(state) for state in reachable]
    assert len(set(names)) == len(names)
    # every labelled variant of a sample of classes: distinct joint sets, distinct names
    variants = [variant for state in list(reachable)[::9] for variant in state_variants(state)]
    assert len({v.joints for v in variants}) == len({state_name(v) for v in variants}) > 300
    # control: the parts-only names of before repeat (states that differ only in their joints)
    assert len({parts_only_name(state) for state in reachable}) < len(reachable)


def test_a_name_lists_the_joints_of_each_sub_assembly(chair):
    state = AssemblyState.from_joints(chair, [FRONT_LEFT, FRONT_RIGHT, Joint("seat", "hole_1", "back_beam", "hole_3", 180)])
    assert state_name(state) == ("front_beam.hole_1-left_side.hole_1+front_beam.hole_2-right_side.hole_1; "
                                 "back_beam.hole_3-seat.hole_1@180")
    assert state_name(AssemblyState.empty(chair)) == "empty"


def write_one_video(chair: AssemblyModel, out: Path, with_labels: bool) -> tuple[StateVocabulary, AssemblyState]:
    """A video whose labels connect the front beam, decoded over a canonical vocabulary whose
    representative connects the back beam; frame 3 is mispredicted as the empty state."""
    empty, front = AssemblyState.empty(chair), AssemblyState.from_joints(chair, [FRONT_LEFT])
    states = StateVocabulary.canonical(chair, [empty, front])
    labelled = [empty] * 3 + [front] * 5
    truth = np.array([states.index(s) for s in labelled], dtype=np.intp)
    predicted = truth.copy()
    predicted[3] = states.index(empty)
    video = PredictedVideo("v", np.arange(8, dtype=np.float64), predicted, truth, labelled if with_labels else None)
    write_predictions(out, states, [video])
    return states, front


def test_names_follow_the_labelled_variant_the_video_shows(chair, tmp_path):
    states, front = write_one_video(chair, tmp_path / "labelled", with_labels=True)
    k = states.index(front)
    assert "back_beam" in str(states[k]) and states[k] != front  # the representative is the other beam
    named = {int(row["state"]): row["name"] for row in table(tmp_path / "labelled" / "states.csv")}
    assert named[k] == state_name(front) == "front_beam.hole_1-left_side.hole_1"
    frames = table(tmp_path / "labelled" / "v" / "frames.csv")
    assert all(f["true_name"] == named[int(f["true_state"])] for f in frames)
    assert [f["name"] for f in frames[4:]] == [state_name(front)] * 4
    assert frames[3]["name"] == "empty" and frames[3]["true_name"] == state_name(front)
    # control: without the labelled states the representative's name contradicts the labels
    write_one_video(chair, tmp_path / "plain", with_labels=False)
    plain = {int(row["state"]): row["name"] for row in table(tmp_path / "plain" / "states.csv")}
    assert plain[k] == "back_beam.hole_1-left_side.hole_1"


def test_labelled_states_must_fit_the_truth(chair, tmp_path):
    empty, front = AssemblyState.empty(chair), AssemblyState.from_joints(chair, [FRONT_LEFT])
    states = StateVocabulary(chair, [empty, front])
    times, truth = np.arange(2, dtype=np.float64), np.array([0, 1], dtype=np.intp)
    with pytest.raises(PredictionsError, match=r"frame 1: the labelled state .* is not in the class of state 1"):
        write_predictions(tmp_path / "a", states, [PredictedVideo("v", times, truth, truth, [empty, empty])])
    with pytest.raises(PredictionsError, match=r"'v': 2 labelled states need as many truth indices, got none"):
        write_predictions(tmp_path / "b", states, [PredictedVideo("v", times, truth, None, [empty, front])])


def test_names_that_collide_are_told_apart(tmp_path):
    """Dotted names can make ``part.contact`` ambiguous: ``a`` + ``b.c`` and ``a.b`` + ``c``."""
    model = model_from_dict({
        "name": "dotted", "parts": {"a": "ta", "a.b": "tb", "d": "td"},
        "part_types": {"ta": {"contacts": {"b.c": {"kind": "x"}}}, "tb": {"contacts": {"c": {"kind": "x"}}},
                       "td": {"contacts": {"e": {"kind": "y"}}}},
        "mating": [{"kinds": ["x", "y"]}]}, "dotted")
    states = StateVocabulary.from_reachable(model)
    assert len(states) == 3 and state_name(states[1]) == state_name(states[2])  # the collision
    frames = np.arange(3, dtype=np.intp)
    write_predictions(tmp_path, states, [PredictedVideo("v", frames.astype(np.float64), frames, frames)])
    names = [row["name"] for row in table(tmp_path / "states.csv")]
    assert names == ["empty", "a.b.c-d.e [state 1]", "a.b.c-d.e [state 2]"]
    assert [f["name"] for f in table(tmp_path / "v" / "frames.csv")] == names
