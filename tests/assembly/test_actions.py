"""Action labels derived from state labels, equal up to symmetry."""

from __future__ import annotations

import numpy as np

from factorasm.assembly import AssemblyState, StateVocabulary, relabel
from factorasm.assembly.labels import parse_paper_label, state_sequence
from factorasm.evaluation.actions import ActionVocabulary, assembly_and_action_report
from tests.conftest import CHAIR_BUILD


def chair_states(chair, build=CHAIR_BUILD):
    rows = [parse_paper_label(text, start=float(i), end=i + 0.5) for i, text in enumerate(build)]
    return state_sequence(rows, chair)


def test_each_step_of_a_build_is_its_labelled_action(chair):
    states = chair_states(chair)
    vocab = StateVocabulary(chair, states)
    actions = ActionVocabulary(vocab)
    for k in range(1, len(states)):
        action = actions.step(vocab.index(states[k - 1]), vocab.index(states[k]))
        assert action.kind == "connect" and len(action.added) == 1
        assert action.apply(vocab[vocab.index(states[k - 1])]).equivalent(states[k])
    labels = [actions(None if k == 0 else k - 1, k) for k in range(len(states))]
    assert actions[labels[0]].kind == "none"
    assert len(set(labels)) == len(labels)  # the eight joints of the chair are eight different actions


def test_swapping_the_identical_beams_gives_the_same_action_labels(chair):
    states = chair_states(chair)
    swapped = [relabel(s, {"front_beam": "back_beam", "back_beam": "front_beam"}) for s in states]
    vocab = StateVocabulary(chair, states)
    frames = np.repeat(np.arange(len(states)), 3)
    via_swapped = np.repeat([vocab.index(s) for s in swapped], 3)
    assert via_swapped.tolist() == frames.tolist()  # the vocabulary already sees them as one
    # Connecting the left side to the front beam or to the back beam first: one action label.
    first = StateVocabulary(chair, [AssemblyState.empty(chair), states[1], swapped[1]])
    assert len(first) == 2
    other = chair_states(chair, (CHAIR_BUILD[1],))  # left_side - back_beam at hole_2
    both = ActionVocabulary(StateVocabulary(chair, [states[0], states[1], other[1]]))
    assert both(0, 1) != both(0, 2)  # a different hole of the side: a different action


def test_a_disconnection_and_a_jump_are_labelled_too(chair):
    states = chair_states(chair)
    vocab = StateVocabulary(chair, states)
    actions = ActionVocabulary(vocab)
    undo = actions.step(3, 2)
    assert undo.kind == "disconnect" and len(undo.removed) == 1
    jump = actions.step(1, 4)
    assert jump.kind == "connect" and len(jump.added) == 3  # not one action away: the difference


def test_reports_cover_assembly_and_action_sequences(chair):
    vocab = StateVocabulary(chair, chair_states(chair))
    actions = ActionVocabulary(vocab)
    true = np.repeat(np.arange(5), 4)
    predicted = true.copy()
    predicted[4:6] = 0  # a late boundary: assembly and action sequences both lose two frames
    report = assembly_and_action_report(predicted, true, actions)
    assert report["assembly"]["accuracy"] == report["action"]["accuracy"] == 90.0
    assert report["assembly"]["edit"] == report["action"]["edit"] == 100.0
    assert assembly_and_action_report(true, true, actions)["action"]["f1@50"] == 100.0
    skipped = true.copy()
    skipped[8:12] = 1  # state 2 missed: frames 8-11 keep action 0->1, and 1->3 (compound) replaces 2->3
    report = assembly_and_action_report(skipped, true, actions)
    assert report["assembly"]["accuracy"] == 80.0 and report["action"]["accuracy"] == 60.0
    assert report["action"]["edit"] == 60.0  # (none, 01, 13, 34) vs (none, 01, 12, 23, 34): 2 edits, 5 long
