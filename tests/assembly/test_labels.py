"""The labels.csv format: parsing, writing, validation against a model, and replaying labels."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from factorasm.assembly import Action, AssemblyState, Joint, load_model
from factorasm.assembly.labels import (
    COLUMNS,
    LabelRow,
    actions_from_labels,
    format_contacts,
    parse_contacts,
    parse_paper_label,
    read_labels,
    rows_for_action,
    state_sequence,
    write_labels,
)
from factorasm.errors import (
    ContactOccupiedError,
    FactorasmError,
    JointNotFoundError,
    LabelFormatError,
)

ROOT = Path(__file__).resolve().parents[2]
CHAIR = load_model(ROOT / "models" / "ikea_chair.toml")
DUPLO = load_model(ROOT / "models" / "duplo.toml")

HEADER = ",".join(COLUMNS)
CHAIR_PARTS = "back_beam, backrest, front_beam, left_side, right_side, seat"

# The chair build: both rails onto the left side, the right side onto both rails, the seat onto
# both rails (one action, two edges), the backrest between the uprights (one action, two edges).
CHAIR_BUILD = [
    "1.0,2.0,connect,left_side,front_beam,hole_1-hole_1",
    "2.5,3.0,connect,left_side,back_beam,hole_2-hole_1",
    "3.5,4.0,connect,right_side,front_beam,hole_1-hole_2",
    "4.5,5.0,connect,right_side,back_beam,hole_2-hole_2",
    "5.5,6.0,connect,seat,front_beam,hole_1-hole_3",
    "5.5,6.0,connect,seat,back_beam,hole_2-hole_3",
    "7.0,8.0,connect,backrest,left_side,hole_1-hole_3",
    "7.0,8.0,connect,right_side,backrest,hole_3-hole_2",
]
CHAIR_JOINTS = [
    Joint("left_side", "hole_1", "front_beam", "hole_1"),
    Joint("left_side", "hole_2", "back_beam", "hole_1"),
    Joint("right_side", "hole_1", "front_beam", "hole_2"),
    Joint("right_side", "hole_2", "back_beam", "hole_2"),
    Joint("seat", "hole_1", "front_beam", "hole_3"),
    Joint("seat", "hole_2", "back_beam", "hole_3"),
    Joint("backrest", "hole_1", "left_side", "hole_3"),
    Joint("right_side", "hole_3", "backrest", "hole_2"),
]


def write_csv(tmp_path: Path, *rows: str, header: str = HEADER, name: str = "labels.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def label_error(path: Path, model=None) -> LabelFormatError:
    with pytest.raises(LabelFormatError) as info:
        read_labels(path, model)
    return info.value


def assert_label_error(error: LabelFormatError, path: Path, line: int, field: str, *fragments: str) -> None:
    assert isinstance(error, FactorasmError) and isinstance(error, ValueError)
    assert error.line == line
    assert error.field == field
    assert Path(error.path) == path
    message = str(error)
    assert str(path) in message
    assert f"line {line}" in message
    assert f"field '{field}'" in message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def unnumbered(rows: list[LabelRow]) -> list[LabelRow]:
    return [dataclasses.replace(row, line=0) for row in rows]


# ----------------------------------------------------------------------- parsing pieces


def test_parse_paper_label() -> None:
    row = parse_paper_label("connect(left_side, front_beam, hole_1-hole_1)")
    assert row == LabelRow(0.0, 0.0, "connect", "left_side", "front_beam", (("hole_1", "hole_1", 0),))
    assert row.paper_form() == "connect(left_side, front_beam, hole_1-hole_1)"
    assert row.joints() == [Joint("left_side", "hole_1", "front_beam", "hole_1")]


def test_parse_paper_label_with_times_twist_and_two_pairs() -> None:
    row = parse_paper_label("  disconnect( rect_1 ,square_2,  stud_1-anti_stud_3@90 stud_2-anti_stud_4@90 ) ", 1.5, 2.5)
    assert (row.start, row.end, row.action, row.object, row.target) == (1.5, 2.5, "disconnect", "rect_1", "square_2")
    assert row.contacts == (("stud_1", "anti_stud_3", 90), ("stud_2", "anti_stud_4", 90))
    assert row.paper_form() == "disconnect(rect_1, square_2, stud_1-anti_stud_3@90 stud_2-anti_stud_4@90)"
    assert row.joints()[0] == Joint("rect_1", "stud_1", "square_2", "anti_stud_3", 90)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("attach(left_side, front_beam, hole_1-hole_1)", "connect, disconnect"),
        ("connect(left_side, hole_1-hole_1)", "action(object, target, contacts)"),
        ("connect left_side front_beam hole_1-hole_1", "action(object, target, contacts)"),
        ("connect(left_side, front_beam, hole_1)", "malformed contact pair"),
        ("connect(left_side, front_beam, )", "no contact pair"),
    ],
)
def test_parse_paper_label_rejects(text: str, fragment: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_paper_label(text)
    assert fragment in str(info.value)


def test_parse_contacts_with_twist() -> None:
    assert parse_contacts("stud_1-anti_stud_3@90") == (("stud_1", "anti_stud_3", 90),)
    assert parse_contacts("stud_1-anti_stud_3@-90") == (("stud_1", "anti_stud_3", 270),)
    assert parse_contacts("stud_1-anti_stud_3@360") == (("stud_1", "anti_stud_3", 0),)
    assert parse_contacts("a.1-b@0; c-d@180") == (("a.1", "b", 0), ("c", "d", 180))


def test_format_contacts_omits_zero_twist() -> None:
    assert format_contacts([("hole_1", "hole_3", 0), ("stud_1", "anti_stud_2", 90)]) == "hole_1-hole_3 stud_1-anti_stud_2@90"
    text = "stud_1-anti_stud_3@90 stud_2-anti_stud_4"
    assert format_contacts(parse_contacts(text)) == text


# ------------------------------------------------------------------------- round trip


def test_round_trip(tmp_path: Path) -> None:
    rows = [
        LabelRow(0.0, 0.0, "connect", "left_side", "front_beam", (("hole_1", "hole_1", 0),)),
        LabelRow(1.0 / 3.0, 2.123456789, "connect", "rect_1", "square_2", (("stud_1", "anti_stud_3", 90), ("stud_2", "anti_stud_4", 90))),
        LabelRow(2.123456789, 1e6 + 0.1, "disconnect", "seat", "back_beam", (("hole_2", "hole_3", 180),)),
    ]
    path = tmp_path / "labels.csv"
    write_labels(path, rows)
    assert path.read_text().splitlines()[0] == HEADER
    written = path.read_bytes()  # lines end with \n alone, as every table factorasm writes
    assert b"\r" not in written and written.count(b"\n") == len(rows) + 1
    back = read_labels(path)
    assert unnumbered(back) == rows
    assert [row.line for row in back] == [2, 3, 4]
    # Writing what was read gives the same file.
    again = tmp_path / "again.csv"
    write_labels(again, back)
    assert again.read_text() == path.read_text()


NAMES = st.from_regex(r"[A-Za-z0-9_.]{1,10}", fullmatch=True)
LABEL_ROWS = st.builds(
    lambda start, length, action, obj, target, contacts: LabelRow(start, start + length, action, obj, target, tuple(contacts)),
    st.floats(0.0, 1e5, allow_nan=False, allow_infinity=False),
    st.floats(0.0, 1e3, allow_nan=False, allow_infinity=False),
    st.sampled_from(["connect", "disconnect"]),
    NAMES,
    NAMES,
    st.lists(st.tuples(NAMES, NAMES, st.integers(0, 359)), min_size=1, max_size=3),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(LABEL_ROWS, max_size=6))
def test_round_trip_property(tmp_path: Path, rows: list[LabelRow]) -> None:
    path = tmp_path / "labels.csv"
    write_labels(path, rows)
    back = read_labels(path)
    assert unnumbered(back) == rows
    assert [row.line for row in back] == list(range(2, 2 + len(rows)))


def test_read_with_reordered_columns_and_blank_lines(tmp_path: Path) -> None:
    path = write_csv(
        tmp_path,
        "",
        " left_side , front_beam , hole_1-hole_1 , connect , 1.5 , 2",
        "",
        "left_side,back_beam,hole_2-hole_1,connect,3,4",
        header="object,target,contacts,action,start,end",
    )
    rows = read_labels(path, CHAIR)
    assert rows == [
        LabelRow(1.5, 2.0, "connect", "left_side", "front_beam", (("hole_1", "hole_1", 0),), 3),
        LabelRow(3.0, 4.0, "connect", "left_side", "back_beam", (("hole_2", "hole_1", 0),), 5),
    ]


def test_read_chair_build_validates_against_model(tmp_path: Path) -> None:
    rows = read_labels(write_csv(tmp_path, *CHAIR_BUILD), CHAIR)
    assert len(rows) == len(CHAIR_BUILD)
    assert [j for row in rows for j in row.joints()] == CHAIR_JOINTS


# -------------------------------------------------------------------------- file errors


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "labels.csv"
    path.write_text("")
    assert_label_error(label_error(path), path, 1, "header", "empty file", HEADER)


@pytest.mark.parametrize("column", COLUMNS)
def test_missing_column_in_header(tmp_path: Path, column: str) -> None:
    header = ",".join(c for c in COLUMNS if c != column)
    path = write_csv(tmp_path, "1,2,connect,a,b", header=header)
    assert_label_error(label_error(path), path, 1, "header", f"missing column(s) {column}", HEADER)


@pytest.mark.parametrize("row", ["1.0,2.0,connect,left_side,front_beam", "1.0,2.0,connect,left_side,front_beam,hole_1-hole_1,extra"])
def test_wrong_number_of_fields(tmp_path: Path, row: str) -> None:
    path = write_csv(tmp_path, CHAIR_BUILD[0], row)
    fields = row.count(",") + 1
    assert_label_error(label_error(path), path, 3, "(row)", f"has {fields} fields", "the header has 6")


@pytest.mark.parametrize("value", ["abc", "", "1s", "1:30"])
def test_non_numeric_start(tmp_path: Path, value: str) -> None:
    path = write_csv(tmp_path, CHAIR_BUILD[0], f"{value},2.0,connect,left_side,back_beam,hole_2-hole_1")
    assert_label_error(label_error(path), path, 3, "start", "not a number", repr(value))


def test_non_numeric_end(tmp_path: Path) -> None:
    path = write_csv(tmp_path, "1.0,soon,connect,left_side,front_beam,hole_1-hole_1")
    assert_label_error(label_error(path), path, 2, "end", "not a number", "'soon'")


@pytest.mark.parametrize(
    ("start", "end", "field"),
    [("-1", "2", "start"), ("-0.001", "2", "start"), ("inf", "inf", "start"), ("nan", "2", "start"),
     ("1", "inf", "end"), ("1", "-inf", "end"), ("1", "nan", "end")],
)
def test_negative_or_infinite_time(tmp_path: Path, start: str, end: str, field: str) -> None:
    path = write_csv(tmp_path, f"{start},{end},connect,left_side,front_beam,hole_1-hole_1")
    assert_label_error(label_error(path), path, 2, field, "finite time >= 0")


def test_end_before_start(tmp_path: Path) -> None:
    path = write_csv(tmp_path, CHAIR_BUILD[0], CHAIR_BUILD[1], "5.0,4.5,connect,right_side,front_beam,hole_1-hole_2")
    assert_label_error(label_error(path), path, 4, "end", "before start")


def test_zero_length_interval_is_allowed(tmp_path: Path) -> None:
    rows = read_labels(write_csv(tmp_path, "0,0,connect,left_side,front_beam,hole_1-hole_1"))
    assert (rows[0].start, rows[0].end) == (0.0, 0.0)


@pytest.mark.parametrize("action", ["attach", "Connect", "connect()", ""])
def test_unknown_action(tmp_path: Path, action: str) -> None:
    path = write_csv(tmp_path, f"1.0,2.0,{action},left_side,front_beam,hole_1-hole_1")
    assert_label_error(label_error(path), path, 2, "action", "unknown action", "valid: connect, disconnect")


@pytest.mark.parametrize(
    ("contacts", "fragment"),
    [
        ("hole_1", "'hole_1'"),
        ("hole_1-", "'hole_1-'"),
        ("-hole_1", "'-hole_1'"),
        ("hole_1-hole_2-hole_3", "'hole_1-hole_2-hole_3'"),
        ("hole_1-hole_2@ninety", "'hole_1-hole_2@ninety'"),
        ("hole_1-hole_2@9.5", "'hole_1-hole_2@9.5'"),
        ("hole_1-hole_1 hole_2:hole_2", "'hole_2:hole_2'"),
        ("", "no contact pair"),
    ],
)
def test_malformed_contacts_token(tmp_path: Path, contacts: str, fragment: str) -> None:
    path = write_csv(tmp_path, f"1.0,2.0,connect,left_side,front_beam,{contacts}")
    assert_label_error(label_error(path), path, 2, "contacts", fragment)


# ------------------------------------------------------------------ errors with a model


def test_unknown_parts_pass_without_a_model(tmp_path: Path) -> None:
    rows = read_labels(write_csv(tmp_path, "1.0,2.0,connect,left_leg,front_beam,hole_1-hole_9"))
    assert rows[0].object == "left_leg"


@pytest.mark.parametrize(
    ("row", "field", "part"),
    [
        ("1.0,2.0,connect,left_leg,front_beam,hole_1-hole_1", "object", "left_leg"),
        ("1.0,2.0,connect,left_side,middle_beam,hole_1-hole_1", "target", "middle_beam"),
        ("1.0,2.0,connect,left_leg,middle_beam,hole_1-hole_1", "object", "left_leg"),
    ],
)
def test_unknown_part(tmp_path: Path, row: str, field: str, part: str) -> None:
    path = write_csv(tmp_path, CHAIR_BUILD[0], row)
    assert_label_error(label_error(path, CHAIR), path, 3, field, f"unknown part '{part}'", f"valid parts: {CHAIR_PARTS}")


@pytest.mark.parametrize(
    ("contacts", "part", "contact", "valid"),
    [
        ("hole_4-hole_1", "left_side", "hole_4", "hole_1, hole_2, hole_3"),
        ("hole_1-hole_9", "front_beam", "hole_9", "hole_1, hole_2, hole_3"),
    ],
)
def test_unknown_contact(tmp_path: Path, contacts: str, part: str, contact: str, valid: str) -> None:
    path = write_csv(tmp_path, f"1.0,2.0,connect,left_side,front_beam,{contacts}")
    error = label_error(path, CHAIR)
    assert_label_error(error, path, 2, "contacts", f"part '{part}' has no contact point '{contact}'", f"valid contacts: {valid}")


def test_unknown_contact_on_second_pair(tmp_path: Path) -> None:
    path = write_csv(tmp_path, "1.0,2.0,connect,seat,front_beam,hole_1-hole_3 hole_3-hole_3")
    assert_label_error(label_error(path, CHAIR), path, 2, "contacts", "part 'seat' has no contact point 'hole_3'", "hole_1, hole_2")


def test_contact_kinds_that_do_not_mate(tmp_path: Path) -> None:
    path = write_csv(tmp_path, CHAIR_BUILD[0], "2.0,3.0,connect,left_side,backrest,hole_2-hole_1")
    error = label_error(path, CHAIR)
    assert_label_error(error, path, 3, "contacts", "do not mate", "'rail_socket'", "'backrest_end'", "backrest.hole_1-left_side.hole_2")


def test_twist_the_rule_forbids(tmp_path: Path) -> None:
    assert read_labels(write_csv(tmp_path, "1,2,connect,seat,front_beam,hole_1-hole_3@180"), CHAIR)[0].contacts == (
        ("hole_1", "hole_3", 180),
    )
    path = write_csv(tmp_path, "1,2,connect,seat,front_beam,hole_1-hole_3@90")
    assert_label_error(label_error(path, CHAIR), path, 2, "contacts", "twist 90", "allowed: [0, 180]")


def test_part_joined_to_itself(tmp_path: Path) -> None:
    path = write_csv(tmp_path, "1,2,connect,front_beam,front_beam,hole_1-hole_2")
    assert_label_error(label_error(path, CHAIR), path, 2, "contacts", "to itself")


def test_actions_from_labels_names_source_and_line(tmp_path: Path) -> None:
    rows = [LabelRow(1.0, 2.0, "connect", "left_side", "wheel", (("hole_1", "hole_1", 0),), 7)]
    with pytest.raises(LabelFormatError) as info:
        actions_from_labels(rows, CHAIR, source="take_3/labels.csv")
    assert (info.value.line, info.value.field) == (7, "target")
    assert "take_3/labels.csv" in str(info.value) and "valid parts: " + CHAIR_PARTS in str(info.value)


# ---------------------------------------------------------------------- state sequences


def test_state_sequence_replays_the_chair_build(tmp_path: Path) -> None:
    path = write_csv(tmp_path, *CHAIR_BUILD)
    states = state_sequence(read_labels(path, CHAIR), CHAIR, source=path)
    # Six actions: four single edges, then the seat and the backrest with two edges each.
    assert len(states) == 7
    assert states[0] == AssemblyState.empty(CHAIR)
    assert [len(s) for s in states] == [0, 1, 2, 3, 4, 6, 8]
    assert states[1].joints == {CHAIR_JOINTS[0]}
    assert states[4].joints == set(CHAIR_JOINTS[:4])
    assert states[-1].joints == set(CHAIR_JOINTS)
    assert states[-1] == AssemblyState.from_joints(CHAIR, CHAIR_JOINTS)
    assert states[-1].components == (tuple(CHAIR.part_names),)
    assert states[2].components == (("left_side", "front_beam", "back_beam"), ("right_side",), ("seat",), ("backrest",))
    # The side frames' inner faces are 0.42 m apart, the seat 2 cm above the rails.
    np.testing.assert_allclose(states[-1].relative_pose("left_side", "right_side"), np.eye(4) + _translation(0.42, 0, 0), atol=1e-9)
    np.testing.assert_allclose(states[-1].relative_pose("front_beam", "seat")[:3, 3], [0.0, -0.17, 0.02], atol=1e-9)


def _translation(x: float, y: float, z: float) -> np.ndarray:
    matrix = np.zeros((4, 4))
    matrix[:3, 3] = (x, y, z)
    return matrix


def test_state_sequence_from_initial_state(tmp_path: Path) -> None:
    initial = AssemblyState.from_joints(CHAIR, CHAIR_JOINTS[:4])
    rows = read_labels(write_csv(tmp_path, *CHAIR_BUILD[4:]), CHAIR)
    states = state_sequence(rows, CHAIR, initial=initial)
    assert states[0] is initial
    assert states[-1].joints == set(CHAIR_JOINTS)


def test_disconnect_of_missing_joint(tmp_path: Path) -> None:
    path = write_csv(
        tmp_path,
        CHAIR_BUILD[0],
        CHAIR_BUILD[1],
        "3.0,4.0,disconnect,left_side,front_beam,hole_1-hole_1",
        "5.0,6.0,disconnect,left_side,front_beam,hole_1-hole_1",
    )
    rows = read_labels(path, CHAIR)
    with pytest.raises(JointNotFoundError) as info:
        state_sequence(rows, CHAIR, source=path)
    message = str(info.value)
    assert str(path) in message
    assert "line 5" in message
    assert "cannot disconnect front_beam.hole_1-left_side.hole_1" in message
    # The first disconnect (line 4) was fine: the prefix replays.
    assert state_sequence(rows[:3], CHAIR, source=path)[-1].joints == {CHAIR_JOINTS[1]}


def test_connect_to_occupied_contact(tmp_path: Path) -> None:
    path = write_csv(tmp_path, CHAIR_BUILD[0], "3.0,4.0,connect,left_side,back_beam,hole_1-hole_1")
    with pytest.raises(ContactOccupiedError) as info:
        state_sequence(read_labels(path, CHAIR), CHAIR, source=path)
    message = str(info.value)
    assert str(path) in message and "line 3" in message
    assert "left_side.hole_1" in message and "occupied" in message


def test_connect_same_joint_twice(tmp_path: Path) -> None:
    path = write_csv(tmp_path, CHAIR_BUILD[0], "3.0,4.0,connect,front_beam,left_side,hole_1-hole_1")
    with pytest.raises(ContactOccupiedError) as info:
        state_sequence(read_labels(path, CHAIR), CHAIR, source=path)
    assert "line 3" in str(info.value) and "already holds this joint" in str(info.value)


def test_error_in_a_group_names_all_its_lines(tmp_path: Path) -> None:
    path = write_csv(tmp_path, CHAIR_BUILD[0], "3.0,4.0,connect,seat,front_beam,hole_1-hole_3", "3.0,4.0,connect,left_side,back_beam,hole_1-hole_1")
    with pytest.raises(ContactOccupiedError) as info:
        state_sequence(read_labels(path, CHAIR), CHAIR, source=path)
    assert "line 3, 4" in str(info.value)


# --------------------------------------------------------------------- grouping actions


def test_rows_with_equal_interval_form_one_action(tmp_path: Path) -> None:
    path = write_csv(tmp_path, *CHAIR_BUILD)
    actions = actions_from_labels(read_labels(path, CHAIR), CHAIR, source=path)
    assert len(actions) == 6
    assert [a.lines for a in actions] == [(2,), (3,), (4,), (5,), (6, 7), (8, 9)]
    assert [(a.start, a.end) for a in actions] == [(1.0, 2.0), (2.5, 3.0), (3.5, 4.0), (4.5, 5.0), (5.5, 6.0), (7.0, 8.0)]
    seat = actions[4].action
    assert seat.kind == "connect"
    assert seat.added == {CHAIR_JOINTS[4], CHAIR_JOINTS[5]}
    assert seat.removed == frozenset()
    assert seat.edges == (("back_beam", "seat"), ("front_beam", "seat"))


def test_equal_intervals_group_only_when_consecutive() -> None:
    rows = [parse_paper_label(text, s, e) for text, s, e in [
        ("connect(left_side, front_beam, hole_1-hole_1)", 1.0, 2.0),
        ("connect(left_side, back_beam, hole_2-hole_1)", 3.0, 4.0),
        ("connect(right_side, front_beam, hole_1-hole_2)", 1.0, 2.0),
    ]]
    assert len(actions_from_labels(rows, CHAIR)) == 3
    rows_same_start = [dataclasses.replace(rows[0], end=2.0), dataclasses.replace(rows[1], start=1.0, end=2.5)]
    assert len(actions_from_labels(rows_same_start, CHAIR)) == 2


def test_connect_and_disconnect_in_one_interval_is_compound(tmp_path: Path) -> None:
    """The front rail moves from the left side's front hole to its rear hole in one interval."""
    path = write_csv(
        tmp_path,
        CHAIR_BUILD[0],
        "3.0,4.0,disconnect,left_side,front_beam,hole_1-hole_1",
        "3.0,4.0,connect,left_side,front_beam,hole_2-hole_1",
    )
    rows = read_labels(path, CHAIR)
    actions = actions_from_labels(rows, CHAIR, source=path)
    assert len(actions) == 2
    move = actions[1]
    assert isinstance(move.action, Action)
    assert move.action.kind == "compound"
    assert move.lines == (3, 4)
    assert move.action.removed == {Joint("left_side", "hole_1", "front_beam", "hole_1")}
    assert move.action.added == {Joint("left_side", "hole_2", "front_beam", "hole_1")}
    states = state_sequence(rows, CHAIR, source=path)
    assert states[-1].joints == {Joint("left_side", "hole_2", "front_beam", "hole_1")}


def test_compound_action_reuses_the_contact_it_frees(tmp_path: Path) -> None:
    """Removing happens before adding, whatever the row order: a freed contact may be reused."""
    path = write_csv(
        tmp_path,
        CHAIR_BUILD[0],
        "3.0,4.0,connect,left_side,back_beam,hole_1-hole_1",
        "3.0,4.0,disconnect,left_side,front_beam,hole_1-hole_1",
    )
    states = state_sequence(read_labels(path, CHAIR), CHAIR, source=path)
    assert states[-1].joints == {Joint("left_side", "hole_1", "back_beam", "hole_1")}
    assert (states[-1] - states[1]).kind == "compound"


def test_duplo_label_engages_every_covered_stud(tmp_path: Path) -> None:
    """One labelled stud pair of an engage_all rule becomes every gripping stud pair."""
    path = write_csv(tmp_path, "1,2,connect,square_1,square_2,stud_1-anti_stud_1")
    rows = read_labels(path, DUPLO)
    (labelled,) = actions_from_labels(rows, DUPLO, source=path)
    assert labelled.action.added == {
        Joint("square_1", f"stud_{k}", "square_2", f"anti_stud_{k}") for k in range(1, 5)
    }


# ---------------------------------------------------------------------- rows_for_action


def test_rows_for_action_replays_the_chair_build(tmp_path: Path) -> None:
    states = state_sequence(read_labels(write_csv(tmp_path, *CHAIR_BUILD), CHAIR), CHAIR)
    rows = []
    for k, (before, after) in enumerate(itertools.pairwise(states)):
        rows += rows_for_action(after - before, float(k), k + 0.5)
    assert {(r.start, r.end) for r in rows} == {(float(k), k + 0.5) for k in range(6)}
    assert all(r.action == "connect" for r in rows)
    replayed = state_sequence(rows, CHAIR)
    assert replayed == states
    # And through the file format.
    path = tmp_path / "written.csv"
    write_labels(path, rows)
    assert state_sequence(read_labels(path, CHAIR), CHAIR, source=path) == states


def test_rows_for_compound_action() -> None:
    before = AssemblyState.from_joints(CHAIR, CHAIR_JOINTS[:4])
    # Not a physically useful move, but a valid compound action: one joint out, another in.
    after = AssemblyState.from_joints(CHAIR, [*CHAIR_JOINTS[1:4], CHAIR_JOINTS[4]])
    action = after - before
    assert action.kind == "compound"
    rows = rows_for_action(action, 10.0, 12.0)
    assert [r.action for r in rows] == ["disconnect", "connect"]
    assert all((r.start, r.end) == (10.0, 12.0) for r in rows)
    (labelled,) = actions_from_labels(rows, CHAIR)
    assert labelled.action == action
    assert state_sequence(rows, CHAIR, initial=before)[-1] == after


def test_rows_for_action_groups_joints_by_edge() -> None:
    action = Action.connect(CHAIR, CHAIR_JOINTS[4:6] + CHAIR_JOINTS[6:8])
    rows = rows_for_action(action, 0.0, 1.0)
    assert len(rows) == 4
    assert sorted(r.paper_form() for r in rows) == sorted(
        [
            "connect(front_beam, seat, hole_3-hole_1)",
            "connect(back_beam, seat, hole_3-hole_2)",
            "connect(backrest, left_side, hole_1-hole_3)",
            "connect(backrest, right_side, hole_2-hole_3)",
        ]
    )


def test_rows_for_duplo_action_keep_twists(tmp_path: Path) -> None:
    before = AssemblyState.empty(DUPLO)
    after = AssemblyState.from_joints(DUPLO, [Joint("rect_1", "stud_1", "square_1", "anti_stud_1", 90)])
    rows = rows_for_action(after - before, 0.0, 1.0)
    assert len(rows) == 1 and all(t == 90 for _, _, t in rows[0].contacts)
    path = tmp_path / "duplo.csv"
    write_labels(path, rows)
    assert "@90" in path.read_text()
    assert state_sequence(read_labels(path, DUPLO), DUPLO)[-1] == after
