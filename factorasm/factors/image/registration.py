"""Registering a component template to a frame: the paper's masked sum of squared errors.

The paper's score (Sec. V-B, Eq. "obs-blocks", after Jones et al., WACV 2019) of a state ``s`` in
frame ``I`` is ``max_{x in X(s)} - sum_{(r,c) not in M(I)} ||I(r,c) - T(r,c; x)||^2``. Where no
brick of ``s`` is rendered the template shows the table, the same for every state; so the score
decomposes over the components of ``s`` (each placed independently, their overlap ignored), and
each component contributes the change it makes to the sum over its own footprint ``F(x)``:

    cost(x) = sum_{p in F(x), seen} [e(I_p, T_p(x)) - e(I_p, B_p)] + kappa |{p in F(x) unseen}|
    e(I, T) = min(((D_I - D_T) / sigma)^2, c) + w ||f_I - f_T||^2

with the rendered depth ``D_T`` and the brick's colour feature ``f_T`` (:mod:`.views`), the
table's depth and feature ``B_p``, and "seen" the view's ``valid`` mask (depth read, no skin,
not the basket). The component's score is ``-min_x cost(x)``, in full-resolution pixels (a
coarse pixel counts ``s^2``). Two choices go beyond the paper, both because the score is a
maximum over poses: the depth term is truncated at ``c`` (a hand or a brick not in ``s`` that
stands in front is an outlier, not a huge error), and footprint pixels that are not seen cost
``kappa`` each, since free ones would let a component the frame does not show hide under a hand
or outside the image at no cost and tie the true state.

``X`` is searched coarse to fine (:func:`register`):

1. **Grid**, at ``grid_scale``: the template's top-surface samples (:mod:`.templates`) on the
   table at every lattice point within ``radius`` of the frame's foreground and every yaw step,
   each sample scored at the pixel it projects to (a sparse stand-in for the footprint).
2. **Refinement** of the ``candidates`` best grid poses (suppressing neighbours), of
   ``warm`` poses (the previous keyframe's), at ``refine_scale`` with the rendered footprint
   (:func:`footprint`): compass search (Kolda, Lewis and Torczon, SIAM Review 2003) on
   (x, y, yaw) on the table, then on all six degrees of freedom for a component held above it
   (height, roll and pitch added), steps halved until below ``tolerance``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from factorasm.factors.image.bricks import ImageGeometryError
from factorasm.factors.image.raycast import cast_rays
from factorasm.factors.image.table import back_project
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
    """The search of the module docstring: scales, the grid's ``grid_step_m`` and
    ``grid_yaw_deg``, ``candidates`` refined, the first refinement steps (metres, degrees) and
    the linear step's ``tolerance`` (metres) that ends it, ``max_evaluations`` per
    refinement, and ``held`` (whether the 6-DoF refinement runs)."""

    grid_scale: int = 4
    refine_scale: int = 1
    grid_step_m: float = 0.006
    grid_yaw_deg: float = 15.0
    candidates: int = 3
    step_m: float = 0.004
    step_deg: float = 8.0
    tolerance: float = 0.0005
    max_evaluations: int = 150
    held: bool = True


@dataclass(frozen=True)
class Registration:
    """The best pose found: ``T_table_base`` (4, 4), ``params`` (6,) = (x, y, z, yaw, roll,
    pitch) in metres and radians, ``score`` (= -cost, full-resolution pixels), ``evaluations``
    (footprint renderings), and ``footprint`` its pixel count at the refinement scale."""

    T_table_base: Array
    params: Array
    score: float
    evaluations: int
    footprint: int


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


def pixel_errors(view: FrameView, rows: NDArray[np.intp], columns: NDArray[np.intp], depth: Array, feature: Array,
                 weights: ResidualWeights) -> Array:
    """(N,) ``e(I_p, T_p) - e(I_p, B_p)`` at seen pixels, ``kappa`` at unseen ones, for template
    ``depth`` (N,) and ``feature`` (N, 2) at pixels (``rows``, ``columns``) of the view."""
    observed = view.depth[rows, columns]
    colour = view.feature[rows, columns]
    scale = weights.depth_scale_m
    template = np.minimum(((observed - depth) / scale) ** 2, weights.depth_clip) + \
        weights.colour_weight * ((colour - feature) ** 2).sum(axis=-1)
    table = np.minimum(((observed - view.table_depth[rows, columns]) / scale) ** 2, weights.depth_clip) + \
        weights.colour_weight * ((colour - view.table_feature) ** 2).sum(axis=-1)
    return np.where(view.valid[rows, columns], template - table, weights.unseen_cost)


@dataclass(frozen=True)
class Footprint:
    """A rendered template's pixels at a view's scale: ``rows``, ``columns`` (N,), ``depth``
    (N,) camera z, ``part`` (N,) index into the template's parts, and ``outside`` the count of
    its pixels beyond the image (estimated from its projected box)."""

    rows: NDArray[np.intp]
    columns: NDArray[np.intp]
    depth: Array
    part: NDArray[np.intp]
    outside: int


def footprint(view: FrameView, template: ComponentTemplate, T_table_base: Array) -> Footprint:
    """The template rendered at ``T_table_base`` (the fast registration renderer): the exact ray
    caster (:mod:`.raycast`), each brick cast only on the pixels inside the box its own corners
    project to, the nearest hit kept per pixel."""
    bricks = template.placed(view.T_camera_table @ T_table_base)
    rows_n, columns_n = view.camera.shape
    boxes = []
    for shape, pose in bricks:
        corners = (pose[:3, :3] @ shape.corners().T).T + pose[:3, 3]
        if (corners[:, 2] <= 1e-3).any():
            raise ImageGeometryError("a template pose puts a brick behind the camera")
        pixels = view.camera.pixels(corners)
        boxes.append((np.floor(pixels.min(axis=0)).astype(int) - 1, np.ceil(pixels.max(axis=0)).astype(int) + 2))
    low, high = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
    c0, r0 = np.maximum(low, 0)
    c1, r1 = min(high[0], columns_n), min(high[1], rows_n)
    box_area = int(np.prod(high - low))
    if c0 >= c1 or r0 >= r1:
        return Footprint(np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0), np.zeros(0, np.intp), box_area)
    distance = np.full((r1 - r0, c1 - c0), np.inf)
    part = np.full((r1 - r0, c1 - c0), -1, dtype=np.intp)
    rays = view.camera.rays()
    for index, (brick, (lo, hi)) in enumerate(zip(bricks, boxes)):
        bc0, br0 = np.maximum(lo, (c0, r0))
        bc1, br1 = np.minimum(hi, (c1, r1))
        if bc0 >= bc1 or br0 >= br1:
            continue
        hits = cast_rays(np.zeros(3), rays[br0:br1, bc0:bc1].reshape(-1, 3), [brick])
        window = (slice(br0 - r0, br1 - r0), slice(bc0 - c0, bc1 - c0))
        nearer = hits.distance.reshape(br1 - br0, bc1 - bc0) < distance[window]
        distance[window] = np.where(nearer, hits.distance.reshape(nearer.shape), distance[window])
        part[window] = np.where(nearer, index, part[window])
    rows, columns = np.nonzero(part >= 0)
    inside_area = (r1 - r0) * (c1 - c0)
    outside = int(round(len(rows) * (box_area - inside_area) / inside_area)) if box_area > inside_area else 0
    rows, columns = rows + r0, columns + c0
    return Footprint(rows.astype(np.intp), columns.astype(np.intp),
                     distance[rows - r0, columns - c0] * rays[rows, columns, 2], part[rows - r0, columns - c0], outside)


def footprint_cost(view: FrameView, template: ComponentTemplate, T_table_base: Array,
                   weights: ResidualWeights) -> tuple[float, int]:
    """``cost(x)`` of the module docstring in full-resolution pixels, and the footprint's size."""
    shape = footprint(view, template, T_table_base)
    errors = pixel_errors(view, shape.rows, shape.columns, shape.depth, template.features[shape.part], weights)
    area = view.camera.scale ** 2
    return float(area * (errors.sum() + weights.unseen_cost * shape.outside)), len(shape.rows)


@dataclass
class _Search:
    """One refinement's bookkeeping: the best parameters, cost and evaluation count."""

    view: FrameView
    template: ComponentTemplate
    weights: ResidualWeights
    evaluations: int = 0
    seen: dict[tuple[float, ...], tuple[float, int]] = field(default_factory=dict)

    def cost(self, params: Array) -> tuple[float, int]:
        key = tuple(np.round(params, 7))
        if key not in self.seen:
            self.evaluations += 1
            self.seen[key] = footprint_cost(self.view, self.template, base_pose(params), self.weights)
        return self.seen[key]


def _compass(search: _Search, start: Array, free: Sequence[int], steps: Array, settings: SearchSettings,
             budget: int) -> tuple[Array, float]:
    """Compass search over the ``free`` parameters from ``start``: try +-step on each, move to the
    first improvement, halve every step when none improves, stop below the tolerance or at
    ``budget`` evaluations. Height stays >= 0 (nothing sinks into the table)."""
    best, (cost, _) = np.array(start, dtype=np.float64), search.cost(start)
    steps = np.array(steps, dtype=np.float64)
    limit = search.evaluations + budget
    while steps[0] >= settings.tolerance and search.evaluations < limit:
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


def grid_candidates(view: FrameView, template: ComponentTemplate, weights: ResidualWeights,
                    settings: SearchSettings) -> Array:
    """(C, 6) the best grid poses on the table (module docstring, step 1), best first, at most
    ``settings.candidates``, none within half the template's radius and 30 degrees of a better
    one; (0, 6) where the view has no foreground."""
    points = back_project(view.camera, view.depth)[view.foreground]
    if len(points) == 0:
        return np.zeros((0, 6))
    table_points = (points - view.T_camera_table[:3, 3]) @ view.T_camera_table[:3, :3]
    low, high = table_points[:, :2].min(axis=0), table_points[:, :2].max(axis=0)
    xs = np.arange(low[0], high[0] + settings.grid_step_m, settings.grid_step_m)
    ys = np.arange(low[1], high[1] + settings.grid_step_m, settings.grid_step_m)
    lattice = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    near = cKDTree(table_points[:, :2]).query(lattice, distance_upper_bound=template.radius / 2)[0]
    lattice = lattice[np.isfinite(near)]
    if len(lattice) == 0:
        return np.zeros((0, 6))
    yaws = np.radians(np.arange(0.0, 360.0, settings.grid_yaw_deg))
    c, s = np.cos(yaws), np.sin(yaws)
    samples = template.samples
    rotated = np.stack([c[:, None] * samples[:, 0] - s[:, None] * samples[:, 1],
                        s[:, None] * samples[:, 0] + c[:, None] * samples[:, 1]], axis=-1)  # (Y, M, 2)
    table_xy = lattice[:, None, None, :] + rotated[None]  # (P, Y, M, 2)
    heights = np.broadcast_to(samples[:, 2], table_xy.shape[:-1])
    table_xyz = np.concatenate([table_xy, heights[..., None]], axis=-1)
    camera_xyz = table_xyz @ view.T_camera_table[:3, :3].T + view.T_camera_table[:3, 3]
    pixels = np.round(view.camera.pixels(camera_xyz)).astype(np.intp)
    rows_n, columns_n = view.camera.shape
    inside = (pixels[..., 0] >= 0) & (pixels[..., 0] < columns_n) & (pixels[..., 1] >= 0) & (pixels[..., 1] < rows_n)
    rows, columns = np.clip(pixels[..., 1], 0, rows_n - 1), np.clip(pixels[..., 0], 0, columns_n - 1)
    features = template.features[template.sample_part]
    errors = pixel_errors(view, rows.ravel(), columns.ravel(), camera_xyz[..., 2].ravel(),
                          np.broadcast_to(features, (*rows.shape, 2)).reshape(-1, 2), weights).reshape(rows.shape)
    costs = np.where(inside, errors, weights.unseen_cost).sum(axis=-1)  # (P, Y)
    order = np.argsort(costs, axis=None)
    chosen: list[tuple[int, int]] = []
    for flat in order:
        p, y = divmod(int(flat), len(yaws))
        apart = all(np.linalg.norm(lattice[p] - lattice[q]) > template.radius / 2 or
                    abs((yaws[y] - yaws[z] + np.pi) % (2 * np.pi) - np.pi) > np.radians(30) for q, z in chosen)
        if apart:
            chosen.append((p, y))
        if len(chosen) == settings.candidates:
            break
    return np.array([[*lattice[p], 0.0, yaws[y], 0.0, 0.0] for p, y in chosen])


def register(grid_view: FrameView, refine_view: FrameView, template: ComponentTemplate,
             weights: ResidualWeights = ResidualWeights(), settings: SearchSettings = SearchSettings(),
             warm: Sequence[Array] = ()) -> Registration | None:
    """The best registration of ``template`` (module docstring): grid on ``grid_view``,
    refinement on ``refine_view`` (the same frame at two scales), from the grid's candidates and
    the ``warm`` (6,) parameter vectors. None where there is nothing to start from (no foreground
    and no warm start)."""
    starts = [*grid_candidates(grid_view, template, weights, settings), *map(np.asarray, warm)]
    if not starts:
        return None
    search = _Search(refine_view, template, weights)
    steps = np.array([settings.step_m, settings.step_m, settings.step_m, *np.radians([settings.step_deg] * 3)])
    best, best_cost = np.zeros(6), np.inf
    for start in starts:
        params, cost = _compass(search, start, (0, 1, 3), steps, settings, settings.max_evaluations)
        if cost < best_cost:
            best, best_cost = params, cost
    if settings.held:
        best, best_cost = _compass(search, best, (0, 1, 2, 3, 4, 5), steps / 2, settings, settings.max_evaluations)
    _, size = search.cost(best)
    return Registration(base_pose(best), best, -best_cost, search.evaluations, size)
