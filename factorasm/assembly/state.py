"""Assembly states: immutable kinematic constraint graphs over a model's parts (paper, Sec. III).

A state is a set of joints. Its connected components are the sub-assemblies; within one,
every part's pose relative to any other follows from the joints along a path, and every cycle
of joints must agree on it. Equality (``==``) and hashing are *labelled*: two states are equal
when they hold the same joints. Equality up to the model's symmetries is
:meth:`AssemblyState.canonical_key` (see :mod:`factorasm.assembly.symmetry`).

What makes a set of joints valid is decided in :mod:`factorasm.assembly.validation`, below
this module and :mod:`~factorasm.assembly.actions`; the actions and the symmetry functions make
states through :meth:`AssemblyState.with_joints`, so imports run one way: validation, then
actions and symmetry, then state.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from functools import cached_property

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from factorasm.assembly.actions import Action
from factorasm.assembly.joints import Joint
from factorasm.assembly.model import AssemblyModel
from factorasm.assembly.symmetry import CanonicalKey
from factorasm.assembly.validation import Contact, complete_joints, spanning_poses, validate_joints
from factorasm.errors import NotConnectedError
from factorasm.geometry import Pose


class AssemblyState:
    """An immutable, hashable assembly state: a validated set of joints over ``model``'s parts.

    Build states with :meth:`empty`, :meth:`from_joints` or by applying actions; all of them
    validate (unknown names, mating kinds, occupied contacts, inconsistent cycles).
    """

    __slots__ = ("__dict__", "joints", "model")

    def __init__(self, model: AssemblyModel, joints: frozenset[Joint]) -> None:
        """Wrap already-validated joints; use :meth:`from_joints` for untrusted input."""
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "joints", joints)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("AssemblyState is immutable")

    # ----------------------------------------------------------- construction
    @classmethod
    def empty(cls, model: AssemblyModel) -> AssemblyState:
        """The state with no joints: every part its own component (paper: the *empty* state)."""
        return cls(model, frozenset())

    @classmethod
    def from_joints(cls, model: AssemblyModel, joints: Iterable[Joint]) -> AssemblyState:
        """Validate ``joints`` (and add the contacts they engage) and return the state."""
        added = complete_joints(model, joints)
        validate_joints(model, frozenset(), added)
        return cls(model, added)

    def with_joints(self, joints: frozenset[Joint]) -> AssemblyState:
        """The state of the same model holding ``joints``, already validated (as ``__init__``).

        The way :mod:`~factorasm.assembly.actions` and :mod:`~factorasm.assembly.symmetry` make
        states (an applied action, a relabelled state) without importing this module.
        """
        return type(self)(self.model, joints)

    # -------------------------------------------------------------- structure
    @cached_property
    def occupancy(self) -> dict[Contact, Joint]:
        """Map from each occupied (part, contact) to the joint that occupies it."""
        return {end: joint for joint in self.joints for end in joint.ends}

    def occupant(self, part: str, contact: str) -> Joint | None:
        """The joint at a contact point, or ``None`` if it is free."""
        return self.occupancy.get((part, contact))

    @cached_property
    def components(self) -> tuple[tuple[str, ...], ...]:
        """Connected components (sub-assemblies), each in model part order, ordered by first part."""
        root = {p: p for p in self.model.part_names}

        def find(p: str) -> str:
            while root[p] != p:
                root[p] = root[root[p]]
                p = root[p]
            return p

        for joint in self.joints:
            ra, rb = find(joint.part_a), find(joint.part_b)
            if ra != rb:
                root[rb] = ra
        groups: dict[str, list[str]] = {}
        for part in self.model.part_names:
            groups.setdefault(find(part), []).append(part)
        return tuple(tuple(g) for g in groups.values())

    def component_of(self, part: str) -> tuple[str, ...]:
        """The component containing ``part``."""
        self.model.type_of(part)
        return next(c for c in self.components if part in c)

    @cached_property
    def neighbours(self) -> dict[str, tuple[Joint, ...]]:
        """Joints at each part (parts without joints map to an empty tuple)."""
        result: dict[str, list[Joint]] = {p: [] for p in self.model.part_names}
        for joint in sorted(self.joints):
            result[joint.part_a].append(joint)
            result[joint.part_b].append(joint)
        return {p: tuple(js) for p, js in result.items()}

    def adjacency(self) -> NDArray[np.int8]:
        """(N, N) symmetric 0/1 matrix E_ij in model part order: 1 where parts i, j share a joint."""
        n = len(self.model.part_names)
        matrix = np.zeros((n, n), dtype=np.int8)
        for joint in self.joints:
            i, j = self.model.part_index[joint.part_a], self.model.part_index[joint.part_b]
            matrix[i, j] = matrix[j, i] = 1
        return matrix

    @property
    def edges(self) -> tuple[tuple[str, str], ...]:
        """Sorted distinct part pairs joined by at least one joint."""
        return tuple(sorted({joint.parts for joint in self.joints}))

    def to_graph(self) -> nx.MultiGraph:
        """The kinematic graph as a networkx multigraph: a node per part (attribute ``type``),
        an edge per joint (attributes ``joint``, ``contacts`` as {part: contact}, ``twist_deg``)."""
        graph = nx.MultiGraph(model=self.model.name)
        for part in self.model.part_names:
            graph.add_node(part, type=self.model.part_type_of[part])
        for joint in sorted(self.joints):
            graph.add_edge(
                joint.part_a, joint.part_b, key=str(joint), joint=joint,
                contacts={joint.part_a: joint.contact_a, joint.part_b: joint.contact_b},
                twist_deg=joint.twist_deg,
            )
        return graph

    def joints_between(self, part_a: str, part_b: str) -> frozenset[Joint]:
        """The joints whose ends are ``part_a`` and ``part_b`` (either order)."""
        pair = {part_a, part_b}
        return frozenset(j for j in self.joints if set(j.parts) == pair)

    # --------------------------------------------------------------- geometry
    def component_poses(self, root: str) -> dict[str, Pose]:
        """``T_root_part`` for every part in ``root``'s component (breadth-first along joints).

        Raises ``ValueError`` in a topology-only model (contacts without poses).
        """
        if not self.model.has_geometry:
            raise ValueError(f"model '{self.model.name}' has no contact geometry")
        poses, _ = spanning_poses(self.model, self.neighbours, root)
        return poses

    def relative_pose(self, part_a: str, part_b: str) -> Pose:
        """``T_a_b``, the pose of ``part_b`` in ``part_a``'s frame, for parts in one component.

        Raises ``NotConnectedError`` when they lie in different components.
        """
        self.model.type_of(part_b)
        poses = self.component_poses(part_a)
        if part_b not in poses:
            raise NotConnectedError(
                f"parts '{part_a}' and '{part_b}' are in different components of {self}; "
                f"their relative pose is not fixed"
            )
        return poses[part_b]

    # ------------------------------------------------------------------ algebra
    def union(self, other: AssemblyState) -> AssemblyState:
        """The state with the joints of both (validated: contacts and cycles must agree)."""
        _same_model(self, other)
        added = other.joints - self.joints
        validate_joints(self.model, self.joints, added)
        return self.with_joints(self.joints | added)

    def difference(self, other: AssemblyState) -> AssemblyState:
        """The state with the joints of ``self`` that ``other`` lacks (plus what they engage)."""
        _same_model(self, other)
        return self.with_joints(complete_joints(self.model, self.joints - other.joints))

    def __or__(self, other: AssemblyState) -> AssemblyState:
        return self.union(other)

    def __sub__(self, other: AssemblyState) -> Action:
        """``b - a``: the action that turns state ``a`` into state ``b``."""
        _same_model(self, other)
        return Action(self.model, added=self.joints - other.joints, removed=other.joints - self.joints)

    def canonical_key(self) -> CanonicalKey:
        """A key that hashes and compares equal for states equal up to the model's symmetries."""
        key = self.__dict__.get("_canonical_key")
        if key is None:
            key = self.__dict__["_canonical_key"] = CanonicalKey(self)
        return key

    def equivalent(self, other: AssemblyState) -> bool:
        """Whether the two states are equal up to swapping identical parts and self-symmetries."""
        return self.canonical_key() == other.canonical_key()

    # ---------------------------------------------------------------- dunder
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, AssemblyState):
            return NotImplemented
        return self.joints == other.joints and self.model.fingerprint == other.model.fingerprint

    def __hash__(self) -> int:
        return hash(self.joints)

    def __len__(self) -> int:
        return len(self.joints)

    def __iter__(self) -> Iterator[Joint]:
        return iter(sorted(self.joints))

    def __reduce__(self) -> tuple[object, ...]:
        return (AssemblyState, (self.model, self.joints))

    def __repr__(self) -> str:
        body = ", ".join(str(j) for j in sorted(self.joints)) or "empty"
        return f"AssemblyState({self.model.name}: {body})"


def _same_model(a: AssemblyState, b: AssemblyState) -> None:
    if a.model.fingerprint != b.model.fingerprint:
        raise ValueError(f"states of different models: '{a.model.name}' and '{b.model.name}'")
