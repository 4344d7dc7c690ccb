"""Equality up to symmetry: invariance and exactness, checked against brute-force enumeration."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from factorasm.assembly import AssemblyState, Joint, StateVocabulary, load_model, model_from_dict, relabel
from factorasm.assembly.symmetry import map_joint, states_equivalent, symmetry_group
from tests.conftest import ROOT, small_duplo_dict
from tests.strategies import group_elements, states

CHAIR = load_model(ROOT / "models" / "ikea_chair.toml")
SMALL_DUPLO = model_from_dict(small_duplo_dict(), "duplo_small")
MODELS = [CHAIR, SMALL_DUPLO]
GROUPS = {model.name: list(symmetry_group(model)) for model in MODELS}


def brute_force_equivalent(s: AssemblyState, t: AssemblyState) -> bool:
    """Whether some element of the (enumerated) group maps s onto t."""
    return any(
        frozenset(map_joint(s.model, j, part_map, elements) for j in s.joints) == t.joints
        for part_map, elements in GROUPS[s.model.name]
    )


def test_group_orders():
    assert len(GROUPS["ikea_chair"]) == 2 * 2 * 2  # swap beams x flip each beam
    assert len(GROUPS["duplo_small"]) == 2 * 4 * 4 * 2  # swap squares x C4 x C4 x C2


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@given(data=st.data())
def test_key_is_invariant_under_random_relabelling(model, data):
    state = data.draw(states(model))
    part_map, elements = data.draw(group_elements(model))
    image = relabel(state, part_map, elements)
    assert image.canonical_key() == state.canonical_key()
    assert hash(image.canonical_key()) == hash(state.canonical_key())
    assert len(image.components) == len(state.components)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@given(data=st.data())
def test_relabelling_describes_the_same_physical_assembly(model, data):
    """T'_{pi a, pi b} = inv(g_a) T_a_b g_b: the joint relabelling is the geometric one."""
    state = data.draw(states(model))
    part_map, elements = data.draw(group_elements(model))
    image = relabel(state, part_map, elements)
    for component in state.components:
        for a, b in itertools.combinations(component, 2):
            g_a, g_b = elements[a].transform, elements[b].transform
            expected = np.linalg.inv(g_a) @ state.relative_pose(a, b) @ g_b
            np.testing.assert_allclose(image.relative_pose(part_map[a], part_map[b]), expected, atol=1e-9)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@given(data=st.data())
def test_key_equality_matches_brute_force(model, data):
    s = data.draw(states(model, max_actions=4))
    t = data.draw(states(model, max_actions=4))
    assert (s.canonical_key() == t.canonical_key()) == brute_force_equivalent(s, t)


@pytest.mark.parametrize(("model", "depth"), [(CHAIR, 3), (SMALL_DUPLO, 1)], ids=["ikea_chair", "duplo_small"])
def test_vocabulary_of_all_small_states_matches_brute_force_classes(model, depth):
    """All states within ``depth`` actions: the key's classes are exactly the group's orbits."""
    from factorasm.assembly import reachable_states

    labelled: set[AssemblyState] = set()
    frontier = {AssemblyState.empty(model)}
    from factorasm.assembly import feasible_connections

    for _ in range(depth):
        frontier = {after for state in frontier for _, after in feasible_connections(state)}
        labelled |= frontier
    orbits: list[set[frozenset[Joint]]] = []
    for state in labelled:
        if any(state.joints in orbit for orbit in orbits):
            continue
        orbits.append({
            frozenset(map_joint(model, j, pm, el) for j in state.joints) for pm, el in GROUPS[model.name]
        })
    vocab = StateVocabulary(model, labelled)
    assert len(vocab) == len(orbits) >= 5
    reachable = list(reachable_states(model, max_actions=depth))
    assert len(reachable) == len(orbits) + 1  # plus the empty state


def test_exact_search_separates_states_whose_fingerprints_collide(chair):
    """The fingerprint ignores twists and contact identity within an orbit; the exact search
    does not. A rail on the left side with the seat screwed on straight or turned half round:
    same fingerprint, not equivalent (flipping the rail would move its screwed end)."""
    rail = Joint("left_side", "hole_1", "front_beam", "hole_1")
    straight = AssemblyState.from_joints(chair, [rail, Joint("front_beam", "hole_3", "seat", "hole_1", 0)])
    turned = AssemblyState.from_joints(chair, [rail, Joint("front_beam", "hole_3", "seat", "hole_1", 180)])
    assert straight.canonical_key().fingerprint == turned.canonical_key().fingerprint
    assert straight.canonical_key() != turned.canonical_key()
    assert not brute_force_equivalent(straight, turned)
    # Without the rail on the side, flipping the rail turns the seat: now they are equivalent.
    alone = [AssemblyState.from_joints(chair, [Joint("front_beam", "hole_3", "seat", "hole_1", t)]) for t in (0, 180)]
    assert alone[0].canonical_key() == alone[1].canonical_key() and brute_force_equivalent(*alone)


def test_duplo_quarter_turns_are_told_apart_and_brick_turns_are_not(duplo):
    base = [Joint("rect_1", "stud_1", "square_1", "anti_stud_1")]
    a = AssemblyState.from_joints(duplo, base + [Joint("rect_1", "stud_8", "square_2", "anti_stud_1", 0)])
    b = AssemblyState.from_joints(duplo, base + [Joint("rect_1", "stud_8", "square_2", "anti_stud_1", 90)])
    assert not states_equivalent(a, b)
    half_turn = duplo.type_of("rect_1").group[1]
    turned = relabel(a, {}, {"rect_1": half_turn})
    assert turned != a and states_equivalent(turned, a)
    swapped = relabel(a, {"square_1": "square_2", "square_2": "square_1"})
    assert swapped != a and swapped.canonical_key() == a.canonical_key()
