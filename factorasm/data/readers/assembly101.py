"""Assembly101 attach/detach logs (Sener et al., CVPR 2022; Ding et al., arXiv 2307.16453).

Each sequence is a header-less CSV, one action per row::

    start_frame, end_frame, verb, this, that, label[, remark]

with ``verb`` one of ``attach``, ``detach``, ``position`` (30 fps; ``label`` is ``correct``,
``mistake`` or ``correction``). The logs name parts only, no contact points, so
:func:`part_level_model` builds a topology-only model per toy: each pair of parts that is ever
attached gets one dedicated contact on each side (``to_<other part>``), so attaching a pair twice
occupies a contact and detaching a pair that is not attached names a missing joint.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from factorasm.assembly import Action, AssemblyModel, AssemblyState, Joint
from factorasm.assembly.parts import ContactPoint, MatingRule, PartType
from factorasm.errors import AssemblyError, LabelFormatError

VERBS = ("attach", "detach", "position")
_FILE_NAME = re.compile(r"^nusar-\d+_action_both_(?P<actor>\d+)-(?P<toy>[a-z]\d+[a-z]?)_")


@dataclass(frozen=True)
class Assembly101Row:
    """One logged action; ``this``/``that`` have spaces replaced by underscores."""

    start_frame: int
    end_frame: int
    verb: str
    this: str
    that: str
    label: str
    remark: str
    line: int


def read_assembly101(
    path: str | Path, malformed: list[LabelFormatError] | None = None
) -> list[Assembly101Row]:
    """Read one sequence file.

    A malformed row raises ``LabelFormatError`` (file, line, field); if a ``malformed`` list
    is given, the error is appended there instead and the row is left out.
    """
    path = Path(path)
    rows = []
    with path.open(newline="") as handle:
        for line, record in enumerate(csv.reader(handle), start=1):
            if not record:
                continue
            try:
                rows.append(_parse_row(path, line, record))
            except LabelFormatError as error:
                if malformed is None:
                    raise
                malformed.append(error)
    return rows


def _parse_row(path: Path, line: int, record: list[str]) -> Assembly101Row:
    if len(record) not in (6, 7):
        raise LabelFormatError(path, line, "(row)", f"has {len(record)} fields, expected 6 or 7")
    frames = []
    for name, text in (("start_frame", record[0]), ("end_frame", record[1])):
        try:
            frames.append(int(text))
        except ValueError:
            raise LabelFormatError(path, line, name, f"not an integer frame: {text!r}") from None
    if frames[1] < frames[0]:
        raise LabelFormatError(path, line, "end_frame", f"{frames[1]} is before start {frames[0]}")
    verb = record[2].strip()
    if verb not in VERBS:
        raise LabelFormatError(path, line, "verb", f"unknown verb {verb!r}; valid: {', '.join(VERBS)}")
    this, that = (record[i].strip().replace(" ", "_") for i in (3, 4))
    if not this or not that:
        raise LabelFormatError(path, line, "this" if not this else "that", "empty part name")
    remark = record[6].strip() if len(record) == 7 else ""
    return Assembly101Row(frames[0], frames[1], verb, this, that, record[5].strip(), remark, line)


def toy_of(path: str | Path) -> str:
    """The toy id in a sequence file name (``...-c03f_...`` gives ``c03f``)."""
    match = _FILE_NAME.match(Path(path).name)
    if match is None:
        raise ValueError(f"{path}: not an Assembly101 sequence file name")
    return match["toy"]


def _contact_name(other: str) -> str:
    return f"to_{other}"


def part_level_model(name: str, sequences: Iterable[Sequence[Assembly101Row]]) -> AssemblyModel:
    """A topology-only model of every part and attached pair in ``sequences`` (see module doc)."""
    partners: dict[str, set[str]] = {}
    for rows in sequences:
        for row in rows:
            partners.setdefault(row.this, set())
            partners.setdefault(row.that, set())
            if row.verb in ("attach", "detach") and row.this != row.that:
                partners[row.this].add(row.that)
                partners[row.that].add(row.this)
    types = {
        part: PartType(
            part,
            [ContactPoint(_contact_name(other), _pair_kind(part, other)) for other in sorted(others)],
        )
        for part, others in partners.items()
    }
    rules = {
        _pair_kind(a, b): MatingRule((_pair_kind(a, b), _pair_kind(a, b)))
        for a, others in partners.items() for b in others
    }
    return AssemblyModel(name, types, {p: p for p in sorted(partners)}, rules.values())


def _pair_kind(a: str, b: str) -> str:
    return "|".join(sorted((a, b)))


def row_joint(row: Assembly101Row) -> Joint:
    """The part-level joint an attach/detach row names."""
    return Joint(row.this, _contact_name(row.that), row.that, _contact_name(row.this))


@dataclass
class Replay:
    """The outcome of replaying one sequence.

    ``states[k]`` is the state after the k-th applied action (``states[0]`` empty);
    ``applied`` the rows that changed the state; ``rejected`` the rows the algebra refused,
    with the error; ``skipped`` the ``position`` rows (no structural change).
    """

    states: list[AssemblyState]
    applied: list[Assembly101Row] = field(default_factory=list)
    actions: list[Action] = field(default_factory=list)
    rejected: list[tuple[Assembly101Row, AssemblyError]] = field(default_factory=list)
    skipped: list[Assembly101Row] = field(default_factory=list)


def replay(rows: Sequence[Assembly101Row], model: AssemblyModel) -> Replay:
    """Apply attach rows as connects and detach rows as disconnects, in order.

    A row the algebra refuses (detaching what is not attached, attaching what is, attaching a
    part to itself) is recorded
    in ``rejected`` and the state stays as it was, as the builder's real assembly did.
    """
    result = Replay(states=[AssemblyState.empty(model)])
    for row in rows:
        if row.verb == "position":
            result.skipped.append(row)
            continue
        build = Action.connect if row.verb == "attach" else Action.disconnect
        try:
            action = build(model, [row_joint(row)])
            state = action.apply(result.states[-1])
        except AssemblyError as error:
            result.rejected.append((row, error))
            continue
        result.states.append(state)
        result.applied.append(row)
        result.actions.append(action)
    return result


def coverage_report(directory: str | Path) -> dict[str, object]:
    """Replay every sequence in ``directory`` on one part-level model per toy and count.

    Returns sequence, toy and row counts; rows applied, rejected (by error class), skipped
    (``position``) and malformed; distinct states per toy up to symmetry (summed); and, among
    toys with at least two sequences, how many sequences reach a state that no other sequence
    of the same toy reaches.
    """
    files = sorted(Path(directory).glob("*.csv"))
    malformed: list[LabelFormatError] = []
    by_toy: dict[str, list[list[Assembly101Row]]] = {}
    for path in files:
        by_toy.setdefault(toy_of(path), []).append(read_assembly101(path, malformed))
    applied = skipped = rows_total = 0
    rejected: dict[str, int] = {}
    distinct_states = 0
    multi_sequence = unique_reaching = 0
    for toy, sequences in sorted(by_toy.items()):
        model = part_level_model(toy, sequences)
        reached = []
        for rows in sequences:
            result = replay(rows, model)
            rows_total += len(rows)
            applied += len(result.applied)
            skipped += len(result.skipped)
            for _, error in result.rejected:
                rejected[type(error).__name__] = rejected.get(type(error).__name__, 0) + 1
            reached.append({state.canonical_key() for state in result.states})
        distinct_states += len(set().union(*reached))
        if len(sequences) >= 2:
            for i, keys in enumerate(reached):
                multi_sequence += 1
                others = set().union(*(k for j, k in enumerate(reached) if j != i))
                unique_reaching += bool(keys - others)
    return {
        "sequences": len(files),
        "toys": len(by_toy),
        "rows": rows_total + len(malformed),
        "rows_applied": applied,
        "rows_rejected": rejected,
        "rows_position_skipped": skipped,
        "rows_malformed": [str(error) for error in malformed],
        "distinct_states_per_toy_summed": distinct_states,
        "sequences_in_toys_with_2_or_more": multi_sequence,
        "sequences_reaching_a_state_no_other_sequence_of_the_toy_reaches": unique_reaching,
    }
