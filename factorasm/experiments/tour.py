"""``factorasm demo`` as a function: a tour of the assembly algebra on a model.

:func:`algebra_tour` lists the model's parts, replays the finished chair's build (one labelled
edge per action, each recovered as a state difference ``s_k - s_{k-1}``), relabels the two
identical beams (another labelled state, equivalent up to symmetry), and counts the states
reachable from the empty state and the sub-assemblies of the finished chair, up to symmetry.
:func:`reachable_summary` is ``factorasm states``: the reachable states of any model, counted by
number of joints.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

from factorasm.assembly import AssemblyState, StateVocabulary, load_model, reachable_states, relabel
from factorasm.assembly.joints import Joint
from factorasm.assembly.labels import actions_from_labels, parse_paper_label, state_sequence
from factorasm.twins import FINISHED_CHAIR
from factorasm.text import counted


def algebra_tour(model: str | Path = "ikea_chair") -> list[str]:
    """The lines of the tour (module docstring) on the model file ``model`` (a path or a
    shipped model's name; the build replayed is the chair's, so its parts must be the chair's)."""
    assembly = load_model(model)
    lines = [f"model {assembly.name}: {assembly.description}"]
    for part in assembly.part_names:
        part_type = assembly.type_of(part)
        lines.append(f"  {part:<11} type {part_type.name:<10} contacts {', '.join(part_type.contact_names)}"
                     f"  (symmetry group of order {len(part_type.group)})")
    rows = [parse_paper_label(text, start=10.0 * i, end=10.0 * i + 8.0) for i, text in enumerate(FINISHED_CHAIR)]
    states = state_sequence(rows, assembly)
    lines.append("\nA build, one labelled edge per action; each action recovered as a state difference:")
    for k, (row, labelled) in enumerate(zip(rows, actions_from_labels(rows, assembly)), start=1):
        recovered = states[k] - states[k - 1]
        relation = "==" if recovered == labelled.action else "!="
        lines.append(f"  s{k} = {row.paper_form():<48} s{k}-s{k-1} {relation} label  "
                     f"components {len(states[k].components)}")
    final = states[-1]
    lines.append(f"\nfinished chair: {len(final)} joints, one component; T_left_side_right_side translation = "
                 f"{final.relative_pose('left_side', 'right_side')[:3, 3].round(3)} m")
    swapped = relabel(final, {"front_beam": "back_beam", "back_beam": "front_beam"})
    lines.append(f"swapping the identical beams gives a different labelled state ({swapped != final}) "
                 f"that is equivalent up to symmetry ({swapped.equivalent(final)})")
    start = time.perf_counter()
    reachable = StateVocabulary(assembly, reachable_states(assembly))
    elapsed = time.perf_counter() - start
    by_joints = Counter(len(state) for state in reachable)
    lines.append(f"\nreachable from the empty state, up to symmetry: {counted(len(reachable), 'state')} "
                 f"({elapsed:.1f} s); by number of joints: {dict(sorted(by_joints.items()))}")
    sub_assemblies = StateVocabulary(assembly, (AssemblyState.from_joints(assembly, subset)
                                                for subset in _subsets(final)))
    lines.append(f"sub-assemblies of the finished chair, up to symmetry: {len(sub_assemblies)}; "
                 f"states of this build: {len(StateVocabulary(assembly, states))}")
    return lines


def _subsets(state: AssemblyState) -> Iterator[list[Joint]]:
    """Every subset of the state's joints (2^n of them), as joint lists."""
    joints = sorted(state.joints)
    for mask in range(1 << len(joints)):
        yield [j for i, j in enumerate(joints) if mask >> i & 1]


def reachable_summary(model: str | Path, max_states: int | None = None,
                      max_actions: int | None = None) -> dict[str, object]:
    """The states reachable from the empty state of ``model`` (a path or a shipped model's name),
    up to symmetry, bounded by ``max_states`` and ``max_actions``
    (:func:`~factorasm.assembly.reachable_states`): ``{"model", "states", "by_joint_count"
    ({"k": states with k joints}), "seconds" (the enumeration's wall time), "bounded_by"}``."""
    chosen = load_model(model)
    start = time.perf_counter()
    states = list(reachable_states(chosen, max_states=max_states, max_actions=max_actions))
    return {"model": chosen.name, "states": len(states),
            "by_joint_count": {str(k): v for k, v in sorted(Counter(len(s) for s in states).items())},
            "seconds": round(time.perf_counter() - start, 3),
            "bounded_by": {"max_states": max_states, "max_actions": max_actions}}
