"""Assembly states: immutable kinematic constraint graphs over a model's parts (paper, Sec. III).

A state is a set of joints. Its connected components are the sub-assemblies; within one,
every part's pose relative to any other follows from the joints along a path, and every cycle
of joints must agree on it. Equality (``==``) and hashing are *labelled*: two states are equal
when they hold the same joints. Equality up to the model's symmetries is
:meth:`AssemblyState.canonical_key` (see :mod:`factorasm.assembly.symmetry`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator
from functools import cached_property
from typing import TYPE_CHECKING

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from factorasm.assembly.joints import Joint
from factorasm.assembly.model import ROTATION_TOL, TRANSLATION_TOL, AssemblyModel
from factorasm.errors import (
    ContactOccupiedError,
    InconsistentGeometryError,
    NotConnectedError,
)
from factorasm.geometry import Pose, pose_difference

if TYPE_CHECKING:
    from factorasm.assembly.actions import Action
    from factorasm.assembly.symmetry import CanonicalKey

_ENTRY_TOL = min(ROTATION_TOL, TRANSLATION_TOL) / 2
"""Entry-wise bound under which two poses certainly agree within both tolerances."""

Contact = tuple[str, str]
"""A (part, contact) pair."""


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
        poses, _ = _spanning_poses(self.model, self.neighbours, root)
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
        return AssemblyState(self.model, self.joints | added)

    def difference(self, other: AssemblyState) -> AssemblyState:
        """The state with the joints of ``self`` that ``other`` lacks (plus what they engage)."""
        _same_model(self, other)
        return AssemblyState(self.model, complete_joints(self.model, self.joints - other.joints))

    def __or__(self, other: AssemblyState) -> AssemblyState:
        return self.union(other)

    def __sub__(self, other: AssemblyState) -> Action:
        """``b - a``: the action that turns state ``a`` into state ``b``."""
        from factorasm.assembly.actions import Action

        _same_model(self, other)
        return Action(self.model, added=self.joints - other.joints, removed=other.joints - self.joints)

    def canonical_key(self) -> CanonicalKey:
        """A key that hashes and compares equal for states equal up to the model's symmetries."""
        from factorasm.assembly.symmetry import CanonicalKey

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


def complete_joints(model: AssemblyModel, joints: Iterable[Joint]) -> frozenset[Joint]:
    """Validate each joint against the model and add the contacts it engages (``engage_all``)."""
    result: set[Joint] = set()
    for joint in joints:
        result |= model.engaged_joints(joint)
    return frozenset(result)


def validate_joints(model: AssemblyModel, base: frozenset[Joint], added: frozenset[Joint]) -> None:
    """Check that ``base | added`` is a valid state, given that ``base`` already is one.

    Raises ``ContactOccupiedError`` when an added joint uses a contact that another joint holds
    (or re-adds a joint that is there) and ``InconsistentGeometryError`` when a cycle through an
    added joint disagrees on a relative pose beyond ``ROTATION_TOL`` / ``TRANSLATION_TOL``.
    """
    occupancy: dict[Contact, Joint] = {end: j for j in base for end in j.ends}
    for joint in sorted(added):
        model.check_joint(joint)
        for part, contact in joint.ends:
            holder = occupancy.get((part, contact))
            if holder is not None:
                what = "already holds this joint" if holder == joint else f"is occupied by {holder}"
                raise ContactOccupiedError(
                    f"cannot connect {joint}: contact {part}.{contact} {what}; "
                    f"disconnect it first"
                )
            occupancy[(part, contact)] = joint
    if added and model.has_geometry:
        _check_cycles(model, base | added, {p for j in added for p in j.parts})


def _check_cycles(model: AssemblyModel, joints: frozenset[Joint], touched: set[str]) -> None:
    """Every joint in the components of ``touched`` parts must agree with a spanning tree."""
    neighbours: dict[str, list[Joint]] = {}
    for joint in sorted(joints):
        neighbours.setdefault(joint.part_a, []).append(joint)
        neighbours.setdefault(joint.part_b, []).append(joint)
    done: set[str] = set()
    for root in sorted(touched):
        if root in done:
            continue
        poses, parent = _spanning_poses(model, neighbours, root)
        done |= poses.keys()
        for part in poses:
            for joint in neighbours.get(part, ()):
                if part != joint.part_a:
                    continue
                predicted = poses[joint.part_a] @ model.joint_pose(joint)
                if np.abs(predicted - poses[joint.part_b]).max() <= _ENTRY_TOL:
                    continue
                angle, distance = pose_difference(predicted, poses[joint.part_b])
                if angle > ROTATION_TOL or distance > TRANSLATION_TOL:
                    path = _tree_path(parent, joint.part_a) + _tree_path(parent, joint.part_b)
                    raise InconsistentGeometryError(
                        f"joint {joint} disagrees with the joints "
                        f"[{', '.join(str(j) for j in dict.fromkeys(path))}] by "
                        f"{np.degrees(angle):.3g} deg and {distance * 1000:.3g} mm: "
                        f"this cycle of joints cannot close"
                    )


def _spanning_poses(
    model: AssemblyModel, neighbours: dict[str, Iterable[Joint]] | dict[str, tuple[Joint, ...]], root: str
) -> tuple[dict[str, Pose], dict[str, Joint]]:
    """Breadth-first ``T_root_part`` for a component, and the tree joint reaching each part."""
    poses: dict[str, Pose] = {root: np.eye(4)}
    parent: dict[str, Joint] = {}
    queue = deque([root])
    while queue:
        part = queue.popleft()
        for joint in neighbours.get(part, ()):
            other = joint.other(part)
            if other not in poses:
                poses[other] = poses[part] @ model.pose_from(joint, part)
                parent[other] = joint
                queue.append(other)
    return poses, parent


def _tree_path(parent: dict[str, Joint], part: str) -> list[Joint]:
    """Tree joints from ``part`` up to the spanning tree's root."""
    path = []
    while part in parent:
        joint = parent[part]
        path.append(joint)
        part = joint.other(part)
    return path
