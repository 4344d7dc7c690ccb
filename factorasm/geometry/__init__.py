"""SE(3) helpers shared by every layer: poses are 4x4 float64 arrays T_frame_body.

Readers of geometry files (LDraw, meshes) live in :mod:`factorasm.geometry.formats` and are not
loaded by ``import factorasm.geometry``."""

from factorasm.geometry.se3 import (
    Pose,
    frame_from_axes,
    invert,
    is_rigid,
    make_pose,
    pose_difference,
    poses_close,
    rot_x,
    rot_z,
    rotation_about,
)

__all__ = [
    "Pose",
    "frame_from_axes",
    "invert",
    "is_rigid",
    "make_pose",
    "pose_difference",
    "poses_close",
    "rot_x",
    "rot_z",
    "rotation_about",
]
