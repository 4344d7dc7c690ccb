"""The builder's hands and forearms, as the blocks twin's renderer draws them.

A hand is a palm ellipsoid, five fingers of three phalanges each (capsules: a tube with a sphere
at each joint) and a forearm, a capsule tapering from the wrist to the elbow. The grip curls the
fingers from flat to closed around a block (:func:`hand_primitives`); :func:`tube_matrices` and
:func:`sphere_matrices` map the renderer's unit tube and unit sphere onto the primitives.
Frames and units as in :mod:`factorasm.twins.blocks.rgbd`: metres, radians, world z up.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

@dataclass(frozen=True, eq=False)
class Hand:
    """One of the builder's hands with its forearm.

    ``pose`` is ``T_world_hand`` (4, 4): origin at the palm centre, z the palm normal (pointing
    down, towards what it grasps), x towards the fingers. ``elbow`` (3,) is the world point the
    forearm runs to; ``grip`` in [0, 1] curls the fingers from flat (0) to closed around a block
    (1); ``skin`` is sRGB. ``right`` says which hand it is: a right hand's thumb is on its -y side.
    """

    pose: Array
    elbow: Array
    grip: float
    skin: tuple[float, float, float]
    right: bool = True


_PALM_HALF = (0.045, 0.040, 0.015)  # semi-axes of the palm ellipsoid: 9 x 8 x 3 cm
_FINGER_BASES = np.array([  # hand frame, y on the thumb's side positive: index, middle, ring, little, thumb
    [0.030, 0.027, 0.0], [0.038, 0.009, 0.0], [0.037, -0.009, 0.0], [0.029, -0.027, 0.0], [0.005, 0.035, 0.008]])
"""Finger bases just inside the palm ellipsoid's rim (its x extent at y = 0.027 is 0.033 m)."""
_PHALANX_LENGTHS = np.array([
    [0.040, 0.024, 0.020], [0.045, 0.028, 0.021], [0.042, 0.026, 0.020], [0.034, 0.020, 0.018], [0.038, 0.030, 0.025]])
_FINGER_RADII = np.array([0.0095, 0.0098, 0.0092, 0.0082, 0.0105])
_TAPER = np.array([1.0, 0.92, 0.85])  # radius of each phalanx relative to its finger's
_YAW_OPEN = np.array([0.12, 0.04, -0.04, -0.12, 0.90])  # splay (rad) from x towards the thumb's side at grip 0
_YAW_CLOSE = np.array([-0.084, -0.028, 0.028, 0.084, -0.60])  # change of splay from grip 0 to 1
_FLEX_OPEN = np.array([[0.08] * 3] * 4 + [[0.25, 0.15, 0.15]])  # joint angles (rad) at grip 0
_FLEX_CLOSE = np.array([[1.25, 1.45, 0.90]] * 4 + [[0.60, 0.50, 0.50]])  # change from grip 0 to 1
_WRIST = (-0.07, 0.0, -0.004)  # start of the forearm's axis, hand frame
WRIST_RADIUS, ELBOW_RADIUS = 0.025, 0.035
"""Radii (m) of the forearm, a capsule tapering from the wrist to the elbow."""


class HandPrimitives(NamedTuple):
    """A hand as primitives, in world coordinates.

    ``palm`` (4, 4) maps the unit sphere onto the palm ellipsoid (``T_world_hand diag(a, b, c, 1)``);
    ``joints`` (5, 4, 3) are the joints of the index, middle, ring and little fingers and the
    thumb, base first (phalanx ``i`` of finger ``f`` is a capsule from ``joints[f, i]`` to
    ``joints[f, i + 1]`` of radius ``radii[f, i]``, (5, 3)); the forearm is a capsule from
    ``wrist`` (3,) to ``elbow`` (3,) whose radius tapers from :data:`WRIST_RADIUS` to :data:`ELBOW_RADIUS`.
    """

    palm: Array
    joints: Array
    radii: Array
    wrist: Array
    elbow: Array


def hand_primitives(hand: Hand) -> HandPrimitives:
    """The palm, fingers and forearm of ``hand``.

    With ``g = clip(grip, 0, 1)``, finger ``f`` leaves its base with yaw ``psi_f`` (from x towards
    the thumb's side) and bends towards +z (the palm side) at each joint by ``theta_fi``, both
    linear in ``g``; phalanx ``i`` points along ``(cos a cos psi, cos a sin psi, sin a)``, ``a`` the
    sum of the first ``i + 1`` joint angles. At ``g = 1`` the fingers curl by about 75, 90 and 55 deg.
    """
    g = float(np.clip(hand.grip, 0.0, 1.0))
    side = np.array([1.0, -1.0 if hand.right else 1.0, 1.0])  # mirror y for a right hand (thumb on -y)
    yaw = (_YAW_OPEN + g * _YAW_CLOSE)[:, None] * side[1]
    angles = np.cumsum(_FLEX_OPEN + g * _FLEX_CLOSE, axis=1)
    steps = np.stack([np.cos(angles) * np.cos(yaw), np.cos(angles) * np.sin(yaw), np.sin(angles)], -1)
    joints = np.concatenate([_FINGER_BASES[:, None] * side, steps * _PHALANX_LENGTHS[..., None]], axis=1)
    rotation, origin = hand.pose[:3, :3], hand.pose[:3, 3]
    return HandPrimitives(hand.pose @ np.diag([*_PALM_HALF, 1.0]), np.cumsum(joints, axis=1) @ rotation.T + origin,
                          _FINGER_RADII[:, None] * _TAPER, origin + rotation @ np.asarray(_WRIST),
                          np.asarray(hand.elbow, dtype=np.float64))


def tube_matrices(starts: Array, ends: Array, radii: Array) -> Array:
    """(n, 4, 4) affine maps of the unit tube (radius 1, z in [0, 1]) onto the cylinders from
    ``starts`` (n, 3) to ``ends`` (n, 3) of ``radii`` (n,): columns ``r x, r y, end - start, start``
    with ``(x, y, z)`` orthonormal and ``z`` along the axis."""
    axes = ends - starts
    z = axes / np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-9)
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    matrices = np.zeros((len(starts), 4, 4))
    matrices[:, :3, 0], matrices[:, :3, 1] = x * radii[:, None], np.cross(z, x) * radii[:, None]
    matrices[:, :3, 2], matrices[:, :3, 3], matrices[:, 3, 3] = axes, starts, 1.0
    return matrices


def sphere_matrices(centres: Array, radii: Array) -> Array:
    """(n, 4, 4) maps of the unit sphere onto spheres of ``radii`` (n,) about ``centres`` (n, 3)."""
    matrices = np.zeros((len(centres), 4, 4))
    matrices[:, [0, 1, 2], [0, 1, 2]] = radii[:, None]
    matrices[:, :3, 3], matrices[:, 3, 3] = centres, 1.0
    return matrices
