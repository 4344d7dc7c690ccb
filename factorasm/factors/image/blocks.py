"""Per-block poses from a frame, for the pose-graph route (beyond the paper).

Instead of registering every hypothesis, each brick is registered alone (a one-brick template,
:func:`block_templates`) with the same score and search as a component (:mod:`.registration`):
its colour's patches give the starts, so a brick whose colour the frame does not show is not
observed. A detection is kept where it beats the out-of-view floor and shows ``min_pixels``
footprint pixels. Bricks of one colour compete for the same patches, so detections are taken
best first and each claims its footprint: a later one is kept only if it still beats the floor
with the claimed pixels unseen and shows ``min_pixels`` of its own. Its pose goes to the :class:`~factorasm.factors.pose_graph.PoseGraphFactor`,
whose between-factors come from each hypothesis's stud joints, as a
:class:`~factorasm.data.format.observations.PoseObservations` (:func:`block_observations`).

**Covariance.** The cost is a sum of squared residuals over pixels, so it is read as ``-2 log``
of a likelihood: its curvature about the optimum, by central differences of ``h_m`` and
``h_deg`` along x, y and yaw, is twice the information of those three. Each variance is ``2 /
H_ii`` (diagonal; never below ``floor_m`` or ``floor_deg`` squared); a direction the cost does not
curve along drops the detection. A brick resting on the table is held there: height, roll and
pitch take ``rest_m`` and ``rest_deg``; a held one (above the search's ``rest_m``) has them
unmeasured, ``held_m`` and ``held_deg``. GTSAM's order is ``[omega, v]`` in the body frame; the
table-frame translation variances are turned into it by the brick's yaw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.data.format.observations import PoseObservations
from factorasm.factors.image.anchors import Patch
from factorasm.factors.image.bricks import brick_shapes
from factorasm.factors.image.registration import (ResidualWeights, SearchSettings, base_pose, floor_cost,
                                                  footprint, footprint_cost, register)
from factorasm.factors.image.templates import ComponentTemplate, component_template
from factorasm.factors.image.views import FrameView

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DetectionSettings:
    """Which detections count and how their covariance is read (module docstring)."""

    min_pixels: int = 40
    h_m: float = 0.001
    h_deg: float = 1.0
    floor_m: float = 0.0003
    floor_deg: float = 0.3
    rest_m: float = 0.001
    rest_deg: float = 1.0
    held_m: float = 0.01
    held_deg: float = 10.0


@dataclass(frozen=True)
class BlockDetection:
    """One brick found: ``T_world_part`` (4, 4), ``covariance`` (6, 6) in GTSAM's ``[omega, v]``
    body order, its ``score`` and ``pixels``."""

    part: str
    T_world_part: Array
    covariance: Array
    score: float
    pixels: int


def block_templates(model: AssemblyModel, features: dict[str, Array]) -> dict[str, ComponentTemplate]:
    """A one-brick template per part of ``model``."""
    empty, shapes = AssemblyState.empty(model), brick_shapes(model)
    return {part: component_template(empty, (part,), shapes, features) for part in model.part_names}


def _curvature(view: FrameView, template: ComponentTemplate, params: Array, weights: ResidualWeights,
               settings: DetectionSettings, spacing_m: float) -> Array | None:
    """(3,) the cost's second differences along x, y and yaw at ``params``; None where one is not positive."""
    centre, _ = footprint_cost(view, template, base_pose(params), weights, spacing_m)
    curvature = []
    for axis, step in ((0, settings.h_m), (1, settings.h_m), (3, np.radians(settings.h_deg))):
        shifted = []
        for sign in (1.0, -1.0):
            moved = params.copy()
            moved[axis] += sign * step
            shifted.append(footprint_cost(view, template, base_pose(moved), weights, spacing_m)[0])
        second = (shifted[0] - 2 * centre + shifted[1]) / step ** 2
        if not (np.isfinite(second) and second > 0):
            return None
        curvature.append(second)
    return np.array(curvature)


def detect_blocks(coarse: FrameView, fine: FrameView, templates: dict[str, ComponentTemplate],
                  colours: dict[str, int], patches: Sequence[Patch], T_world_camera: Array,
                  weights: ResidualWeights = ResidualWeights(), search: SearchSettings = SearchSettings(),
                  settings: DetectionSettings = DetectionSettings()) -> list[BlockDetection]:
    """The bricks of ``templates`` found in one frame (module docstring); ``colours`` gives each
    part's palette index."""
    candidates = []
    for part, template in templates.items():
        registration = register(coarse, fine, template, np.array([colours[part]]), patches, weights, search,
                                floor=floor_cost(fine, template, weights, search.spacing_m))
        if not registration.floor and registration.footprint >= settings.min_pixels:
            candidates.append((registration.score, part, registration))
    found, claimed = [], np.zeros(fine.camera.shape, dtype=bool)
    T_world_table = T_world_camera @ fine.T_camera_table
    for _, part, registration in sorted(candidates, key=lambda c: -c[0]):
        template = templates[part]
        shape = footprint(fine, template, registration.T_table_base, search.spacing_m)
        own = ~claimed[shape.rows, shape.columns]
        unclaimed = replace(fine, valid=fine.valid & ~claimed)
        cost, _ = footprint_cost(unclaimed, template, registration.T_table_base, weights, search.spacing_m)
        if own.sum() < settings.min_pixels or -cost <= -floor_cost(fine, template, weights, search.spacing_m):
            continue  # its pixels are another brick's: two bricks of one colour on one patch
        curvature = _curvature(fine, template, registration.params, weights, settings, search.spacing_m)
        if curvature is None:
            continue
        claimed[shape.rows, shape.columns] = True
        held = registration.params[2] > search.rest_m
        found.append(_detection(part, template, registration, curvature, T_world_table, settings, held))
    return found


def _detection(part: str, template: ComponentTemplate, registration, curvature: Array,  # noqa: ANN001
               T_world_table: Array, settings: DetectionSettings, held: bool) -> BlockDetection:
    """The detection of a registered brick, its covariance from the cost's ``curvature`` (module docstring)."""
    variance = 2.0 / curvature
    sx, sy = np.maximum(np.sqrt(variance[:2]), settings.floor_m)
    syaw = max(np.sqrt(variance[2]), np.radians(settings.floor_deg))
    pose = T_world_table @ registration.T_table_base @ template.T_base_part[0]
    yaw = registration.params[3]
    turn = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    covariance = np.zeros((6, 6))
    tilt, height = (settings.held_deg, settings.held_m) if held else (settings.rest_deg, settings.rest_m)
    covariance[0, 0] = covariance[1, 1] = np.radians(tilt) ** 2
    covariance[2, 2] = syaw ** 2
    covariance[3:5, 3:5] = turn.T @ np.diag([sx ** 2, sy ** 2]) @ turn  # the yaw turn alone: tilts are small
    covariance[5, 5] = height ** 2
    return BlockDetection(part, pose, covariance, registration.score, registration.footprint)


def block_observations(parts: Sequence[str], detections: Sequence[Sequence[BlockDetection]]) -> PoseObservations:
    """(K keyframes) of detections as pose observations of ``parts`` (unobserved where none)."""
    index = {part: n for n, part in enumerate(parts)}
    poses = np.tile(np.eye(4), (len(detections), len(parts), 1, 1))
    observed = np.zeros((len(detections), len(parts)), dtype=bool)
    covariance = np.full((len(detections), len(parts), 6, 6), np.nan)
    for k, frame in enumerate(detections):
        for detection in frame:
            n = index[detection.part]
            poses[k, n], observed[k, n], covariance[k, n] = detection.T_world_part, True, detection.covariance
    return PoseObservations.create(parts, poses, observed, covariance)
