"""Part types, contact points, mating rules and part self-symmetries (paper, Sec. III-A).

A part type carries the geometric attributes of a graph vertex: its contact points, each with a
kind and a local frame ``T_part_contact`` whose z axis points out of the part's surface.
Identical parts share a type. A *mating rule* says which contact kinds may meet and at which
discrete twists about the contact axis; when two contacts meet, their frames coincide up to
the fixed flip ``F = Rx(pi)`` (the z axes oppose) and the twist ``Rz(theta)``::

    T_a_b = T_a_ca @ Rz(theta) @ F @ inv(T_b_cb)

A self-symmetry is a rigid motion ``g`` of a part onto itself (a beam's 180-degree turn). Read
as a relabelling, it moves the body frame to ``T_world_part @ g``; the physical contact ``c``
is then described by the contact ``c'`` with ``inv(g) @ T_part_c = T_part_c' @ Rz(phi_c)``,
so it acts on contact names by a permutation and on joint twists by the offset ``phi_c``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from factorasm.geometry import Pose, invert, rot_z

MATE_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])
"""F = Rx(pi): the flip between two mated contact frames (their z axes oppose)."""

_POSITION_TOL = 1e-6  # metres: two contact origins closer than this are the same point
_ANGLE_TOL_DEG = 1e-4


@dataclass(frozen=True)
class ContactPoint:
    """A contact point of a part type.

    Attributes
    ----------
    name : str
        Unique within the part type; must not contain ``-``, ``@`` or whitespace (label syntax).
    kind : str
        Contacts mate according to the model's mating rules between kinds.
    pose : (4, 4) float64 array or None
        ``T_part_contact``; ``None`` for topology-only models (no geometry is checked).
    """

    name: str
    kind: str
    pose: Pose | None = field(default=None, compare=False, hash=False)


@dataclass(frozen=True)
class MatingRule:
    """Two contact kinds that may meet, the allowed twists, and whether contacts engage jointly.

    ``engage_all``: when two parts meet at one contact pair with relative pose ``T_a_b``, every
    other compatible pair of free contacts that coincides under ``T_a_b`` engages too (DUPLO
    studs: a brick pressed on at one stud grips every stud under it).
    """

    kinds: tuple[str, str]
    twists_deg: tuple[int, ...] = (0,)
    engage_all: bool = False

    def mates(self, kind_a: str, kind_b: str) -> bool:
        """Whether this rule covers the (unordered) pair of kinds."""
        return {kind_a, kind_b} == set(self.kinds)


@dataclass(frozen=True)
class SymmetryElement:
    """A self-symmetry as it acts on labels: contact permutation and twist offsets in degrees.

    ``permutation[i]`` is the index of the contact that contact ``i`` is relabelled to and
    ``twist_offsets_deg[i]`` its ``phi`` (see the module docstring). ``transform`` is ``g`` when
    the symmetry came from geometry. Composition ``a.then(b)`` relabels by ``a`` first.
    """

    name: str
    permutation: tuple[int, ...]
    twist_offsets_deg: tuple[int, ...]
    transform: Pose | None = field(default=None, compare=False, hash=False)

    @property
    def is_identity(self) -> bool:
        """Whether the element fixes every contact with zero twist offset."""
        return self.permutation == tuple(range(len(self.permutation))) and not any(
            self.twist_offsets_deg
        )

    def then(self, other: SymmetryElement) -> SymmetryElement:
        """Relabel by ``self``, then by ``other``: perm ``c -> other(self(c))``, phis add."""
        perm = tuple(other.permutation[p] for p in self.permutation)
        offsets = tuple(
            (self.twist_offsets_deg[c] + other.twist_offsets_deg[self.permutation[c]]) % 360
            for c in range(len(perm))
        )
        transform = (
            None
            if self.transform is None or other.transform is None
            else self.transform @ other.transform
        )
        return SymmetryElement(f"{self.name}*{other.name}", perm, offsets, transform)


class PartType:
    """A type of part: contact points, an optional mesh, and its self-symmetry group.

    Parameters
    ----------
    name : str
        Type name; parts of one type are interchangeable (identical parts).
    contacts : iterable of ContactPoint
        In a fixed order; contact indices refer to it.
    symmetries : iterable of SymmetryElement
        Generators; the full group (with identity) is closed here, at most ``max_group`` elements.
    mesh : str or None
        Path to a mesh file (any format trimesh reads), relative to the model file.
    """

    def __init__(
        self,
        name: str,
        contacts: Iterable[ContactPoint],
        symmetries: Iterable[SymmetryElement] = (),
        mesh: str | None = None,
        max_group: int = 10_000,
    ) -> None:
        self.name = name
        self.contacts: tuple[ContactPoint, ...] = tuple(contacts)
        self.contact_index: dict[str, int] = {c.name: i for i, c in enumerate(self.contacts)}
        if len(self.contact_index) != len(self.contacts):
            raise ValueError(f"part type '{name}' has duplicate contact names")
        self.mesh = mesh
        self.generators: tuple[SymmetryElement, ...] = tuple(symmetries)
        self.group: tuple[SymmetryElement, ...] = close_group(
            len(self.contacts), self.generators, max_group
        )
        self._orbits = tuple(
            min(element.permutation[i] for element in self.group) for i in range(len(self.contacts))
        )

    @property
    def contact_names(self) -> tuple[str, ...]:
        """Contact names in index order."""
        return tuple(c.name for c in self.contacts)

    @property
    def has_geometry(self) -> bool:
        """Whether every contact has a local pose."""
        return all(c.pose is not None for c in self.contacts)

    def contact(self, name: str) -> ContactPoint:
        """The contact point called ``name`` (``KeyError`` if absent)."""
        return self.contacts[self.contact_index[name]]

    def relabel_contact(self, element: SymmetryElement, contact: str) -> tuple[str, int]:
        """The contact ``contact`` is relabelled to under ``element``, and its twist offset phi."""
        index = self.contact_index[contact]
        return self.contacts[element.permutation[index]].name, element.twist_offsets_deg[index]

    def orbit_of(self, contact: str) -> int:
        """Smallest contact index in the orbit of ``contact`` under the symmetry group."""
        return self._orbits[self.contact_index[contact]]

    def __repr__(self) -> str:
        return (
            f"PartType({self.name!r}, contacts={list(self.contact_names)}, "
            f"symmetry_group_order={len(self.group)})"
        )


def identity_element(num_contacts: int) -> SymmetryElement:
    """The identity relabelling of a part with ``num_contacts`` contacts."""
    return SymmetryElement("identity", tuple(range(num_contacts)), (0,) * num_contacts, np.eye(4))


def close_group(
    num_contacts: int, generators: Iterable[SymmetryElement], max_size: int = 10_000
) -> tuple[SymmetryElement, ...]:
    """All products of ``generators`` (and the identity), deduplicated by their action on labels.

    Breadth-first closure; raises ``ValueError`` beyond ``max_size`` elements.
    """
    gens = tuple(generators)
    identity = identity_element(num_contacts)
    group: dict[tuple[tuple[int, ...], tuple[int, ...]], SymmetryElement] = {
        (identity.permutation, identity.twist_offsets_deg): identity
    }
    frontier = [identity]
    while frontier:
        next_frontier = []
        for element in frontier:
            for gen in gens:
                product = element.then(gen)
                key = (product.permutation, product.twist_offsets_deg)
                if key not in group:
                    if len(group) >= max_size:
                        raise ValueError(f"symmetry group exceeds {max_size} elements")
                    group[key] = product
                    next_frontier.append(product)
        frontier = next_frontier
    return tuple(group.values())


def symmetry_from_transform(
    name: str, transform: Pose, contacts: tuple[ContactPoint, ...]
) -> SymmetryElement:
    """Derive the label action of a rigid self-map ``g`` of a part from its contact geometry.

    For each contact ``c`` finds the contact ``c'`` of the same kind with
    ``inv(g) @ T_c = T_c' @ Rz(phi)`` and records ``phi`` in whole degrees.
    Raises ``ValueError`` naming the contact when no contact matches.
    """
    g_inv = invert(transform)
    permutation: list[int] = []
    offsets: list[int] = []
    for contact in contacts:
        if contact.pose is None:
            raise ValueError(f"contact '{contact.name}' has no pose; give a permutation instead")
        moved = g_inv @ contact.pose
        match = _match_contact(moved, contact.kind, contacts)
        if match is None:
            raise ValueError(
                f"symmetry '{name}' moves contact '{contact.name}' to a place where the part has "
                f"no contact of kind '{contact.kind}' with the same axis"
            )
        permutation.append(match[0])
        offsets.append(match[1])
    if sorted(permutation) != list(range(len(contacts))):
        raise ValueError(f"symmetry '{name}' maps two contacts onto one")
    return SymmetryElement(name, tuple(permutation), tuple(offsets), np.asarray(transform))


def _match_contact(
    moved: Pose, kind: str, contacts: tuple[ContactPoint, ...]
) -> tuple[int, int] | None:
    """Index and twist (degrees) of the contact whose frame equals ``moved`` up to Rz(phi)."""
    for index, candidate in enumerate(contacts):
        if candidate.kind != kind or candidate.pose is None:
            continue
        if np.linalg.norm(candidate.pose[:3, 3] - moved[:3, 3]) > _POSITION_TOL:
            continue
        # inv(T_c') @ moved must be a pure rotation about z by phi.
        delta = invert(candidate.pose) @ moved
        if not np.allclose(delta[:3, 2], (0.0, 0.0, 1.0), atol=1e-6):
            continue
        phi = float(np.degrees(np.arctan2(delta[1, 0], delta[0, 0])))
        phi_int = round(phi)
        if abs(phi - phi_int) > _ANGLE_TOL_DEG:
            raise ValueError(f"symmetry twists contact '{candidate.name}' by a non-integer {phi} deg")
        return index, phi_int % 360
    return None


def symmetry_from_permutation(
    name: str, mapping: Mapping[str, str], contacts: tuple[ContactPoint, ...]
) -> SymmetryElement:
    """A symmetry given as a contact-name mapping (contacts not named map to themselves)."""
    index = {c.name: i for i, c in enumerate(contacts)}
    permutation = list(range(len(contacts)))
    for source, target in mapping.items():
        if source not in index or target not in index:
            bad = source if source not in index else target
            raise ValueError(f"symmetry '{name}' names unknown contact '{bad}'")
        if contacts[index[source]].kind != contacts[index[target]].kind:
            raise ValueError(f"symmetry '{name}' maps '{source}' to '{target}' of another kind")
        permutation[index[source]] = index[target]
    if sorted(permutation) != list(range(len(contacts))):
        raise ValueError(f"symmetry '{name}' is not a permutation of the contacts")
    return SymmetryElement(name, tuple(permutation), (0,) * len(contacts), None)


def twist_pose(twist_deg: int) -> Pose:
    """Rz(theta) for a twist in whole degrees."""
    return rot_z(np.radians(twist_deg))
