"""Action labels in the paper's format: ``action(object, target, contact points)``, one edge
per row (paper, Sec. V-A: "the partial kinematic graph that defines an action is annotated one
edge at a time").

On disk, ``labels.csv`` has the header ``start,end,action,object,target,contacts``:

- ``start``, ``end``: seconds from the start of the recording, ``0 <= start <= end``;
- ``action``: ``connect`` or ``disconnect``;
- ``object``, ``target``: part names of the model;
- ``contacts``: one or more ``object_contact-target_contact`` pairs separated by spaces, each
  optionally followed by ``@twist`` in whole degrees (``stud_1-anti_stud_3@90``).

Rows with the same ``start`` and ``end`` form one action (its edges); an interval with both
connect and disconnect rows is a compound action.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from factorasm.assembly.actions import Action
from factorasm.assembly.joints import Joint
from factorasm.assembly.model import AssemblyModel
from factorasm.assembly.state import AssemblyState
from factorasm.csvtables import read_records
from factorasm.errors import AssemblyError, LabelFormatError, UnknownPartError

COLUMNS = ("start", "end", "action", "object", "target", "contacts")
ACTIONS = ("connect", "disconnect")
_PAIR = re.compile(r"^([A-Za-z0-9_.]+)-([A-Za-z0-9_.]+)(?:@(-?\d+))?$")
_PAPER_STYLE = re.compile(r"^\s*(\w+)\(\s*([\w.]+)\s*,\s*([\w.]+)\s*,\s*(.*?)\s*\)\s*$")


@dataclass(frozen=True)
class LabelRow:
    """One labelled edge: ``action(object, target, contacts)`` over ``[start, end]`` seconds.

    ``contacts`` holds ``(object_contact, target_contact, twist_deg)`` triples; ``line`` is the
    1-based line of the source file (0 when built in code), used in error messages.
    """

    start: float
    end: float
    action: str
    object: str
    target: str
    contacts: tuple[tuple[str, str, int], ...]
    line: int = 0

    def joints(self) -> list[Joint]:
        """The joints this edge names."""
        return [Joint(self.object, c, self.target, d, t) for c, d, t in self.contacts]

    def paper_form(self) -> str:
        """``connect(left_side, front_beam, hole_1-hole_1)``."""
        return f"{self.action}({self.object}, {self.target}, {format_contacts(self.contacts)})"


def format_contacts(contacts: Iterable[tuple[str, str, int]]) -> str:
    """``hole_1-hole_3 stud_1-anti_stud_2@90``."""
    return " ".join(f"{c}-{d}" + (f"@{t % 360}" if t % 360 else "") for c, d, t in contacts)


def parse_contacts(text: str) -> tuple[tuple[str, str, int], ...]:
    """Parse a contacts field; ``ValueError`` says which token is malformed and why."""
    tokens = text.replace(";", " ").split()
    if not tokens:
        raise ValueError("no contact pair given; expected e.g. 'hole_1-hole_3'")
    pairs = []
    for token in tokens:
        match = _PAIR.match(token)
        if match is None:
            raise ValueError(f"malformed contact pair {token!r}; expected 'contact-contact[@twist]'")
        pairs.append((match[1], match[2], int(match[3] or 0) % 360))
    return tuple(pairs)


def parse_paper_label(text: str, start: float = 0.0, end: float = 0.0) -> LabelRow:
    """Parse ``connect(left_side, front_beam, hole_1-hole_3)`` (the paper's notation)."""
    match = _PAPER_STYLE.match(text)
    if match is None:
        raise ValueError(f"not of the form action(object, target, contacts): {text!r}")
    action, obj, target, contacts = match.groups()
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; valid: {', '.join(ACTIONS)}")
    return LabelRow(start, end, action, obj, target, parse_contacts(contacts))


def read_labels(path: str | Path, model: AssemblyModel | None = None) -> list[LabelRow]:
    """Read ``labels.csv``; with ``model``, also check parts, contacts and mating kinds.

    Every problem raises :class:`LabelFormatError` naming the file, line and field.
    """
    path = Path(path)
    _, records = read_records(path, COLUMNS, LabelFormatError)
    return [_parse_row(path, line, fields, model) for line, fields in records]


def _parse_row(path: Path, line: int, fields: dict[str, str], model: AssemblyModel | None) -> LabelRow:
    times = {}
    for name in ("start", "end"):
        try:
            value = float(fields[name])
        except ValueError:
            raise LabelFormatError(path, line, name, f"not a number: {fields[name]!r}") from None
        if not math.isfinite(value) or value < 0:
            raise LabelFormatError(path, line, name, f"must be a finite time >= 0 s, got {fields[name]!r}")
        times[name] = value
    if times["end"] < times["start"]:
        raise LabelFormatError(path, line, "end", f"end {times['end']} is before start {times['start']}")
    if fields["action"] not in ACTIONS:
        raise LabelFormatError(
            path, line, "action", f"unknown action {fields['action']!r}; valid: {', '.join(ACTIONS)}"
        )
    try:
        contacts = parse_contacts(fields["contacts"])
    except ValueError as error:
        raise LabelFormatError(path, line, "contacts", str(error)) from None
    row = LabelRow(
        times["start"], times["end"], fields["action"], fields["object"], fields["target"], contacts, line
    )
    if model is not None:
        _check_row(path, row, model)
    return row


def _check_row(path: Path, row: LabelRow, model: AssemblyModel) -> None:
    for field, part in (("object", row.object), ("target", row.target)):
        try:
            model.type_of(part)
        except UnknownPartError as error:
            raise LabelFormatError(path, row.line, field, str(error)) from None
    for joint in row.joints():
        try:
            model.check_joint(joint)
        except AssemblyError as error:
            raise LabelFormatError(path, row.line, "contacts", str(error)) from None


def write_labels(path: str | Path, rows: Iterable[LabelRow]) -> None:
    """Write rows in the on-disk format (times with microsecond precision, round-trip safe)."""
    with Path(path).open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(COLUMNS)
        for row in rows:
            writer.writerow(
                [repr(float(row.start)), repr(float(row.end)), row.action, row.object, row.target, format_contacts(row.contacts)]
            )


def rows_for_action(action: Action, start: float, end: float) -> list[LabelRow]:
    """Label rows (one per edge and sign) that describe ``action`` over ``[start, end]``."""
    rows = []
    for sign, joints in (("disconnect", action.removed), ("connect", action.added)):
        by_edge: dict[tuple[str, str], list[Joint]] = {}
        for joint in sorted(joints):
            by_edge.setdefault(joint.parts, []).append(joint)
        for (obj, target), edge_joints in by_edge.items():
            contacts = tuple((j.contact_a, j.contact_b, j.twist_deg) for j in edge_joints)
            rows.append(LabelRow(start, end, sign, obj, target, contacts))
    return rows


@dataclass(frozen=True)
class LabelledAction:
    """An action over ``[start, end]`` seconds, with the source lines of its rows."""

    start: float
    end: float
    action: Action
    lines: tuple[int, ...]


def actions_from_labels(
    rows: Sequence[LabelRow], model: AssemblyModel, source: str | Path = "<labels>"
) -> list[LabelledAction]:
    """Group rows with equal ``(start, end)`` (consecutive) into actions, in order.

    A row naming parts or contacts the model lacks, or kinds that do not mate, raises
    :class:`LabelFormatError` naming ``source`` and the row's line.
    """
    groups: list[list[LabelRow]] = []
    for row in rows:
        if groups and (groups[-1][0].start, groups[-1][0].end) == (row.start, row.end):
            groups[-1].append(row)
        else:
            groups.append([row])
    actions = []
    for group in groups:
        added: set[Joint] = set()
        removed: set[Joint] = set()
        for row in group:
            try:
                engaged = {e for j in row.joints() for e in model.engaged_joints(j)}
            except AssemblyError as error:
                field = "contacts" if not isinstance(error, UnknownPartError) else (
                    "object" if error.part == row.object else "target"
                )
                raise LabelFormatError(source, row.line, field, str(error)) from None
            (added if row.action == "connect" else removed).update(engaged)
        actions.append(
            LabelledAction(
                group[0].start,
                group[0].end,
                Action(model, added=added, removed=removed),
                tuple(row.line for row in group),
            )
        )
    return actions


def state_sequence(
    rows: Sequence[LabelRow],
    model: AssemblyModel,
    initial: AssemblyState | None = None,
    source: str | Path = "<labels>",
) -> list[AssemblyState]:
    """States ``s_0, ..., s_M``: ``s_0`` is ``initial`` (default empty), ``s_k = a_k(s_{k-1})``.

    An impossible action raises the same error class as :meth:`Action.apply`, its message
    prefixed with ``source`` and the line(s) of the offending rows.
    """
    state = initial if initial is not None else AssemblyState.empty(model)
    states = [state]
    for labelled in actions_from_labels(rows, model, source):
        try:
            state = labelled.action.apply(state)
        except AssemblyError as error:
            lines = ", ".join(str(n) for n in labelled.lines)
            raise type(error)(f"{source}, line {lines}: {error}") from error
        states.append(state)
    return states
