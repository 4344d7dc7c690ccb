"""The algebra on real sequences nobody here wrote: Assembly101 attach/detach logs."""

from __future__ import annotations

from collections import defaultdict

import pytest

from factorasm.assembly import AssemblyState
from factorasm.data.readers.assembly101 import (
    coverage_report,
    part_level_model,
    read_assembly101,
    replay,
    row_joint,
    toy_of,
)
from factorasm.errors import (
    ContactOccupiedError,
    IncompatibleContactsError,
    JointNotFoundError,
    LabelFormatError,
)
from tests.conftest import shared_folder

pytestmark = pytest.mark.shared


@pytest.fixture(scope="module")
def sequences():
    folder = shared_folder("assembly101-mistake")
    malformed: list[LabelFormatError] = []
    by_toy = defaultdict(list)
    for path in sorted(folder.glob("*.csv")):
        by_toy[toy_of(path)].append((path, read_assembly101(path, malformed)))
    return by_toy, malformed


def test_every_sequence_replays_consistently_with_an_independent_pair_set(sequences):
    """Replay every log; an independent simulation with a set of attached pairs predicts the
    state reached, which rows are refused, and with which error."""
    by_toy, _ = sequences
    assert sum(len(v) for v in by_toy.values()) == 328
    refused = defaultdict(int)
    for toy, items in by_toy.items():
        model = part_level_model(toy, [rows for _, rows in items])
        for path, rows in items:
            result = replay(rows, model)
            attached: set[frozenset[str]] = set()
            expected_refusals = []
            for row in rows:
                pair = frozenset((row.this, row.that))
                if row.verb == "position":
                    continue
                if row.this == row.that:
                    expected_refusals.append((row.line, IncompatibleContactsError))
                elif row.verb == "attach" and pair in attached:
                    expected_refusals.append((row.line, ContactOccupiedError))
                elif row.verb == "detach" and pair not in attached:
                    expected_refusals.append((row.line, JointNotFoundError))
                else:
                    (attached.add if row.verb == "attach" else attached.discard)(pair)
            assert [(row.line, type(error)) for row, error in result.rejected] == expected_refusals, path
            final = result.states[-1]
            assert {frozenset(j.parts) for j in final.joints} == attached, path
            # Every state change is recovered as the difference of consecutive states.
            for before, after, action, row in zip(result.states, result.states[1:], result.actions, result.applied):
                assert after - before == action
                assert action.kind == ("connect" if row.verb == "attach" else "disconnect")
                assert (row_joint(row) in after.joints) == (row.verb == "attach")
            for _, error in result.rejected:
                refused[type(error).__name__] += 1
    # The logs do contain detaches of what is not attached (the point).
    assert refused["JointNotFoundError"] > 0 and refused["ContactOccupiedError"] > 0


def test_the_malformed_real_row_is_named_by_file_line_and_field(sequences):
    _, malformed = sequences
    assert len(malformed) == 1
    error = malformed[0]
    assert error.line == 6 and error.field == "verb" and "9033-c02a" in str(error.path)
    with pytest.raises(LabelFormatError, match="line 6, field 'verb'"):
        read_assembly101(error.path)


def test_coverage_report_counts_add_up():
    report = coverage_report(shared_folder("assembly101-mistake"))
    rejected = sum(report["rows_rejected"].values())
    assert report["sequences"] == 328 and report["toys"] == 101
    assert report["rows"] == report["rows_applied"] + rejected + report["rows_position_skipped"] + len(report["rows_malformed"])
    assert report["rows"] == 3964  # the count the data's SOURCE.md states
    assert 0 < report["sequences_reaching_a_state_no_other_sequence_of_the_toy_reaches"] <= report["sequences_in_toys_with_2_or_more"]
    assert report["distinct_states_per_toy_summed"] >= report["toys"]


def test_replay_handles_a_hand_made_log(tmp_path):
    log = tmp_path / "nusar-2021_action_both_9999-z01a_9999_user_id_2021-01-01_000000.csv"
    log.write_text(
        "0,10,attach,wheel,chassis,correct,\n"
        "10,20,detach,cabin,chassis,mistake,never attached\n"
        "20,30,attach,cabin,chassis,correct,\n"
        "30,40,attach,wheel,chassis,mistake,again\n"
        "40,50,detach,wheel,chassis,correction,\n"
    )
    rows = read_assembly101(log)
    assert toy_of(log) == "z01a"
    model = part_level_model("z01a", [rows])
    result = replay(rows, model)
    assert [type(e) for _, e in result.rejected] == [JointNotFoundError, ContactOccupiedError]
    assert [len(s) for s in result.states] == [0, 1, 2, 1]
    assert result.states[-1] == AssemblyState.from_joints(model, [row_joint(rows[2])])
