"""Validation of joint sets: what makes a set of joints an assembly state (paper, Sec. III).

A set of joints is a valid state when every joint is one the model allows (known parts and
contacts, mating kinds, twists), it holds every contact its joints engage (``engage_all``), no
contact holds two joints, and, in a model with contact geometry, every cycle of joints agrees
on the relative poses it implies (within ``ROTATION_TOL`` / ``TRANSLATION_TOL``).

These functions work on plain joint sets, below both :mod:`factorasm.assembly.state` (states
are validated joint sets) and :mod:`factorasm.assembly.actions` (an action is applied by
validating the joints it adds), so neither imports the other to validate.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping

import numpy as np

from factorasm.assembly.joints import Joint
from factorasm.assembly.model import ROTATION_TOL, TRANSLATION_TOL, AssemblyModel
from factorasm.errors import ContactOccupiedError, InconsistentGeometryError
from factorasm.geometry import Pose, pose_difference

_ENTRY_TOL = min(ROTATION_TOL, TRANSLATION_TOL) / 2
"""Entry-wise bound under which two poses certainly agree within both tolerances."""

Contact = tuple[str, str]
"""A (part, contact) pair."""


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
        poses, parent = spanning_poses(model, neighbours, root)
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


def spanning_poses(
    model: AssemblyModel, neighbours: Mapping[str, Iterable[Joint]], root: str
) -> tuple[dict[str, Pose], dict[str, Joint]]:
    """Breadth-first ``T_root_part`` (4x4) for every part of ``root``'s component, and the tree
    joint reaching each part; ``neighbours`` maps a part to its joints (missing: none)."""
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
