"""The image factor's shape model of a brick: a box body with open cylindrical studs on top.

Built from the assembly model (:func:`brick_shapes`): the studs are the part type's contacts of
kind ``stud`` (their centres give the stud grid and the body's height, the anti-studs lie on the
body's floor at z = 0), the body's plan is the stud grid grown by half a pitch on every side. The
stud's radii and height are the factor's parameters; their defaults are the LDraw parts
library's DUPLO stud (``stud7.dat``, placed by ``stug7-2x2.dat`` at a height scale of 2.75): an
open tube of outer radius 12 LDU (4.8 mm), hole radius 9 LDU (3.6 mm) and height 11 LDU (4.4 mm),
1 LDU = 0.4 mm. Its hole's floor is the body's top face.

Frames: the part frame of the model file (z up through the studs, the body's floor at z = 0).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel
from factorasm.errors import FactorasmError

Array = NDArray[np.float64]
LDU_M = 0.0004
"""One LDraw unit in metres."""
DUPLO_STUD = {"stud_radius": 12 * LDU_M, "stud_hole_radius": 9 * LDU_M, "stud_height": 11 * LDU_M}
"""The LDraw DUPLO stud's outer radius, hole radius and height (module docstring), metres."""


class ImageGeometryError(FactorasmError, ValueError):
    """A part the image factor cannot model, or a bad shape setting; the message says which."""


@dataclass(frozen=True)
class BrickShape:
    """A brick in its part frame: the body ``[-half_x, half_x] x [-half_y, half_y] x [0, height]``,
    ``studs`` (K, 2) stud centres on its top face, each an open tube of ``stud_radius``, hole
    ``stud_hole_radius`` and ``stud_height`` above the top face (metres)."""

    half_x: float
    half_y: float
    height: float
    studs: Array
    stud_radius: float = DUPLO_STUD["stud_radius"]
    stud_hole_radius: float = DUPLO_STUD["stud_hole_radius"]
    stud_height: float = DUPLO_STUD["stud_height"]

    def __post_init__(self) -> None:
        for name in ("half_x", "half_y", "height", "stud_radius", "stud_hole_radius", "stud_height"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ImageGeometryError(f"brick shape {name} must be a finite length > 0, got {value!r}")
        if not self.stud_hole_radius < self.stud_radius:
            raise ImageGeometryError(f"the stud hole radius {self.stud_hole_radius} must be below the stud radius "
                                     f"{self.stud_radius}")
        studs = np.asarray(self.studs, dtype=np.float64).reshape(-1, 2)
        studs.setflags(write=False)
        object.__setattr__(self, "studs", studs)

    def corners(self) -> Array:
        """(8, 3) corners of the box bounding the body and the studs, in the part frame."""
        top = self.height + self.stud_height
        return np.array([[x, y, z] for x in (-self.half_x, self.half_x) for y in (-self.half_y, self.half_y)
                         for z in (0.0, top)])


def brick_shapes(model: AssemblyModel, stud: Mapping[str, float] | None = None) -> dict[str, BrickShape]:
    """The :class:`BrickShape` of every part type of ``model`` (by type name); ``stud`` overrides
    the stud's radii and height (keys of :data:`DUPLO_STUD`). A part type without stud contacts
    or with studs off one plane is an :class:`ImageGeometryError` naming it."""
    stud = dict(DUPLO_STUD, **(stud or {}))
    unknown = sorted(set(stud) - set(DUPLO_STUD))
    if unknown:
        raise ImageGeometryError(f"unknown stud setting {unknown[0]!r}; settings: {', '.join(DUPLO_STUD)}")
    shapes = {}
    for name, part_type in model.part_types.items():
        centres = []
        for contact in part_type.contact_names:
            point = part_type.contact(contact)
            if point.kind == "stud":
                if point.pose is None:
                    raise ImageGeometryError(f"part type {name!r}: stud {contact!r} has no position in the model file")
                centres.append(point.pose[:3, 3])
        if not centres:
            raise ImageGeometryError(f"part type {name!r} has no contacts of kind 'stud': the image factor models "
                                     f"bricks with studs on top")
        centres = np.array(centres)
        if np.ptp(centres[:, 2]) > 1e-9 or centres[0, 2] <= 0:
            raise ImageGeometryError(f"part type {name!r}: its studs must lie on one plane above z = 0")
        pitch = _pitch(centres[:, :2])
        half = np.abs(centres[:, :2]).max(axis=0) + pitch / 2
        shapes[name] = BrickShape(float(half[0]), float(half[1]), float(centres[0, 2]), centres[:, :2], **stud)
    return shapes


def _pitch(centres: Array) -> float:
    """The smallest distance between two stud centres (a single stud: LDraw's DUPLO pitch of
    40 LDU, its studs sitting at +/-20 LDU in ``stug7-2x2.dat``)."""
    if len(centres) == 1:
        return 40 * LDU_M
    gaps = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    return float(gaps[gaps > 0].min())
