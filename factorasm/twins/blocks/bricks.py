"""The blocks twin's own stacking geometry: DUPLO bricks on a stud lattice.

Bricks of one stack are axis-aligned on a lattice of stud pitch ``p`` (16.0 mm) and body
height ``h`` (19.2 mm): LDraw's DUPLO bricks (40 and 48 LDU of 0.4 mm; parts 3437 and 3011),
not the part model's 15.9 mm pitch, so a factor that uses ``models/duplo_blocks.toml`` faces a
model error of 0.1 mm per stud step (and the clutch play of :mod:`~factorasm.twins.blocks.scene`). A :class:`Slot` ``(ix, iy, level, quarter)`` puts a brick's frame at
``T = Tr(ix p, iy p, level h) Rz(quarter 90 deg)`` in the stack's frame (a brick's frame: bottom
face at z = 0, centred; the part model's). Every brick has an even number of studs along each
side, so stud centres sit at half-integer lattice points and a brick covers the unit cells
``[ix - a, ix + a - 1] x [iy - b, iy + b - 1]`` (``2a x 2b`` its turned stud counts) at its level.

This is what the simulated builder can physically do, written apart from the part model's
joint algebra: two bricks of one level collide when they share a cell; a brick rests on those
of the level below whose cells it shares, one stud in each shared cell. The joints of the
labels are then read off the model (:func:`contact_joints`), and the tests check that the two
agree (one engaged stud per shared cell, the same lattice offsets as the model's at the
model's own pitch, :func:`model_lattice`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, Joint
from factorasm.assembly.modelfile import BUILTIN_MODELS

Array = NDArray[np.float64]
BLOCKS_MODEL = BUILTIN_MODELS / "duplo_blocks.toml"
"""The shipped model of the blocks twin, whose part types :data:`STUDS` describes."""
PITCH_M = 0.016
"""Stud pitch of the twin's bricks (m): LDraw's 40 LDU."""
HEIGHT_M = 0.0192
"""Body height of the twin's bricks (m): LDraw's 48 LDU."""
STUDS = {"brick_2x2": (2, 2), "brick_2x4": (4, 2)}
"""Studs along the brick's x and y, per part type of ``models/duplo_blocks.toml``."""


@dataclass(frozen=True, order=True)
class Slot:
    """A brick's place in a stack: lattice centre ``(ix, iy)``, ``level`` (0 on the table) and
    ``quarter`` turns about the vertical (0..3)."""

    ix: int
    iy: int
    level: int
    quarter: int

    def pose(self, pitch: float = PITCH_M, height: float = HEIGHT_M) -> Array:
        """(4, 4) ``T_stack_brick`` on a lattice of ``pitch`` and ``height`` (default the twin's)."""
        angle = np.pi / 2 * self.quarter
        pose = np.eye(4)
        pose[:2, :2] = np.round([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        pose[:3, 3] = (self.ix * pitch, self.iy * pitch, self.level * height)
        return pose

    def cells(self, kind: str) -> frozenset[tuple[int, int]]:
        """The lattice cells the brick of part type ``kind`` covers at its level."""
        nx, ny = STUDS[kind]
        if self.quarter % 2:
            nx, ny = ny, nx
        return frozenset((self.ix + i, self.iy + j) for i in range(-nx // 2, nx // 2) for j in range(-ny // 2, ny // 2))


Stack = Mapping[str, Slot]
"""Bricks of one work area by part name."""


def kind_of(model: AssemblyModel, part: str) -> str:
    """The part type name of ``part`` (``brick_2x2`` or ``brick_2x4``)."""
    return model.part_type_of[part]


def collides(model: AssemblyModel, stack: Stack, part: str, slot: Slot) -> bool:
    """Whether ``part`` at ``slot`` would share a cell with a brick of its level in ``stack``."""
    cells = slot.cells(kind_of(model, part))
    return any(other != part and s.level == slot.level and cells & s.cells(kind_of(model, other))
               for other, s in stack.items())


def supports(model: AssemblyModel, stack: Stack, part: str, slot: Slot) -> list[str]:
    """Bricks of ``stack`` one level below ``slot`` that ``part`` would rest on."""
    cells = slot.cells(kind_of(model, part))
    return sorted(other for other, s in stack.items()
                  if other != part and s.level == slot.level - 1 and cells & s.cells(kind_of(model, other)))


def covered(model: AssemblyModel, stack: Stack, part: str) -> bool:
    """Whether some brick of ``stack`` rests on ``part`` (it cannot be pulled off then)."""
    slot = stack[part]
    cells = slot.cells(kind_of(model, part))
    return any(s.level == slot.level + 1 and cells & s.cells(kind_of(model, other)) for other, s in stack.items())


def contact_joints(model: AssemblyModel, stack: Stack, part: str) -> frozenset[Joint]:
    """The model's joints between ``part`` (at its slot) and every brick it rests on or that
    rests on it: for each such pair, one stud/anti-stud pair whose joint pose equals the
    lattice's relative pose, completed by the model's ``engage_all`` rule."""
    joints: set[Joint] = set()
    slot = stack[part]
    for other, other_slot in stack.items():
        if other == part or abs(other_slot.level - slot.level) != 1:
            continue
        lower, upper = (other, part) if other_slot.level < slot.level else (part, other)
        if not stack[upper].cells(kind_of(model, upper)) & stack[lower].cells(kind_of(model, lower)):
            continue
        relative = np.linalg.inv(stack[lower].pose()) @ stack[upper].pose()
        joints |= _engaged(model, lower, upper, _relative_key(relative))
    return frozenset(joints)


def stack_joints(model: AssemblyModel, stack: Stack) -> frozenset[Joint]:
    """Every joint of ``stack`` (the assembly state it forms)."""
    return frozenset(j for part in stack for j in contact_joints(model, stack, part))


def model_lattice(model: AssemblyModel) -> tuple[float, float]:
    """The part model's own stud pitch and brick height (m), read off its 2x2 brick's studs:
    the spacing of their x coordinates and their height."""
    studs = np.array([c.pose[:3, 3] for c in model.part_types["brick_2x2"].contacts if c.kind == "stud"])
    return float(np.ptp(studs[:, 0])), float(studs[0, 2])


def _relative_key(relative: Array) -> tuple[int, int, int, int]:
    """``T_lower_upper`` as lattice steps ``(dx, dy, dlevel, quarter)``."""
    steps = np.round(relative[:3, 3] / (PITCH_M, PITCH_M, HEIGHT_M)).astype(int)
    quarter = round(float(np.arctan2(relative[1, 0], relative[0, 0])) / (np.pi / 2)) % 4
    return int(steps[0]), int(steps[1]), int(steps[2]), quarter


def _engaged(model: AssemblyModel, lower: str, upper: str, key: tuple[int, int, int, int]) -> frozenset[Joint]:
    pairs = _engaged_pairs(model, kind_of(model, lower), kind_of(model, upper), key)
    return frozenset(Joint(lower, c, upper, d, t) for c, d, t in pairs)


@lru_cache(maxsize=4096)
def _engaged_pairs(model: AssemblyModel, lower_kind: str, upper_kind: str,
                   key: tuple[int, int, int, int]) -> tuple[tuple[str, str, int], ...]:
    """Contact pairs engaged by an upper brick at lattice offset ``key`` on a lower one."""
    target = Slot(*key).pose(*model_lattice(model))  # the same offset on the model's own lattice
    lower_part = next(p for p, k in model.part_type_of.items() if k == lower_kind)
    upper_part = next(p for p, k in model.part_type_of.items() if k == upper_kind and p != lower_part)
    studs = [c.name for c in model.part_types[lower_kind].contacts if c.kind == "stud"]
    holes = [c.name for c in model.part_types[upper_kind].contacts if c.kind == "anti_stud"]
    for stud in studs:
        for hole in holes:
            for twist in (0, 90, 180, 270):
                joint = Joint(lower_part, stud, upper_part, hole, twist)
                relative = model.joint_pose(joint) if joint.part_a == lower_part else np.linalg.inv(model.joint_pose(joint))
                if np.allclose(relative, target, atol=1e-6):
                    return tuple(sorted((j.contact_a, j.contact_b, j.twist_deg) if j.part_a == lower_part
                                        else (j.contact_b, j.contact_a, j.twist_deg)
                                        for j in model.engaged_joints(joint)))
    raise ValueError(f"no stud of a {lower_kind} meets an anti-stud of a {upper_kind} at lattice offset {key}")


def stack_cells(model: AssemblyModel, stack: Stack) -> dict[int, set[tuple[int, int]]]:
    """Covered cells per level."""
    levels: dict[int, set[tuple[int, int]]] = {}
    for part, slot in stack.items():
        levels.setdefault(slot.level, set()).update(slot.cells(kind_of(model, part)))
    return levels


def candidate_slots(model: AssemblyModel, stack: Stack, part: str, margin: int = 1) -> Iterable[Slot]:
    """Every slot where ``part`` rests on at least one brick of ``stack`` without colliding."""
    levels = stack_cells(model, stack)
    for level, cells in sorted(levels.items()):
        xs, ys = [c[0] for c in cells], [c[1] for c in cells]
        for ix in range(min(xs) - margin, max(xs) + margin + 2):
            for iy in range(min(ys) - margin, max(ys) + margin + 2):
                for quarter in range(2 if STUDS[kind_of(model, part)][0] != STUDS[kind_of(model, part)][1] else 1):
                    slot = Slot(ix, iy, level + 1, quarter)
                    if supports(model, stack, part, slot) and not collides(model, stack, part, slot):
                        yield slot
