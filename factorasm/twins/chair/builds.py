"""Build orders: which connect (and undone wrong) actions a simulated builder performs."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from factorasm.assembly import Action, AssemblyState, Joint, feasible_connections
from factorasm.assembly.labels import LabelRow


def manual_steps(rows: Sequence[LabelRow]) -> list[Joint]:
    """The joints of an instruction manual in its step order: one labelled edge per step,
    in the order of ``rows`` (never re-sorted)."""
    steps: list[Joint] = []
    for row in rows:
        steps += [joint for joint in row.joints() if joint not in steps]
    return steps


def build_actions(goal: AssemblyState, error_rate: float, rng: np.random.Generator,
                  manual: Sequence[Joint] = (), manual_order: float = 0.0, swap_rate: float = 0.0) -> list[Action]:
    """A build of ``goal`` from the empty state, one joint edge per action.

    Each step, with probability ``manual_order``, takes the feasible action that makes the
    earliest joint of ``manual`` not yet made (or, with probability ``swap_rate``, the second
    earliest: two steps done in swapped order), else a random feasible one. Before a step,
    with probability ``error_rate``, the builder makes a wrong connection (a feasible joint not
    in ``goal``) and undoes it at once.
    """
    state, actions = AssemblyState.empty(goal.model), []
    while state.joints != goal.joints:
        options = [(a, s) for a, s in feasible_connections(state) if a.added <= goal.joints]
        wrong = [(a, s) for a, s in feasible_connections(state) if not a.added <= goal.joints]
        if wrong and rng.random() < error_rate:
            mistake, _ = wrong[rng.integers(len(wrong))]
            actions += [mistake, mistake.inverse()]
        pick = int(rng.integers(len(options)))
        if manual and rng.random() < manual_order:
            rank = [min((manual.index(j) for j in a.added if j in manual), default=len(manual)) for a, _ in options]
            order = np.argsort(rank, kind="stable")
            swap = len(order) > 1 and rank[order[1]] > rank[order[0]] and rng.random() < swap_rate
            pick = int(order[1] if swap else order[0])
        action, state = options[pick]
        actions.append(action)
    return actions
