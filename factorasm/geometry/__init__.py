"""SE(3) helpers shared by every layer: poses are 4x4 float64 arrays T_frame_body.

Readers of geometry files (LDraw, meshes) live in :mod:`factorasm.geometry.formats` and are not
loaded by ``import factorasm.geometry``."""

import warnings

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


def __getattr__(name: str) -> object:
    """``LDrawGeometry`` and ``load_ldraw``, deprecated here (issue 20): read from
    :mod:`factorasm.geometry.formats.ldraw` on first use, so ``import factorasm.geometry`` does not load it."""
    if name in ("LDrawGeometry", "load_ldraw"):
        warnings.warn(f"factorasm.geometry.{name} moved to factorasm.geometry.formats.ldraw.{name}; import it from "
                      f"there (the old name goes in the next release)", DeprecationWarning, stacklevel=2)
        from factorasm.geometry.formats import ldraw

        return getattr(ldraw, name)
    raise AttributeError(f"module 'factorasm.geometry' has no attribute {name!r}")
