"""The assembly algebra: states, actions, components, geometry (paper, Sec. III)."""

from __future__ import annotations

import pickle

import networkx as nx
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from factorasm.assembly import Action, AssemblyState, Joint, load_model
from factorasm.errors import (
    ContactOccupiedError,
    IncompatibleContactsError,
    InconsistentGeometryError,
    JointNotFoundError,
    NotConnectedError,
    UnknownContactError,
    UnknownPartError,
)
from factorasm.geometry import invert
from tests.conftest import ROOT
from tests.strategies import states

CHAIR = load_model(ROOT / "models" / "ikea_chair.toml")
SMALL_DUPLO = None  # set lazily below (needs the conftest helper)


def _small_duplo():
    global SMALL_DUPLO
    if SMALL_DUPLO is None:
        from factorasm.assembly import model_from_dict
        from tests.conftest import small_duplo_dict

        SMALL_DUPLO = model_from_dict(small_duplo_dict(), "duplo_small")
    return SMALL_DUPLO


MODELS = [CHAIR, _small_duplo()]


def J(a: str, ca: str, b: str, cb: str, twist: int = 0) -> Joint:
    return Joint(a, ca, b, cb, twist)


FRONT_LEFT = J("left_side", "hole_1", "front_beam", "hole_1")


# ------------------------------------------------------------------------------ properties
@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@given(data=st.data())
def test_difference_applied_to_a_gives_b(model, data):
    a = data.draw(states(model))
    b = data.draw(states(model))
    action = b - a
    assert action.apply(a) == b
    assert action.inverse().apply(b) == a
    expected_kind = {(True, True): "compound", (True, False): "connect",
                     (False, True): "disconnect", (False, False): "none"}
    assert action.kind == expected_kind[(bool(b.joints - a.joints), bool(a.joints - b.joints))]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@given(data=st.data())
def test_connect_then_disconnect_returns_the_start(model, data):
    from factorasm.assembly import feasible_connections

    start = data.draw(states(model))
    options = list(feasible_connections(start))
    if not options:
        return
    action, after = options[data.draw(st.integers(0, len(options) - 1))]
    assert after == Action.connect(model, action.added).apply(start)
    back = Action.disconnect(model, action.added).apply(after)
    assert back == start
    assert after - start == action


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@given(data=st.data())
def test_components_partition_parts_and_follow_joints(model, data):
    state = data.draw(states(model))
    parts = [p for component in state.components for p in component]
    assert sorted(parts) == sorted(model.part_names)
    adjacency = state.adjacency()
    assert (adjacency == adjacency.T).all() and not adjacency.diagonal().any()
    graph = state.to_graph()
    assert graph.number_of_edges() == len(state.joints)
    assert sorted(map(sorted, nx.connected_components(graph))) == sorted(map(sorted, state.components))
    np.testing.assert_array_equal(
        (nx.to_numpy_array(graph, nodelist=model.part_names) > 0).astype(np.int8), adjacency
    )
    # Two parts share a component iff adjacency's transitive closure links them.
    reach = (adjacency + np.eye(len(parts), dtype=int)) > 0
    for _ in range(len(parts)):
        reach = (reach.astype(int) @ reach.astype(int)) > 0
    for i, a in enumerate(model.part_names):
        for j, b in enumerate(model.part_names):
            assert reach[i, j] == (state.component_of(a) == state.component_of(b))


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@given(data=st.data())
def test_relative_poses_compose_and_invert(model, data):
    state = data.draw(states(model))
    for component in state.components:
        root = component[0]
        for part in component:
            t_root_part = state.relative_pose(root, part)
            np.testing.assert_allclose(state.relative_pose(part, root), invert(t_root_part), atol=1e-9)
            for other in component:
                np.testing.assert_allclose(
                    state.relative_pose(root, other),
                    t_root_part @ state.relative_pose(part, other), atol=1e-9,
                )


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@given(data=st.data())
def test_union_and_difference(model, data):
    a = data.draw(states(model))
    b = data.draw(states(model))
    try:
        union = a | b
    except (ContactOccupiedError, InconsistentGeometryError):
        # Allowed only when the two really conflict: some contact is held by different joints.
        occupied_a, occupied_b = a.occupancy, b.occupancy
        clash = any(occupied_b.get(end) not in (None, joint) for end, joint in occupied_a.items())
        assert clash or a.joints | b.joints != a.joints  # geometric conflict needs new joints
        return
    assert union.joints >= a.joints | b.joints
    assert a.difference(b).joints <= a.joints | union.joints
    assert not (a.difference(b).joints & (b.joints - a.joints))


def test_states_are_immutable_hashable_and_pickle(chair):
    state = Action.connect(chair, [FRONT_LEFT]).apply(AssemblyState.empty(chair))
    with pytest.raises(AttributeError):
        state.joints = frozenset()
    assert {state: 1}[AssemblyState.from_joints(chair, [FRONT_LEFT])] == 1
    clone = pickle.loads(pickle.dumps(state))
    assert clone == state and clone.canonical_key() == state.canonical_key()


# ------------------------------------------------------------------------------- geometry
def test_finished_chair_is_physically_plausible(chair):
    from factorasm.assembly.labels import parse_paper_label, state_sequence
    from tests.conftest import CHAIR_BUILD

    rows = [parse_paper_label(t, start=2.0 * i, end=2.0 * i + 1) for i, t in enumerate(CHAIR_BUILD)]
    final = state_sequence(rows, chair)[-1]
    assert len(final.components) == 1
    poses = final.component_poses("left_side")
    # Sides 42 cm apart and parallel; rails at seat height in front of and behind the seat;
    # seat on the rails; backrest high between the uprights.
    np.testing.assert_allclose(poses["right_side"], np.eye(4) @ _translation(0.42, 0, 0), atol=1e-9)
    front, back = poses["front_beam"][:3, 3], poses["back_beam"][:3, 3]
    np.testing.assert_allclose(front, [0.21, 0.17, 0.40], atol=1e-9)
    np.testing.assert_allclose(back, [0.21, -0.17, 0.40], atol=1e-9)
    np.testing.assert_allclose(poses["seat"][:3, 3], [0.21, 0.0, 0.42], atol=1e-9)
    assert poses["backrest"][2, 3] > poses["seat"][2, 3] + 0.3


def _translation(x: float, y: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = (x, y, z)
    return pose


def test_inconsistent_cycle_names_the_closing_joint_and_the_mismatch(chair):
    frame = [
        FRONT_LEFT,
        J("right_side", "hole_1", "front_beam", "hole_2"),
        J("left_side", "hole_2", "back_beam", "hole_1"),
        J("right_side", "hole_2", "back_beam", "hole_2"),
        J("front_beam", "hole_3", "seat", "hole_1"),
    ]
    state = AssemblyState.from_joints(chair, frame)
    # The seat's rear hole on the rear rail, but turned half round: the seat cannot be there.
    turned = J("back_beam", "hole_3", "seat", "hole_2", 180)
    with pytest.raises(InconsistentGeometryError) as error:
        Action.connect(chair, [turned]).apply(state)
    message = str(error.value)
    assert str(turned) in message and "front_beam.hole_3-seat.hole_1" in message
    assert "mm" in message and "deg" in message
    # The same hole at twist 0 closes the cycle. A backrest turned front to back also closes
    # (a real builder's mistake), and sits where the right way round does, turned by pi.
    closed = Action.connect(chair, [J("back_beam", "hole_3", "seat", "hole_2")]).apply(state)
    reversed_backrest = [J("right_side", "hole_3", "backrest", "hole_1"), J("left_side", "hole_3", "backrest", "hole_2")]
    right_way = [J("left_side", "hole_3", "backrest", "hole_1"), J("right_side", "hole_3", "backrest", "hole_2")]
    turned_pose = Action.connect(chair, reversed_backrest).apply(closed).relative_pose("left_side", "backrest")
    pose = Action.connect(chair, right_way).apply(closed).relative_pose("left_side", "backrest")
    np.testing.assert_allclose(turned_pose[:3, 3], pose[:3, 3], atol=1e-9)
    np.testing.assert_allclose(turned_pose[:3, :3], pose[:3, :3] @ np.diag([-1.0, -1.0, 1.0]), atol=1e-9)
    with pytest.raises(InconsistentGeometryError):
        AssemblyState.from_joints(chair, frame + [turned])


def test_relative_pose_of_unconnected_parts_is_an_error(chair):
    state = AssemblyState.from_joints(chair, [FRONT_LEFT])
    with pytest.raises(NotConnectedError, match="seat"):
        state.relative_pose("left_side", "seat")
    np.testing.assert_allclose(state.relative_pose("left_side", "front_beam")[:3, 3], [0.21, 0.17, 0.40])


# ------------------------------------------------------------------------- typed errors
def test_occupied_contact_names_the_contact_and_the_holder(chair):
    state = AssemblyState.from_joints(chair, [FRONT_LEFT])
    with pytest.raises(ContactOccupiedError) as error:
        Action.connect(chair, [J("left_side", "hole_1", "back_beam", "hole_1")]).apply(state)
    assert "left_side.hole_1" in str(error.value) and str(FRONT_LEFT) in str(error.value)
    with pytest.raises(ContactOccupiedError, match="already holds"):
        Action.connect(chair, [FRONT_LEFT]).apply(state)


def test_disconnecting_a_missing_joint_names_it(chair):
    state = AssemblyState.from_joints(chair, [FRONT_LEFT])
    missing = J("left_side", "hole_2", "back_beam", "hole_1")
    with pytest.raises(JointNotFoundError, match=str(missing)):
        Action.disconnect(chair, [missing]).apply(state)


def test_joint_twists_must_be_whole_degrees():
    assert Joint("a", "c", "b", "d", 450).twist_deg == 90
    assert Joint("b", "d", "a", "c", 90) == Joint("a", "c", "b", "d", 90)
    with pytest.raises(ValueError, match="whole number"):
        Joint("a", "c", "b", "d", 90.5)
    with pytest.raises(ValueError, match="whole number"):
        Joint("a", "c", "b", "d", True)


def test_unknown_names_list_the_valid_choices(chair):
    with pytest.raises(UnknownPartError) as error:
        Action.connect(chair, [J("left_sid", "hole_1", "front_beam", "hole_1")])
    assert "left_sid" in str(error.value) and "left_side" in str(error.value)
    with pytest.raises(UnknownContactError) as error:
        Action.connect(chair, [J("left_side", "hole_9", "front_beam", "hole_1")])
    assert "hole_9" in str(error.value) and "hole_1, hole_2, hole_3" in str(error.value)


def test_kinds_that_do_not_mate_and_bad_twists_are_refused(chair):
    with pytest.raises(IncompatibleContactsError, match="rail_socket.*backrest_end|backrest_end.*rail_socket"):
        Action.connect(chair, [J("left_side", "hole_1", "backrest", "hole_1")])
    with pytest.raises(IncompatibleContactsError, match="twist 90"):
        Action.connect(chair, [J("left_side", "hole_1", "front_beam", "hole_1", 90)])
    with pytest.raises(IncompatibleContactsError, match="itself"):
        Action.connect(chair, [J("left_side", "hole_1", "left_side", "hole_2")])


# ------------------------------------------------------------------------------------ DUPLO
def test_duplo_stacking_engages_every_stud_underneath(duplo):
    one_stud = J("rect_1", "stud_1", "square_1", "anti_stud_1")
    action = Action.connect(duplo, [one_stud])
    # Square aligned on the rect's first two columns: 4 studs grip.
    assert len(action.added) == 4
    state = action.apply(AssemblyState.empty(duplo))
    np.testing.assert_allclose(state.relative_pose("rect_1", "square_1")[:3, 3], [-0.0159, 0, 0.0192], atol=1e-12)
    # A square over the far corner stud grips just that stud, or two when turned a quarter
    # so that it lies back over the rect.
    assert len(Action.connect(duplo, [J("rect_1", "stud_8", "square_2", "anti_stud_1", 0)]).added) == 1
    assert len(Action.connect(duplo, [J("rect_1", "stud_8", "square_2", "anti_stud_1", 90)]).added) == 2
    # A second brick cannot take studs the first one holds.
    with pytest.raises(ContactOccupiedError):
        Action.connect(duplo, [J("rect_1", "stud_2", "square_2", "anti_stud_1")]).apply(state)
    # Pulling a brick off at one stud releases all the studs it held.
    assert Action.disconnect(duplo, [one_stud]).apply(state) == AssemblyState.empty(duplo)
