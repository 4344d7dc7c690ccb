"""The assembly model of one dataset: which parts exist, of which types, and how they mate."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping

import numpy as np

from factorasm.assembly.joints import Joint
from factorasm.assembly.parts import MATE_FLIP, ContactPoint, MatingRule, PartType, twist_pose
from factorasm.errors import (
    IncompatibleContactsError,
    UnknownContactError,
    UnknownPartError,
)
from factorasm.geometry import Pose, invert

ROTATION_TOL = 1e-6
"""Radians: relative poses closer than this (and ``TRANSLATION_TOL``) are the same pose."""
TRANSLATION_TOL = 1e-6
"""Metres: see ``ROTATION_TOL``."""


def _kind_key(kind_a: str, kind_b: str) -> tuple[str, str]:
    return (kind_a, kind_b) if kind_a <= kind_b else (kind_b, kind_a)


class AssemblyModel:
    """Parts (graph vertices with attributes), their types, and the mating rules between kinds.

    Parameters
    ----------
    name : str
        Model name (a dataset's model file is usually named after it).
    part_types : mapping of str to PartType
    parts : mapping of part name to type name
        In a fixed order; adjacency matrices and part indices follow it.
    mating_rules : iterable of MatingRule
        At most one rule per unordered pair of kinds.

    Raises ``ValueError`` naming the culprit when a part has an unknown type, a rule repeats a
    kind pair, or a symmetry would map a legal twist to one its mating rule forbids.
    """

    def __init__(
        self,
        name: str,
        part_types: Mapping[str, PartType],
        parts: Mapping[str, str],
        mating_rules: Iterable[MatingRule],
        description: str = "",
        factor_specs: Mapping[str, Mapping[str, object]] | None = None,
        source: str | None = None,
        part_colors: Mapping[str, tuple[float, float, float]] | None = None,
    ) -> None:
        self.name = name
        self.description = description
        self.part_colors: dict[str, tuple[float, float, float]] = dict(part_colors or {})
        unknown = sorted(set(self.part_colors) - set(parts))
        if unknown:
            raise ValueError(f"a colour for '{unknown[0]}', which is not a part; parts: {', '.join(parts)}")
        self.factor_specs: dict[str, dict[str, object]] = {k: dict(v) for k, v in (factor_specs or {}).items()}
        self.source = source
        self.part_types: dict[str, PartType] = dict(part_types)
        self.part_type_of: dict[str, str] = dict(parts)
        for part, type_name in self.part_type_of.items():
            if type_name not in self.part_types:
                raise ValueError(
                    f"part '{part}' has unknown type '{type_name}'; "
                    f"types: {', '.join(sorted(self.part_types))}"
                )
        self.part_names: tuple[str, ...] = tuple(self.part_type_of)
        self.part_index: dict[str, int] = {p: i for i, p in enumerate(self.part_names)}
        self.rules: dict[tuple[str, str], MatingRule] = {}
        for rule in mating_rules:
            key = _kind_key(*rule.kinds)
            if key in self.rules:
                raise ValueError(f"two mating rules for kinds {key}")
            self.rules[key] = rule
        self._check_twists_closed_under_symmetry()
        self.fingerprint: str = self._compute_fingerprint()
        self._pose_cache: dict[Joint, tuple[Pose, Pose] | None] = {}
        self._engage_cache: dict[tuple[str, str, str, str, int], tuple[tuple[str, str, int], ...]] = {}

    # ----------------------------------------------------------------- lookups
    def type_of(self, part: str) -> PartType:
        """The part type of ``part``; ``UnknownPartError`` lists the model's parts otherwise."""
        try:
            return self.part_types[self.part_type_of[part]]
        except KeyError:
            raise UnknownPartError(part, self.name, self.part_names) from None

    def contact(self, part: str, contact: str) -> ContactPoint:
        """The contact point ``contact`` of ``part``, with typed errors naming valid choices."""
        part_type = self.type_of(part)
        try:
            return part_type.contact(contact)
        except KeyError:
            raise UnknownContactError(part, contact, part_type.contact_names) from None

    def rule_for(self, kind_a: str, kind_b: str) -> MatingRule | None:
        """The mating rule between two contact kinds, or ``None`` when they cannot mate."""
        return self.rules.get(_kind_key(kind_a, kind_b))

    def mating_partners(self, kind: str) -> list[str]:
        """Sorted contact kinds that ``kind`` may mate with."""
        return sorted({b if a == kind else a for a, b in self.rules if kind in (a, b)})

    def parts_of_type(self, type_name: str) -> tuple[str, ...]:
        """Parts of one type, in model order."""
        return tuple(p for p in self.part_names if self.part_type_of[p] == type_name)

    @property
    def has_geometry(self) -> bool:
        """Whether every contact of every part type has a pose."""
        return all(t.has_geometry for t in self.part_types.values())

    # ------------------------------------------------------------------ joints
    def check_joint(self, joint: Joint) -> MatingRule:
        """Validate a joint against the model and return its mating rule.

        Raises ``UnknownPartError`` / ``UnknownContactError`` for names the model lacks and
        ``IncompatibleContactsError`` for a self-joint, kinds that do not mate, or a twist the
        rule does not allow.
        """
        self.type_of(joint.part_a)
        self.type_of(joint.part_b)
        if joint.part_a == joint.part_b:
            raise IncompatibleContactsError(f"joint {joint} connects part '{joint.part_a}' to itself")
        contact_a = self.contact(joint.part_a, joint.contact_a)
        contact_b = self.contact(joint.part_b, joint.contact_b)
        rule = self.rule_for(contact_a.kind, contact_b.kind)
        if rule is None:
            mates = self.mating_partners(contact_a.kind)
            raise IncompatibleContactsError(
                f"joint {joint}: contact kinds '{contact_a.kind}' and '{contact_b.kind}' do not "
                f"mate in model '{self.name}'; '{contact_a.kind}' mates with: "
                f"{', '.join(mates) or '(nothing)'}"
            )
        if joint.twist_deg not in rule.twists_deg:
            raise IncompatibleContactsError(
                f"joint {joint}: twist {joint.twist_deg} deg is not allowed between "
                f"'{contact_a.kind}' and '{contact_b.kind}'; allowed: {list(rule.twists_deg)}"
            )
        return rule

    def joint_pose(self, joint: Joint) -> Pose | None:
        """``T_{part_a}_{part_b}`` fixed by the joint, or ``None`` in a topology-only model.

        ``T_a_b = T_a_ca @ Rz(theta) @ F @ inv(T_b_cb)`` with ``F = Rx(pi)``; cached per joint.
        The joint is assumed valid (see :meth:`check_joint`).
        """
        poses = self._joint_poses(joint)
        return None if poses is None else poses[0]

    def pose_from(self, joint: Joint, part: str) -> Pose | None:
        """Pose of the joint's other part in the frame of ``part`` (one end of the joint)."""
        poses = self._joint_poses(joint)
        if poses is None:
            return None
        return poses[0] if part == joint.part_a else poses[1]

    def _joint_poses(self, joint: Joint) -> tuple[Pose, Pose] | None:
        """(T_a_b, T_b_a) of a joint, cached."""
        if joint not in self._pose_cache:
            pose_a = self.contact(joint.part_a, joint.contact_a).pose
            pose_b = self.contact(joint.part_b, joint.contact_b).pose
            if pose_a is None or pose_b is None:
                self._pose_cache[joint] = None
            else:
                forward = pose_a @ twist_pose(joint.twist_deg) @ MATE_FLIP @ invert(pose_b)
                self._pose_cache[joint] = (forward, invert(forward))
        return self._pose_cache[joint]

    def engaged_joints(self, joint: Joint) -> frozenset[Joint]:
        """``joint`` plus every joint its relative pose engages under ``engage_all`` rules.

        For a rule without ``engage_all`` this is just ``{joint}``. Otherwise every pair
        (contact c of part a, contact d of part b) whose kinds mate under an ``engage_all`` rule
        and whose frames coincide (up to an allowed twist) under ``T_a_b`` is included.
        """
        rule = self.check_joint(joint)
        if not rule.engage_all or self.joint_pose(joint) is None:
            return frozenset((joint,))
        type_a = self.part_type_of[joint.part_a]
        type_b = self.part_type_of[joint.part_b]
        key = (type_a, type_b, joint.contact_a, joint.contact_b, joint.twist_deg)
        if key not in self._engage_cache:
            self._engage_cache[key] = self._coincident_pairs(
                self.part_types[type_a], self.part_types[type_b], self.joint_pose(joint)
            )
        return frozenset(
            Joint(joint.part_a, c, joint.part_b, d, twist) for c, d, twist in self._engage_cache[key]
        )

    def _coincident_pairs(
        self, type_a: PartType, type_b: PartType, pose_a_b: Pose
    ) -> tuple[tuple[str, str, int], ...]:
        """Contact pairs (c on a, d on b, twist) whose mated frames reproduce ``pose_a_b``."""
        pairs = []
        for contact_a in type_a.contacts:
            for contact_b in type_b.contacts:
                rule = self.rule_for(contact_a.kind, contact_b.kind)
                if rule is None or not rule.engage_all:
                    continue
                # Mated frames coincide: T_a_ca Rz(theta) F == T_a_b T_b_cb.
                target = invert(contact_a.pose) @ pose_a_b @ contact_b.pose @ MATE_FLIP
                if np.linalg.norm(target[:3, 3]) > TRANSLATION_TOL:
                    continue
                if not np.allclose(target[:3, 2], (0.0, 0.0, 1.0), atol=ROTATION_TOL):
                    continue
                angle = float(np.degrees(np.arctan2(target[1, 0], target[0, 0]))) % 360.0
                for twist in rule.twists_deg:
                    if min(abs(angle - twist), 360.0 - abs(angle - twist)) < 1e-4:
                        pairs.append((contact_a.name, contact_b.name, twist))
        return tuple(pairs)

    # -------------------------------------------------------------- validation
    def _check_twists_closed_under_symmetry(self) -> None:
        """Every relabelling must map a legal joint to a legal joint: twists + phi_a + phi_b."""
        offsets: dict[str, set[int]] = {}
        for part_type in self.part_types.values():
            for element in part_type.group:
                for index, contact in enumerate(part_type.contacts):
                    offsets.setdefault(contact.kind, {0}).add(element.twist_offsets_deg[index])
        for (kind_a, kind_b), rule in self.rules.items():
            allowed = set(rule.twists_deg)
            for twist in rule.twists_deg:
                for phi_a in offsets.get(kind_a, {0}):
                    for phi_b in offsets.get(kind_b, {0}):
                        if (twist + phi_a + phi_b) % 360 not in allowed:
                            raise ValueError(
                                f"mating rule {kind_a}-{kind_b}: a part symmetry turns twist "
                                f"{twist} into {(twist + phi_a + phi_b) % 360} deg, which the "
                                f"rule does not allow; allowed twists must include it"
                            )

    def _compute_fingerprint(self) -> str:
        """A digest of everything that defines joints and symmetries (poses rounded to 1 um)."""
        digest = hashlib.sha256(self.name.encode())
        for part, type_name in self.part_type_of.items():
            digest.update(f"part {part}:{type_name};".encode())
        for type_name in sorted(self.part_types):
            part_type = self.part_types[type_name]
            digest.update(f"type {type_name};".encode())
            for contact in part_type.contacts:
                pose = "none" if contact.pose is None else np.round(contact.pose, 6).tobytes().hex()
                digest.update(f"{contact.name}:{contact.kind}:{pose};".encode())
            for element in part_type.group:
                digest.update(f"{element.permutation}{element.twist_offsets_deg};".encode())
        for key in sorted(self.rules):
            rule = self.rules[key]
            digest.update(f"rule {key}{rule.twists_deg}{rule.engage_all};".encode())
        return digest.hexdigest()[:16]

    def __repr__(self) -> str:
        return (
            f"AssemblyModel({self.name!r}, parts={len(self.part_names)}, "
            f"types={len(self.part_types)}, rules={len(self.rules)})"
        )
