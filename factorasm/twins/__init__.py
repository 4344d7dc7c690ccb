"""Synthetic twins of the paper's recordings, in the dataset format.

``chair/`` is the IKEA-chair twin (its configuration, build orders and marker cameras),
``blocks/`` the DUPLO blocks twin (builders, performance, IMUs, and its RGB-D renderer
``rgbd`` with ``meshes``, ``hands``, ``shaders`` and the sensor model ``structured_light``);
``common/`` holds what both are built from: ``motion`` (continuous rigid motion of parts),
``knobs`` (validated configurations), the audits of what a twin gives away and simulated poses;
``cache`` keeps generated twins under a digest of their folders.
"""

from factorasm.twins.chair.builds import build_actions, manual_steps
from factorasm.twins.cache import cached_blocks_twin, cached_twin
from factorasm.twins.chair.twin import (
    CHAIR_MODEL,
    FINISHED_CHAIR,
    PhysicalEvents,
    marker_bundles,
    part_boxes,
    simulate_ikea_chair,
    twin_videos,
)
from factorasm.twins.chair.config import TwinConfig
from factorasm.twins.common.knobs import config_dict

__all__ = [
    "CHAIR_MODEL", "FINISHED_CHAIR", "PhysicalEvents", "TwinConfig", "build_actions", "cached_blocks_twin", "cached_twin",
    "config_dict",
    "manual_steps", "marker_bundles", "part_boxes", "simulate_ikea_chair", "twin_videos",
]
