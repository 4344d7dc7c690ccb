"""State vocabularies and reachable-state enumeration."""

from __future__ import annotations

import json

import pytest

from factorasm.assembly import AssemblyState, Joint, StateVocabulary, reachable_states, relabel
from factorasm.assembly.labels import parse_paper_label, state_sequence
from factorasm.errors import AssemblyError, OutOfVocabularyError
from tests.conftest import CHAIR_BUILD


def all_single_joints(model) -> list[Joint]:
    """Every joint the model's mating rules allow between two distinct parts."""
    joints = []
    names = model.part_names
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            for ca in model.type_of(a).contacts:
                for cb in model.type_of(b).contacts:
                    rule = model.rule_for(ca.kind, cb.kind)
                    if rule is not None:
                        joints.extend(Joint(a, ca.name, b, cb.name, t) for t in rule.twists_deg)
    return joints


def test_reachable_chair_states_equal_an_independent_subset_enumeration(chair):
    """Depth-first over joint subsets (include/exclude each joint in a fixed order, pruning
    invalid prefixes) must find the same classes as breadth-first search over actions."""
    candidates = all_single_joints(chair)
    found = StateVocabulary(chair)

    def extend(index: int, joints: list[Joint]) -> None:
        if index == len(candidates):
            found.add(AssemblyState.from_joints(chair, joints))
            return
        extend(index + 1, joints)
        try:
            AssemblyState.from_joints(chair, joints + [candidates[index]])
        except AssemblyError:
            return
        extend(index + 1, joints + [candidates[index]])

    extend(0, [])
    reachable = list(reachable_states(chair))
    assert len(reachable) == len(found)
    assert all(state in found for state in reachable)
    # No two yielded states are equivalent, and they come in order of joint count.
    assert len(StateVocabulary(chair, reachable)) == len(reachable)
    assert [len(s) for s in reachable] == sorted(len(s) for s in reachable)


def test_enumeration_is_lazy_and_bounded(chair):
    iterator = reachable_states(chair)
    first = next(iterator)
    assert first == AssemblyState.empty(chair)
    assert len(list(reachable_states(chair, max_states=7))) == 7
    shallow = list(reachable_states(chair, max_actions=1))
    assert {len(s) for s in shallow} == {0, 1} and len(shallow) == 11


def test_vocabulary_from_sequences_indexes_up_to_symmetry(chair):
    rows = [parse_paper_label(t, start=2.0 * i, end=2.0 * i + 1) for i, t in enumerate(CHAIR_BUILD)]
    states = state_sequence(rows, chair)
    vocab = StateVocabulary.from_sequences(chair, [states])
    assert len(vocab) == len(states) == 9
    assert [vocab.index(s) for s in states] == list(range(9))
    beams_swapped = relabel(states[3], {"front_beam": "back_beam", "back_beam": "front_beam"})
    assert vocab.index(beams_swapped) == 3 and beams_swapped in vocab
    assert vocab.add(beams_swapped) == 3 and len(vocab) == 9
    outside = AssemblyState.from_joints(chair, [Joint("left_side", "hole_3", "backrest", "hole_1")])
    assert outside not in vocab
    with pytest.raises(OutOfVocabularyError, match="backrest"):
        vocab.index(outside)


def test_vocabulary_json_round_trip_and_model_check(chair, duplo, tmp_path):
    vocab = StateVocabulary(chair, reachable_states(chair, max_states=50))
    path = tmp_path / "vocab.json"
    vocab.to_json(path)
    again = StateVocabulary.from_json(chair, path)
    assert [s.joints for s in again] == [s.joints for s in vocab]
    assert json.loads(path.read_text())["model_fingerprint"] == chair.fingerprint
    with pytest.raises(ValueError, match="ikea_chair"):
        StateVocabulary.from_json(duplo, path)


def test_vocabulary_refuses_states_of_another_model(chair, duplo):
    with pytest.raises(ValueError, match="duplo"):
        StateVocabulary(chair).add(AssemblyState.empty(duplo))
