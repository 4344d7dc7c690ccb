"""SE(3) helpers shared by every layer: poses are 4x4 float64 arrays T_frame_body."""

from factorasm.geometry.ldraw import LDrawGeometry, load_ldraw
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
    "LDrawGeometry",
    "Pose",
    "frame_from_axes",
    "invert",
    "is_rigid",
    "load_ldraw",
    "make_pose",
    "pose_difference",
    "poses_close",
    "rot_x",
    "rot_z",
    "rotation_about",
]
