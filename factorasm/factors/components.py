"""Connected components of hypothesised states, shared across hypotheses.

A factor that scores a state component by component (the pose graph's evidence factorises
over them: no joint crosses two components) evaluates each distinct component once, however
many states contain it; 300 states over 10 parts have about 150 distinct non-singleton ones.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState, Joint
from factorasm.geometry.se3 import invert

ComponentKey = tuple[tuple[int, ...], frozenset[Joint]]


@dataclass(frozen=True)
class Component:
    """One rigid sub-assembly: ``parts`` (model part indices, model order), ``offsets``
    (n, 4, 4) ``T_root_part`` with the first part as root, ``tree`` the joined pairs (local
    indices) of a breadth-first spanning tree, ``edges`` every joined pair."""

    parts: tuple[int, ...]
    offsets: NDArray[np.float64]
    tree: tuple[tuple[int, int], ...]
    edges: tuple[tuple[int, int], ...]

    @property
    def size(self) -> int:
        """n, the number of parts."""
        return len(self.parts)

    def relative(self, i: int, j: int) -> NDArray[np.float64]:
        """``T_i_j`` between local parts ``i`` and ``j``."""
        return invert(self.offsets[i]) @ self.offsets[j]


class ComponentIndex:
    """Distinct components of many states: ``add(state)`` returns the keys of its components."""

    def __init__(self) -> None:
        self.components: dict[ComponentKey, Component] = {}

    def add(self, state: AssemblyState) -> list[ComponentKey]:
        """Register ``state``'s components; their keys, in the state's component order."""
        keys = []
        index = state.model.part_index
        for members in state.components:
            joints = frozenset(j for p in members for j in state.neighbours[p])
            key = (tuple(index[p] for p in members), joints)
            if key not in self.components:
                self.components[key] = _component(state, members, joints)
            keys.append(key)
        return keys

    def __iter__(self) -> Iterator[tuple[ComponentKey, Component]]:
        return iter(self.components.items())

    def __len__(self) -> int:
        return len(self.components)


def _component(state: AssemblyState, members: tuple[str, ...], joints: frozenset[Joint]) -> Component:
    local = {p: k for k, p in enumerate(members)}
    parts = tuple(state.model.part_index[p] for p in members)
    if len(members) == 1:
        return Component(parts, np.eye(4)[None], (), ())
    poses = state.component_poses(members[0])
    offsets = np.stack([poses[p] for p in members])
    edges = sorted({tuple(sorted((local[j.part_a], local[j.part_b]))) for j in joints})
    reached, tree, frontier = {0}, [], [0]
    while frontier:
        current = frontier.pop(0)
        for a, b in edges:
            other = b if a == current else a if b == current else None
            if other is not None and other not in reached:
                reached.add(other)
                tree.append((current, other))
                frontier.append(other)
    return Component(parts, offsets, tuple(tree), tuple(edges))
