"""The six abstract target models the simulated builders copy (the paper's study, Sec. V-B,
had builders copy six abstract DUPLO models from the 8 blocks; their shapes are not published,
so these are six of our own that use what the study's models needed: crossed towers, a
staircase, bridges that join two unconnected bricks, a wall with staggered joints).

Each target lists its bricks bottom-up as ``part: (ix, iy, level, quarter)``
(:class:`~factorasm.twins.blocks.bricks.Slot`); :func:`target_stacks` checks that no
two collide, that every brick above level 0 rests on one below, and that the finished model is
one connected assembly.
"""

from __future__ import annotations

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.twins.blocks.bricks import Slot, collides, stack_joints, supports

TARGETS: dict[str, dict[str, tuple[int, int, int, int]]] = {
    "crossed_tower": {"red_2x4": (0, 0, 0, 0), "blue_2x4": (0, 0, 1, 1), "green_2x4": (0, 0, 2, 0),
                      "yellow_2x4": (0, 0, 3, 1), "red_2x2": (0, -1, 4, 0), "blue_2x2": (0, 1, 4, 0),
                      "green_2x2": (0, 0, 5, 0), "yellow_2x2": (0, 0, 6, 0)},
    "bridge": {"red_2x2": (-1, 0, 0, 0), "blue_2x2": (1, 0, 0, 0), "yellow_2x4": (0, 0, 1, 0),
               "green_2x2": (0, 0, 2, 0), "green_2x4": (0, 0, 3, 1), "red_2x4": (0, 0, 4, 0),
               "yellow_2x2": (-1, 0, 5, 0)},
    "staircase": {"red_2x4": (0, 0, 0, 0), "blue_2x2": (3, 0, 0, 0), "blue_2x4": (1, 0, 1, 0),
                  "green_2x2": (4, 0, 1, 0), "green_2x4": (2, 0, 2, 0), "yellow_2x4": (3, 0, 3, 0),
                  "yellow_2x2": (4, 0, 4, 0)},
    "pyramid": {"red_2x4": (0, 0, 0, 0), "blue_2x4": (0, 2, 0, 0), "green_2x4": (-1, 1, 1, 1),
                "yellow_2x4": (1, 1, 1, 1), "red_2x2": (0, 0, 2, 0), "blue_2x2": (0, 2, 2, 0),
                "green_2x2": (0, 1, 3, 0), "yellow_2x2": (0, 1, 4, 0)},
    "wall": {"red_2x4": (0, 0, 0, 0), "blue_2x2": (3, 0, 0, 0), "green_2x4": (2, 0, 1, 0),
             "yellow_2x2": (-1, 0, 1, 0), "blue_2x4": (0, 0, 2, 0), "red_2x2": (3, 0, 2, 0),
             "yellow_2x4": (2, 0, 3, 0), "green_2x2": (-1, 0, 3, 0)},
    "twin_towers": {"green_2x4": (0, 0, 0, 1), "yellow_2x4": (0, 0, 1, 0), "red_2x2": (-1, 0, 2, 0),
                    "blue_2x2": (1, 0, 2, 0), "blue_2x4": (0, 0, 3, 1), "red_2x4": (0, 0, 4, 0),
                    "green_2x2": (-1, 0, 5, 0), "yellow_2x2": (1, 0, 5, 0)},
}


def target_stacks(model: AssemblyModel) -> dict[str, dict[str, Slot]]:
    """The targets as stacks, each checked (module docstring); ``ValueError`` names the brick."""
    stacks = {}
    for name, bricks in TARGETS.items():
        stack: dict[str, Slot] = {}
        for part, place in bricks.items():
            slot = Slot(*place)
            if collides(model, stack, part, slot):
                raise ValueError(f"target {name}: {part} collides with a brick of level {slot.level}")
            if slot.level and not supports(model, stack, part, slot):
                raise ValueError(f"target {name}: {part} at level {slot.level} rests on nothing")
            stack[part] = slot
        state = AssemblyState.from_joints(model, stack_joints(model, stack))
        if len(state.component_of(next(iter(stack)))) != len(stack):
            raise ValueError(f"target {name} is not one connected assembly")
        stacks[name] = stack
    return stacks
