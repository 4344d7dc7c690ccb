"""Hypothesis strategies for assembly states and symmetry-group elements."""

from __future__ import annotations

from hypothesis import strategies as st

from factorasm.assembly import AssemblyModel, AssemblyState, feasible_connections


@st.composite
def states(draw: st.DrawFn, model: AssemblyModel, max_actions: int = 8) -> AssemblyState:
    """A valid state reached by a random walk of feasible single-edge connects."""
    state = AssemblyState.empty(model)
    for _ in range(draw(st.integers(0, max_actions))):
        options = list(feasible_connections(state))
        if not options:
            break
        _, state = options[draw(st.integers(0, len(options) - 1))]
    return state


@st.composite
def group_elements(draw: st.DrawFn, model: AssemblyModel) -> tuple[dict, dict]:
    """A uniformly drawn element (part permutation, per-part symmetry) of the model's group."""
    part_map: dict[str, str] = {}
    for type_name in model.part_types:
        parts = list(model.parts_of_type(type_name))
        part_map.update(zip(parts, draw(st.permutations(parts))))
    elements = {p: draw(st.sampled_from(model.type_of(p).group)) for p in model.part_names}
    return part_map, elements
