"""Per-block poses from a frame, for the pose-graph route (beyond the paper).

Instead of registering every hypothesis, each brick is registered alone (a one-brick template,
:func:`block_templates`) with the same score and search as a component (:mod:`.registration`):
its colour's patches give the starts, so a brick whose colour the frame does not show is not
observed. A detection is kept where it beats the out-of-view floor and shows ``min_pixels``
footprint pixels. Bricks of one colour compete for the same patches, so detections are taken
best first and each claims its footprint: a later one is kept only if it still beats the floor
and shows ``min_pixels`` of its own, with a claimed pixel hidden (cost 0) where the claimer lies
in front of it and unseen (``kappa``) where it does not. Then the bricks not found are
registered again with those claims (``rounds`` passes, while one finds more): a brick under
another, crossed, shows two separate ends, and alone it fits one end only. Each pose goes to
the :class:`~factorasm.factors.pose_graph.PoseGraphFactor`, whose between-factors come from
each hypothesis's stud joints, as a
:class:`~factorasm.data.format.observations.PoseObservations` (:mod:`.detections`).

**Covariance.** The cost is a sum of squared residuals over pixels, so it is read as ``-2 log``
of a likelihood: its curvature about the optimum, by central differences of ``h_m`` and
``h_deg`` along x, y and yaw, is twice the information of those three. Each variance is ``2 /
H_ii`` (diagonal; never below ``floor_m`` or ``floor_deg`` squared, 2 mm and 2 degrees, chosen
on the seed-2 twin by ``benchmarks/calibrate_pose_graph_route.py``); a direction the cost does
not curve along drops the detection. A brick resting on the table or on a stack
(:func:`stack_heights`, the search's ``rest_heights_m``) is held there: height, roll and pitch
take ``rest_m`` and ``rest_deg``; a held one (resting nowhere, so touching a hand) has them
unmeasured, ``held_m`` and ``held_deg``. GTSAM's order is ``[omega, v]`` in the body frame; the
table-frame translation variances are turned into it by the brick's yaw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.factors.image.anchors import Patch
from factorasm.factors.image.bricks import ImageGeometryError, brick_shapes
from factorasm.factors.image.registration import (ResidualWeights, SearchSettings, base_pose, floor_cost,
                                                  footprint, footprint_cost, register)
from factorasm.factors.image.templates import ComponentTemplate, component_template
from factorasm.factors.image.views import FrameView

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DetectionSettings:
    """Which detections count and how their covariance is read (module docstring)."""

    min_pixels: int = 40
    rounds: int = 2
    h_m: float = 0.001
    h_deg: float = 1.0
    floor_m: float = 0.002
    floor_deg: float = 2.0
    rest_m: float = 0.001
    rest_deg: float = 1.0
    held_m: float = 0.01
    held_deg: float = 10.0

    def __post_init__(self) -> None:
        for name in ("min_pixels", "rounds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ImageGeometryError(f"detection setting {name} must be a whole number >= 1, got {value!r}")
        for name in ("h_m", "h_deg", "floor_m", "floor_deg", "rest_m", "rest_deg", "held_m", "held_deg"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ImageGeometryError(f"detection setting {name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True)
class BlockDetection:
    """One brick found: ``T_world_part`` (4, 4), ``covariance`` (6, 6) in GTSAM's ``[omega, v]``
    body order, its ``score`` and ``pixels``."""

    part: str
    T_world_part: Array
    covariance: Array
    score: float
    pixels: int


def stack_heights(model: AssemblyModel) -> tuple[float, ...]:
    """The heights a lone brick's base may rest at without a hand: the table, and the top of a
    stack of up to all the other bricks, in multiples of each brick height the model has."""
    heights = {shape.height for shape in brick_shapes(model).values()}
    return tuple(sorted({round(k * h, 6) for h in heights for k in range(len(model.part_names))}))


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
    found: list[BlockDetection] = []
    claims = _Claims(coarse, fine, search.spacing_m)
    floors = {part: floor_cost(fine, template, weights, search.spacing_m) for part, template in templates.items()}
    T_world_table = T_world_camera @ fine.T_camera_table
    warm: dict[str, list[Array]] = {part: [] for part in templates}
    for _ in range(settings.rounds):
        pending = [part for part in templates if part not in {d.part for d in found}]
        views = claims.views()
        candidates = []
        for part in pending:
            registration = register(*views, templates[part], np.array([colours[part]]), patches, weights, search,
                                    warm[part], floor=floors[part])
            warm[part] = [] if registration.floor else [registration.params]
            if not registration.floor and registration.footprint >= settings.min_pixels:
                candidates.append((registration.score, part, registration))
        before = len(found)
        for _, part, registration in sorted(candidates, key=lambda c: -c[0]):
            template, pose = templates[part], registration.T_table_base
            shape = footprint(fine, template, pose, search.spacing_m)
            view = claims.views()[1]
            cost, _ = footprint_cost(view, template, pose, weights, search.spacing_m)
            own = ~claims.claimed[shape.rows, shape.columns]
            if own.sum() < settings.min_pixels or cost >= floors[part]:
                continue  # its pixels are another brick's: two bricks of one colour on one patch
            curvature = _curvature(view, template, registration.params, weights, settings, search.spacing_m)
            if curvature is None:
                continue
            claims.add(template, pose)
            held = search.rest_height(registration.params[2]) is None
            found.append(_detection(part, template, registration, curvature, T_world_table, settings, held))
        if len(found) == before:
            break
    return found


class _Claims:
    """The pixels the bricks found so far take, at both scales: ``claimed`` (fine scale) and
    their rendered depth. A later brick sees a claimed pixel as hidden (cost 0) where the claimer
    lies in front of it, and as unseen (``kappa``) where it does not (two bricks of one colour on
    one patch)."""

    def __init__(self, coarse: FrameView, fine: FrameView, spacing_m: float) -> None:
        self.base, self.spacing_m = (coarse, fine), spacing_m
        self.depth = [np.full(view.camera.shape, np.inf) for view in self.base]
        self.claimed = np.zeros(fine.camera.shape, dtype=bool)

    def add(self, template: ComponentTemplate, T_table_base: Array) -> None:
        for view, depth in zip(self.base, self.depth):
            shape = footprint(view, template, T_table_base, self.spacing_m)
            np.minimum.at(depth, (shape.rows, shape.columns), shape.depth)
        self.claimed = np.isfinite(self.depth[1])

    def views(self) -> tuple[FrameView, FrameView]:
        """The coarse and fine views with the claims: claimed pixels not valid, claimers as occluders."""
        return tuple(replace(view, valid=view.valid & ~np.isfinite(depth), occluder_depth=depth)  # type: ignore
                     for view, depth in zip(self.base, self.depth))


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

