"""Synthetic twins of the paper's recordings, in the dataset format.

``chair`` is the IKEA-chair twin, ``blocks`` the DUPLO blocks twin (with its renderer
``rgbd`` and sensor model ``structured_light``); ``motion`` (continuous rigid motion of parts) and
``sensors`` (marker cameras: visibility, occlusion, noise, pose flips) are the shared pieces a
twin is built from; ``audit`` measures what a twin gives away; ``cache`` keeps generated twins.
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
from factorasm.twins.chair.config import TwinConfig, config_dict

__all__ = [
    "CHAIR_MODEL", "FINISHED_CHAIR", "PhysicalEvents", "TwinConfig", "build_actions", "cached_blocks_twin", "cached_twin",
    "config_dict",
    "manual_steps", "marker_bundles", "part_boxes", "simulate_ikea_chair", "twin_videos",
]
