"""What a simulated builder does to copy a target model: the steps, mistakes included.

A build is a list of :class:`Step` s over the work area's stack (bricks at their target's
lattice slots, :mod:`~factorasm.twins.blocks.bricks`): ``position`` puts a brick on
the table in the work area at the model's lowest level (no joint: no labelled action),
``connect`` presses a brick onto the bricks below it, or lifts the model and presses it onto a
brick on the table (the brick goes *under*), ``disconnect`` pulls an uncovered brick off.
A step with ``in_hand`` works on a second, hand-held stack instead: builders often press two
bricks together in their hands and put the pair on (``carried``: the bricks that travel with
``part`` onto the work area).

Each step the builder takes a brick the target needs that can go on now: it touches a placed
brick above or below it but not both (nothing slides between two bricks), it collides with
nothing, a brick going under goes one level below the whole model, which must be one body and
rest on it with every brick that stood on the table, and the rest of the target can still be completed from there (checked over subsets, so no build gets stuck).
Choices are weighted ``exp(-level_bias * level)`` (lower levels first), and ``under_weight``
for a brick going under. Before a connect, with probability ``error_rate``, they make a mistake:
the right brick at one of the ``NEAR_SLOTS`` wrong slots nearest the right one
(``wrong_slot_share`` of mistakes) or a brick
of the same size in another colour at the right slot; they notice it and pull it off, at once
or, with probability ``late_notice``, after putting on another brick that leaves it free. After a
connect, with probability ``disassembly_rate``, they take one to three uncovered bricks off and
rebuild (the paper: "builders make mistakes and take blocks apart again"). With probability
``subassembly_rate`` a brick is first joined in hand to a brick that rests on it alone in the
target, and the pair goes on together.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Literal

import numpy as np

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.twins.blocks.bricks import (
    Slot,
    candidate_slots,
    collides,
    covered,
    kind_of,
    stack_joints,
    supports,
)

StepKind = Literal["position", "connect", "disconnect"]
NEAR_SLOTS = 24
"""A wrong slot is one of the this many slots nearest the right one (lattice steps, level x 2, turn)."""


@dataclass(frozen=True)
class Step:
    """One thing the builder does: ``kind`` to ``part`` at ``slot`` (its slot before a
    disconnect); ``wrong`` for a mistaken connect and for the disconnect that undoes it."""

    kind: StepKind
    part: str
    slot: Slot
    wrong: bool = False
    in_hand: bool = False
    carried: tuple[str, ...] = ()


@dataclass(frozen=True)
class BuildHabits:
    """How a builder builds (see the module docstring)."""

    error_rate: float
    wrong_slot_share: float
    disassembly_rate: float
    level_bias: float
    under_weight: float
    subassembly_rate: float
    late_notice: float


def plan_build(model: AssemblyModel, target: dict[str, Slot], habits: BuildHabits, rng: np.random.Generator,
               max_steps: int = 300) -> list[Step]:
    """The steps of one build of ``target`` from an empty work area (module docstring)."""
    stack: dict[str, Slot] = {}
    steps: list[Step] = []
    completable = _completion_checker(model, target)
    while stack != target:
        if len(steps) >= max_steps:
            raise RuntimeError(f"the builder did not finish the target in {max_steps} steps")
        moves = [(p, kind) for p, kind in _moves(model, target, stack) if completable(frozenset(stack) | {p})]
        weights = np.array([np.exp(-habits.level_bias * target[p].level) * (habits.under_weight if k == "under" else 1.0)
                            for p, k in moves])
        part, how = moves[int(rng.choice(len(moves), p=weights / weights.sum()))]
        slot = target[part]
        if how == "position":
            steps.append(Step("position", part, slot))
            stack[part] = slot
            continue
        if how == "on" and rng.random() < habits.error_rate:
            mistake = _mistake(model, target, stack, part, habits, rng)
            if mistake is not None:
                steps.append(Step("connect", *mistake, wrong=True))
                later = _meanwhile(model, target, stack, part, mistake, completable) \
                    if rng.random() < habits.late_notice else []
                if later:  # noticed only after putting on another brick; then the builder looks again
                    other = later[int(rng.integers(len(later)))]
                    steps += [Step("connect", other, target[other]), Step("disconnect", *mistake, wrong=True)]
                    stack[other] = target[other]
                    continue
                steps.append(Step("disconnect", *mistake, wrong=True))
        partner = _partner(model, target, stack, part) if how == "on" and rng.random() < habits.subassembly_rate else None
        if partner is not None and completable(frozenset(stack) | {part, partner}):
            steps += [Step("position", part, slot, in_hand=True), Step("connect", partner, target[partner], in_hand=True),
                      Step("connect", part, slot, carried=(partner,))]
            stack[partner] = target[partner]
        else:
            steps.append(Step("connect", part, slot))
        stack[part] = slot
        if len(stack) >= 3 and stack != target and rng.random() < habits.disassembly_rate:
            _take_apart(model, stack, steps, int(rng.integers(1, 4)), completable, rng)
    return steps


def _moves(model: AssemblyModel, target: dict[str, Slot], stack: dict[str, Slot]) -> list[tuple[str, str]]:
    """``(part, how)`` for every target brick that can go on now; ``how`` is ``position``,
    ``on`` (onto bricks below) or ``under`` (the model pressed onto it)."""
    if not stack:
        return [(p, "position") for p in sorted(target)]
    lowest = min(s.level for s in stack.values())
    on_table = {p for p, s in stack.items() if s.level == lowest}
    one_body = len(AssemblyState.from_joints(model, stack_joints(model, stack)).component_of(next(iter(stack)))) == len(stack)
    moves = []
    for part in sorted(set(target) - set(stack)):
        slot = target[part]
        if collides(model, stack, part, slot):
            continue
        below = bool(supports(model, stack, part, slot))
        above = set(_resting_on(model, stack, part, slot))
        if below and not above:
            moves.append((part, "on"))
        elif above and not below and slot.level == lowest - 1 and one_body and on_table <= above:
            moves.append((part, "under"))  # the whole model, one body, lifted onto it: nothing left hanging
        elif not above and not below and slot.level == lowest:
            moves.append((part, "position"))
    return moves


def _resting_on(model: AssemblyModel, stack: dict[str, Slot], part: str, slot: Slot) -> list[str]:
    """Bricks of ``stack`` one level above ``slot`` that would rest on ``part``."""
    cells = slot.cells(kind_of(model, part))
    return sorted(p for p, s in stack.items() if s.level == slot.level + 1 and cells & s.cells(kind_of(model, p)))


def _completion_checker(model: AssemblyModel, target: dict[str, Slot]):
    """A function: whether the target can be finished from a placed subset of its bricks."""

    @cache
    def completable(placed: frozenset[str]) -> bool:
        if placed == frozenset(target):
            return True
        stack = {p: target[p] for p in placed}
        return any(completable(placed | {p}) for p, _ in _moves(model, target, stack))

    return completable


def _take_apart(model: AssemblyModel, stack: dict[str, Slot], steps: list[Step], count: int, completable,
                rng: np.random.Generator) -> None:
    """Pull up to ``count`` uncovered bricks off the top, keeping the build completable."""
    for _ in range(count):
        removable = sorted(p for p, s in stack.items() if not covered(model, stack, p) and len(stack) > 1
                           and supports(model, stack, p, s) and completable(frozenset(stack) - {p}))
        if not removable:
            return
        top = max(removable, key=lambda p: (stack[p].level, rng.random()))
        steps.append(Step("disconnect", top, stack.pop(top)))


def _meanwhile(model: AssemblyModel, target: dict[str, Slot], stack: dict[str, Slot], part: str,
               mistake: tuple[str, Slot], completable) -> list[str]:
    """Target bricks (not ``part``) that can go on top of the correct bricks while the mistaken
    brick is still there, neither resting on it nor covering it, keeping the build completable."""
    wrong, slot = mistake
    with_wrong = {**stack, wrong: slot}
    wrong_cells = slot.cells(kind_of(model, wrong))
    options = []
    for other, how in _moves(model, target, with_wrong):
        place = target[other]
        if how != "on" or other in (part, wrong) or not completable(frozenset(stack) | {other}):
            continue
        if wrong in supports(model, with_wrong, other, place) or not supports(model, stack, other, place):
            continue
        if place.level == slot.level + 1 and place.cells(kind_of(model, other)) & wrong_cells:
            continue
        options.append(other)
    return options


def _partner(model: AssemblyModel, target: dict[str, Slot], stack: dict[str, Slot], part: str) -> str | None:
    """A target brick not yet placed that rests on ``part`` alone (so the two can be joined in
    hand first and put on together), else ``None``."""
    for other, slot in sorted(target.items()):
        if other not in stack and slot.level == target[part].level + 1 \
                and supports(model, target, other, slot) == [part] and not collides(model, stack, other, slot) \
                and not _resting_on(model, stack, other, slot):
            return other
    return None


def _mistake(model: AssemblyModel, target: dict[str, Slot], stack: dict[str, Slot], part: str, habits: BuildHabits,
             rng: np.random.Generator) -> tuple[str, Slot] | None:
    """A wrong (part, slot) near the right one, or ``None`` where none is possible."""
    slot = target[part]
    if rng.random() < habits.wrong_slot_share:
        options = [s for s in candidate_slots(model, stack, part) if s != slot and not _resting_on(model, stack, part, s)]
        if not options:
            return None
        distance = np.array([abs(s.ix - slot.ix) + abs(s.iy - slot.iy) + 2 * abs(s.level - slot.level)
                             + (s.quarter != slot.quarter) for s in options], dtype=float)
        nearest = np.argsort(distance, kind="stable")[:NEAR_SLOTS]
        return part, options[int(rng.choice(nearest))]
    lookalikes = sorted(p for p in model.part_names if p not in stack and p != part
                        and kind_of(model, p) == kind_of(model, part) and target.get(p) != slot)
    lookalikes = [p for p in lookalikes if not collides(model, stack, p, slot) and supports(model, stack, p, slot)]
    return (lookalikes[int(rng.integers(len(lookalikes)))], slot) if lookalikes else None
