"""Registering a component template to a frame: the paper's masked sum of squared errors.

The paper's score (Sec. V-B, Eq. "obs-blocks", after Jones et al., WACV 2019) of a state ``s`` in
frame ``I`` is ``max_{x in X(s)} - sum_{(r,c) not in M(I)} ||I(r,c) - T(r,c; x)||^2``. Where no
brick of ``s`` is rendered the template shows the table, the same for every state; so the score
decomposes over the components of ``s`` (each placed independently, their overlap ignored), and
each component contributes the change it makes to the sum over its own footprint ``F(x)``:

    cost(x) = sum_{p in F(x), seen} [e(I_p, T_p(x)) - e(I_p, B_p)] + kappa |{p in F(x) unseen}|
    e(I, T) = min(((D_I - D_T) / sigma)^2, c) + w |f_I| ||f_I / |f_I| - f_T / |f_T| ||^2

with the rendered depth ``D_T`` and the brick's colour feature ``f_T`` (:mod:`.views`), the
table's depth and feature ``B_p``, and "seen" the view's ``valid`` mask (depth read, no skin,
not the basket). The component's score is ``-min_x cost(x)``, in full-resolution pixels (a
coarse pixel counts ``s^2``). Two choices go beyond the paper, both because the score is a
maximum over poses: the depth term is truncated at ``c`` (a hand or a brick not in ``s`` that
stands in front is an outlier, not a huge error), and footprint pixels that are not seen cost
``kappa`` each, since free ones would let a component the frame does not show hide under a hand
or outside the image at no cost and tie the true state.

``X`` is searched coarse to fine (:func:`register`), on the fast renderer (:mod:`.splats`):

1. **Starts** from the frame: the poses that put a visible brick of the template on a colour
   patch of its colour (:mod:`.anchors`), and ``warm`` poses (the previous keyframe's); each is
   scored at ``coarse_scale`` and the ``candidates`` best (apart by half the template's radius
   or 30 degrees) go on.
2. **Refinement** (when asked: the scoring of many components refines only the most promising,
   :mod:`.scenes`): compass search (Kolda, Lewis and Torczon, SIAM Review 2003) on (x, y, yaw)
   at ``coarse_scale``, then at ``fine_scale``, then on all six degrees of freedom (height, roll
   and pitch added: it finds a held pose where one fits better); the steps halve together until
   the linear one is below ``tolerance``.
3. **What X holds.** A component rests on the table (its base at most ``rest_m`` above it;
   the base's height never goes below 0, though a tilt may dip a corner; a single brick may
   also rest on a stack, ``rest_heights_m``) or is held: anywhere else, its footprint must touch a hand (``hand_contact`` pixels next to skin at the
   scale searched), since nothing else holds it up. Without this, any component could float at the height of
   what the frame shows and leave out the bricks under it, which the top view barely sees.
4. **The floor.** Out of view is a pose too: every pixel unseen, ``cost = kappa A`` for the
   template's area ``A``. A component whose every start costs more (it fits nowhere) scores that.

The score reported is always the cost of one pose at ``fine_scale``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from factorasm.factors.image.anchors import Patch, suggested_poses
from factorasm.factors.image.bricks import ImageGeometryError
from factorasm.factors.image.splats import Splatted, splat
from factorasm.factors.image.templates import ComponentTemplate
from factorasm.factors.image.views import FrameView

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ResidualWeights:
    """``sigma`` (``depth_scale_m``), ``c`` (``depth_clip``), ``w`` (``colour_weight``) and
    ``kappa`` (``unseen_cost``) of the module docstring's pixel error."""

    depth_scale_m: float = 0.004
    depth_clip: float = 9.0
    colour_weight: float = 4.0
    unseen_cost: float = 1.0

    def __post_init__(self) -> None:
        for name in ("depth_scale_m", "depth_clip", "colour_weight", "unseen_cost"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0) or (name == "depth_scale_m" and value == 0):
                raise ImageGeometryError(f"residual weight {name} must be finite and >= 0 (depth_scale_m > 0), "
                                         f"got {value!r}")


@dataclass(frozen=True)
class SearchSettings:
    """The search of the module docstring: the two scales, the surface ``spacing_m`` at scale 1
    (``s`` times it at scale ``s``), ``candidates`` refined, the first steps (metres, degrees),
    the linear step's ``tolerance`` (metres) that ends a refinement, the evaluation budget of
    each stage, ``held`` (whether the 6-DoF stage runs), and what a held pose needs: a base
    more than ``rest_m`` from every height it may rest at (``rest_heights_m`` above the table:
    the table itself for components; the per-block detector adds the tops of stacks) must have
    ``hand_contact`` footprint pixels near a hand (:class:`~.views.FrameView`'s ``near_hand``)."""

    coarse_scale: int = 2
    fine_scale: int = 1
    spacing_m: float = 0.0015
    candidates: int = 2
    step_m: float = 0.004
    step_deg: float = 8.0
    tolerance: float = 0.0005
    coarse_evaluations: int = 80
    fine_evaluations: int = 60
    held_evaluations: int = 40
    held: bool = True
    rest_m: float = 0.008
    hand_contact: int = 3
    rest_heights_m: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        for name in ("coarse_scale", "fine_scale", "candidates", "coarse_evaluations", "fine_evaluations",
                     "held_evaluations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if "evaluations" in name else 1):
                raise ImageGeometryError(f"search setting {name} must be a whole number >= "
                                         f"{0 if 'evaluations' in name else 1}, got {value!r}")
        if self.coarse_scale % self.fine_scale:
            raise ImageGeometryError(f"the fine scale {self.fine_scale} must divide the coarse scale {self.coarse_scale}")
        heights = self.rest_heights_m
        if not isinstance(heights, tuple) or not heights or not all(
                isinstance(h, (int, float)) and not isinstance(h, bool) and np.isfinite(h) and h >= 0 for h in heights):
            raise ImageGeometryError(f"search setting rest_heights_m must be a non-empty tuple of finite heights >= 0 "
                                     f"(metres), got {heights!r}")
        for name in ("spacing_m", "step_m", "step_deg", "tolerance", "rest_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ImageGeometryError(f"search setting {name} must be finite and > 0, got {value!r}")


    def rest_height(self, z: float) -> float | None:
        """The height of ``rest_heights_m`` a base at ``z`` rests at (within ``rest_m``); None: held."""
        nearest = min(self.rest_heights_m, key=lambda h: abs(z - h))
        return nearest if abs(z - nearest) <= self.rest_m else None


@dataclass(frozen=True)
class Registration:
    """The best pose found: ``T_table_base`` (4, 4), ``params`` (6,) = (x, y, z, yaw, roll,
    pitch) in metres and radians, ``score`` (= -cost at the fine scale, full-resolution
    pixels), ``evaluations`` (renderings), ``footprint`` (its pixel count at the fine scale),
    ``refined`` (whether step 2 ran) and ``floor`` (whether the out-of-view pose won)."""

    T_table_base: Array
    params: Array
    score: float
    evaluations: int
    footprint: int
    refined: bool
    floor: bool


def base_pose(params: Array) -> Array:
    """(4, 4) ``T_table_base = Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)`` of (x, y, z, yaw, roll, pitch)."""
    x, y, z, yaw, roll, pitch = params
    cz, sz, cy, sy, cx, sx = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]) \
        @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    pose[:3, 3] = x, y, z
    return pose


def pose_params(T_table_base: Array) -> Array:
    """The (6,) parameters of :func:`base_pose` of a pose (inverse of it; pitch within +-90 deg)."""
    rotation = T_table_base[:3, :3]
    pitch = np.arcsin(np.clip(-rotation[2, 0], -1.0, 1.0))
    roll = np.arctan2(rotation[2, 1], rotation[2, 2])
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    return np.array([*T_table_base[:3, 3], yaw, roll, pitch])


def _unit(features: Array) -> Array:
    """Features scaled to unit length (zero stays zero)."""
    length = np.linalg.norm(features, axis=-1, keepdims=True)
    return np.where(length > 1e-12, features / np.maximum(length, 1e-12), 0.0)


def _errors_against(view: FrameView, rows: NDArray[np.intp], columns: NDArray[np.intp], depth: Array,
                    feature: Array, weights: ResidualWeights) -> Array:
    """(N,) ``e(I_p, T)`` for a template of ``depth`` (N,) and ``feature`` (N, 2) or (2,). The
    colour term compares hue directions, weighted by how saturated the pixel is:
    ``|f_I| ||f_I / |f_I| - f_T / |f_T| ||^2``, so a brick in shade or in a highlight (less
    saturated, same hue) matches its colour, and a grey pixel says little either way."""
    colour = view.feature[rows, columns]
    strength = np.linalg.norm(colour, axis=-1)
    depth_term = np.minimum(((view.depth[rows, columns] - depth) / weights.depth_scale_m) ** 2, weights.depth_clip)
    return depth_term + weights.colour_weight * strength * ((_unit(colour) - _unit(feature)) ** 2).sum(axis=-1)


def table_errors(view: FrameView, rows: NDArray[np.intp], columns: NDArray[np.intp],
                 weights: ResidualWeights) -> Array:
    """(N,) ``e(I_p, B_p)``: the error of the table's depth and colour at the pixels."""
    return _errors_against(view, rows, columns, view.table_depth[rows, columns], view.table_feature, weights)


def pixel_errors(view: FrameView, rows: NDArray[np.intp], columns: NDArray[np.intp], depth: Array, feature: Array,
                 weights: ResidualWeights) -> Array:
    """(N,) ``e(I_p, T_p) - e(I_p, B_p)`` at seen pixels, ``kappa`` at unseen ones, for template
    ``depth`` (N,) and ``feature`` (N, 2) at pixels (``rows``, ``columns``) of the view. Where
    the view knows an occluder (its ``occluder_depth``) more than ``OCCLUSION_MARGIN_M`` in
    front of the template, the pixel is explained by it and costs 0."""
    template = _errors_against(view, rows, columns, depth, feature, weights)
    errors = np.where(view.valid[rows, columns], template - table_errors(view, rows, columns, weights),
                      weights.unseen_cost)
    if view.occluder_depth is not None:
        errors[view.occluder_depth[rows, columns] < depth - OCCLUSION_MARGIN_M] = 0.0
    return errors


OCCLUSION_MARGIN_M = 0.005
"""How far in front of a template surface a known occluder must be to hide it (a quarter of a
DUPLO brick's height: a brick beside another, at the same depth, does not hide it)."""


def ideal_score(view: FrameView, template: ComponentTemplate, T_table_base: Array, weights: ResidualWeights,
                spacing_m: float = SearchSettings.spacing_m) -> float:
    """The score the template would have at ``T_table_base`` if every seen pixel of its footprint
    matched it exactly: ``sum e(I_p, B_p) - kappa (unseen pixels)``, full-resolution pixels."""
    shape = footprint(view, template, T_table_base, spacing_m)
    seen = view.valid[shape.rows, shape.columns]
    gain = table_errors(view, shape.rows[seen], shape.columns[seen], weights).sum()
    return float(view.camera.scale ** 2 * (gain - weights.unseen_cost * ((~seen).sum() + shape.outside)))


def footprint(view: FrameView, template: ComponentTemplate, T_table_base: Array, spacing_m: float) -> Splatted:
    """The template rendered at ``T_table_base`` by the fast renderer (:func:`~.splats.splat`),
    its surface sampled at ``spacing_m`` times the view's scale."""
    return splat(view.camera, template.surface(spacing_m * view.camera.scale), view.T_camera_table @ T_table_base)


def footprint_cost(view: FrameView, template: ComponentTemplate, T_table_base: Array, weights: ResidualWeights,
                   spacing_m: float = SearchSettings.spacing_m, held_contact: int | None = None) -> tuple[float, int]:
    """``cost(x)`` of the module docstring in full-resolution pixels, and the footprint's size;
    with ``held_contact``, a pose whose footprint has fewer pixels near a hand is not in ``X``
    (cost ``inf``)."""
    shape = footprint(view, template, T_table_base, spacing_m)
    if held_contact is not None and view.near_hand[shape.rows, shape.columns].sum() < held_contact:
        return np.inf, len(shape.rows)
    errors = pixel_errors(view, shape.rows, shape.columns, shape.depth, template.features[shape.part], weights)
    return float(view.camera.scale ** 2 * (errors.sum() + weights.unseen_cost * shape.outside)), len(shape.rows)


def floor_cost(view: FrameView, template: ComponentTemplate, weights: ResidualWeights,
               spacing_m: float = SearchSettings.spacing_m) -> float:
    """``kappa A``: the cost of the out-of-view pose, ``A`` the template's pixel area resting on
    the table under the camera (full-resolution pixels)."""
    shape = footprint(view, template, np.eye(4), spacing_m)
    return float(weights.unseen_cost * view.camera.scale ** 2 * (len(shape.rows) + shape.outside))


@dataclass
class _Search:
    """One view's evaluations of one template: a cache of costs by parameters, and the count."""

    view: FrameView
    template: ComponentTemplate
    weights: ResidualWeights
    settings: SearchSettings
    evaluations: int = 0
    seen: dict[tuple[float, ...], tuple[float, int]] = field(default_factory=dict)

    def cost(self, params: Array) -> tuple[float, int]:
        """The cost of a pose: held ones (resting nowhere) must touch a hand."""
        key = tuple(np.round(params, 7))
        if key not in self.seen:
            self.evaluations += 1
            contact = self.settings.hand_contact if self.settings.rest_height(params[2]) is None else None
            self.seen[key] = footprint_cost(self.view, self.template, base_pose(params), self.weights,
                                            self.settings.spacing_m, contact)
        return self.seen[key]


def _compass(search: _Search, start: Array, free: Sequence[int], steps: Array, tolerance: float,
             budget: int) -> tuple[Array, float]:
    """Compass search over the ``free`` parameters from ``start``: try +-step on each, move to the
    first improvement, halve every step when none improves, stop when the linear step is below
    ``tolerance`` or after ``budget`` evaluations. The base's height stays >= 0."""
    best, (cost, _) = np.array(start, dtype=np.float64), search.cost(start)
    steps = np.array(steps, dtype=np.float64)
    limit = search.evaluations + budget
    while steps[0] >= tolerance and search.evaluations < limit:
        improved = False
        for axis in free:
            for sign in (1.0, -1.0):
                trial = best.copy()
                trial[axis] += sign * steps[axis]
                trial[2] = max(trial[2], 0.0)
                trial_cost, _ = search.cost(trial)
                if trial_cost < cost - 1e-9:
                    best, cost, improved = trial, trial_cost, True
                    break
            if search.evaluations >= limit:
                break
        if not improved:
            steps /= 2
    return best, cost


def _distinct(starts: Array, costs: Array, radius: float, count: int) -> list[Array]:
    """The ``count`` cheapest ``starts``, none within ``radius / 2`` and 30 degrees of a cheaper one."""
    chosen: list[Array] = []
    for index in np.argsort(costs, kind="stable"):
        start = starts[index]
        if all(np.linalg.norm(start[:2] - other[:2]) > radius / 2 or
               abs((start[3] - other[3] + np.pi) % (2 * np.pi) - np.pi) > np.radians(30) for other in chosen):
            chosen.append(start)
        if len(chosen) == count:
            break
    return chosen


def register(coarse_view: FrameView, fine_view: FrameView, template: ComponentTemplate,
             part_colours: NDArray[np.intp], patches: Sequence[Patch], weights: ResidualWeights = ResidualWeights(),
             settings: SearchSettings = SearchSettings(), warm: Sequence[Array] = (),
             refine: bool = True, floor: float | None = None) -> Registration:
    """The best registration of ``template`` (module docstring) in one frame seen at two scales,
    from the poses the ``patches`` suggest (``part_colours`` (K,) each part's palette index) and
    the ``warm`` (6,) parameter vectors; ``refine`` runs step 2; ``floor`` is :func:`floor_cost`
    where the caller has it."""
    starts = np.concatenate([suggested_poses(template, part_colours, list(patches), settings.rest_height),
                             np.asarray(warm, dtype=np.float64).reshape(-1, 6)])
    floor = floor_cost(fine_view, template, weights, settings.spacing_m) if floor is None else floor
    coarse = _Search(coarse_view, template, weights, settings)
    fine = _Search(fine_view, template, weights, settings)
    best, best_cost = np.zeros(6), np.inf
    if len(starts):
        costs = np.array([coarse.cost(start)[0] for start in starts])
        chosen = _distinct(starts, costs, template.radius, settings.candidates if refine else 1)
        steps = np.array([settings.step_m] * 3 + [np.radians(settings.step_deg)] * 3)
        for start in chosen:
            params = start
            if refine:
                params, _ = _compass(coarse, start, (0, 1, 3), steps, settings.tolerance * coarse_view.camera.scale,
                                     settings.coarse_evaluations)
                params, _ = _compass(fine, params, (0, 1, 3), steps / 2, settings.tolerance, settings.fine_evaluations)
            cost, _ = fine.cost(params)
            if cost < best_cost:
                best, best_cost = params, cost
        if refine and settings.held:
            best, best_cost = _compass(fine, best, (0, 1, 2, 3, 4, 5), steps / 4, settings.tolerance,
                                       settings.held_evaluations)
    evaluations = coarse.evaluations + fine.evaluations
    if best_cost >= floor:
        return Registration(base_pose(best), best, -floor, evaluations, 0, refine, True)
    return Registration(base_pose(best), best, -best_cost, evaluations, fine.cost(best)[1], refine, False)
