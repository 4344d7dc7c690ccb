"""Where things are on the blocks twin's table before the build, and who builds.

The table is the plane z = 0 (metres); the builder sits at the image's bottom edge (world -y),
the basket of blocks is on the left (world -x), the reference model stands in the lower right
(the paper's study, Sec. V-B). The hands wait at ``REST`` (off the table) or ``READY``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel
from factorasm.geometry.lie import se3_exp
from factorasm.geometry.se3 import make_pose
from factorasm.twins.blocks.bricks import HEIGHT_M, Slot
from factorasm.twins.blocks.meshes import BASKET_FLOOR_M
from factorasm.twins.common.motion import yaw_pose

Array = NDArray[np.float64]
WORK_PLACE = np.array([0.02, 0.03, 0.0])
BASKET_CENTRE = np.array([-0.25, 0.04, 0.0])
REFERENCE_PLACE = np.array([0.24, -0.16, 0.0])
REST = {"right": np.array([0.16, -0.36, 0.12]), "left": np.array([-0.16, -0.36, 0.12])}
READY = {"right": np.array([0.02, -0.14, 0.13]), "left": np.array([-0.14, -0.2, 0.12])}
"""Where a hand waits between actions that follow one another without a pause."""
PALM_DOWN = se3_exp([np.pi, 0.0, 0.0, 0.0, 0.0, 0.0])
"""A hand frame's half turn about its x axis: its z (the palm normal) then points down."""


def initial_poses(model: AssemblyModel, basket: Array, rng: np.random.Generator) -> Array:
    """(N + 2, 4, 4) the blocks lying on the floor of the ``basket`` (its pose) in two columns
    of four, the hands at rest."""
    order = rng.permutation(len(model.part_names))
    poses = []
    for k in order:
        column, row = divmod(int(k), 4)
        position = [(column - 0.5) * 0.12 + rng.uniform(-0.01, 0.01), (row - 1.5) * 0.045, BASKET_FLOOR_M]
        poses.append(basket @ make_pose(translation=position) @ yaw_pose(rng.uniform(-0.12, 0.12) + np.pi * rng.integers(2)))
    rests = [make_pose(translation=REST[h]) @ yaw_pose(np.pi / 2) @ PALM_DOWN for h in ("right", "left")]
    return np.stack([*poses, *rests])


def reference_poses(target_stack: dict[str, Slot], rng: np.random.Generator) -> dict[str, Array]:
    """The reference model's brick poses (a second set of bricks, standing in the lower right)."""
    lowest = min(s.level for s in target_stack.values())
    frame = make_pose(translation=REFERENCE_PLACE + [0.0, 0.0, -lowest * HEIGHT_M]) @ yaw_pose(rng.uniform(-0.3, 0.3))
    return {part: frame @ slot.pose() for part, slot in target_stack.items()}


SKIN_TONES = ((0.94, 0.78, 0.66), (0.87, 0.67, 0.53), (0.76, 0.55, 0.41), (0.55, 0.37, 0.26), (0.36, 0.24, 0.17))
"""sRGB skin tones from light to dark (the Fitzpatrick scale's range, as sRGB)."""


def skin_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    base = np.array(SKIN_TONES[int(rng.integers(len(SKIN_TONES)))])
    return tuple(float(v) for v in np.clip(base * rng.uniform(0.93, 1.07, 3), 0.0, 1.0))
