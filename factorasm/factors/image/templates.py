"""A connected component of a hypothesised assembly as a rigid template to register.

A state's component (two or more parts joined) is rigid: :meth:`AssemblyState.component_poses`
gives every part's pose in its first part's frame. The template re-expresses them in a **base
frame**: origin under the middle of the component's plan at the height of its lowest floor, axes
those of the first part. Resting on the table, the base frame lies on the table plane, so the
component's pose there is 3-DoF (x, y, yaw); in a hand, 6-DoF.

Components recur across states (the same two bricks joined the same way are one component in
every state that holds them): :attr:`ComponentTemplate.key` (:func:`component_key`) names a
component by its parts and their relative poses, and equal keys are registered once per frame.

``samples`` are points on the component's top surface, seen straight down on a square lattice of
``spacing`` (the exact ray caster, once per template): where each brick shows from above, which
the search matches to the colour patches of a frame (:mod:`.anchors`). :meth:`ComponentTemplate.surface`
is the whole surface sampled for the fast renderer (:mod:`.splats`), once per scale.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.factors.image.bricks import BrickShape, ImageGeometryError
from factorasm.factors.image.raycast import cast_rays
from factorasm.factors.image.splats import SurfaceSamples, surface_samples

Array = NDArray[np.float64]
ComponentKey = tuple[tuple[str, ...], tuple]


@dataclass(frozen=True)
class ComponentTemplate:
    """A rigid component (module docstring): ``parts`` (K,), their ``shapes`` and colour
    ``features`` (K, 2), ``T_base_part`` (K, 4, 4), the plan's ``radius`` (metres, from the base
    frame's z axis), ``samples`` (M, 3) base-frame top-surface points and ``sample_part`` (M,)
    indices into ``parts``."""

    key: ComponentKey
    parts: tuple[str, ...]
    shapes: tuple[BrickShape, ...]
    features: Array
    T_base_part: Array
    radius: float
    samples: Array
    sample_part: NDArray[np.intp]
    _surfaces: dict[float, SurfaceSamples] = field(default_factory=dict, compare=False, repr=False)

    def surface(self, spacing: float) -> SurfaceSamples:
        """The surface samples at ``spacing`` metres (:func:`~.splats.surface_samples`, cached)."""
        if spacing not in self._surfaces:
            self._surfaces[spacing] = surface_samples(self.shapes, self.T_base_part, spacing)
        return self._surfaces[spacing]

    @property
    def visible_parts(self) -> NDArray[np.intp]:
        """Indices of the parts that show from straight above."""
        return np.unique(self.sample_part)

    def placed(self, T_camera_base: Array) -> list[tuple[BrickShape, Array]]:
        """The bricks at ``T_camera_base`` (4, 4), as :func:`~.raycast.cast_rays` takes them."""
        return [(shape, T_camera_base @ pose) for shape, pose in zip(self.shapes, self.T_base_part)]


def component_key(state: AssemblyState, component: tuple[str, ...], shapes: Mapping[str, BrickShape]) -> ComponentKey:
    """The component as the image sees it: its parts and each one's pose in the first part's
    frame, up to each brick's own turns (a 2x4's half turn, a 2x2's quarter turns: the same
    brick either way), rounded to 0.1 mm and 0.1 degree; the first part's turns are taken out
    by keeping the least of its turned frames' keys. Equal for the same rigid component in any
    state, whichever studs its labels name; bricks of one shape but another colour differ."""
    model = state.model
    poses = state.component_poses(component[0])

    def turn(shape: BrickShape) -> float:
        return 90.0 if np.isclose(shape.half_x, shape.half_y) else 180.0

    root_turn = turn(shapes[model.type_of(component[0]).name])
    best: tuple | None = None
    for k in range(int(round(360.0 / root_turn))):
        angle = np.radians(k * root_turn)
        undo = np.eye(4)
        undo[:2, :2] = [[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]]  # Rz(-angle)
        entries = []
        for part in component:
            relative = undo @ poses[part]
            own = turn(shapes[model.type_of(part).name])
            yaw = np.degrees(np.arctan2(relative[1, 0], relative[0, 0]))
            entries.append((part, *(int(round(v * 1e4)) for v in relative[:3, 3]),
                            int(round(yaw * 10)) % int(round(own * 10))))
        key = tuple(sorted(entries))
        best = key if best is None or key < best else best
    return tuple(sorted(component)), best


def component_template(state: AssemblyState, component: tuple[str, ...], shapes: Mapping[str, BrickShape],
                       features: Mapping[str, Array], spacing: float = 0.004) -> ComponentTemplate:
    """The :class:`ComponentTemplate` of ``component`` of ``state``; ``shapes`` and ``features``
    (2,) by part type name and by part. A part without a shape or a colour, or a component not
    upright (a joint that tilts a brick), is an :class:`ImageGeometryError` naming it."""
    model = state.model
    for part in component:
        if model.type_of(part).name not in shapes:
            raise ImageGeometryError(f"part {part!r} (type {model.type_of(part).name!r}) has no brick shape")
        if part not in features:
            raise ImageGeometryError(f"part {part!r} has no colour in the model file's part_colors")
    poses = state.component_poses(component[0])
    parts = tuple(component)
    placed = np.array([poses[p] for p in parts])
    if np.abs(placed[:, 2, 2] - 1).max() > 1e-9:
        raise ImageGeometryError(f"component {parts}: a part is not upright in its first part's frame; the image "
                                 f"factor's bricks stack with vertical axes")
    brick_shapes = tuple(shapes[model.type_of(p).name] for p in parts)
    corners = np.concatenate([(pose[:3, :3] @ s.corners().T).T + pose[:3, 3] for s, pose in zip(brick_shapes, placed)])
    centre = (corners[:, :2].min(axis=0) + corners[:, :2].max(axis=0)) / 2
    base = np.eye(4)
    base[:2, 3], base[2, 3] = centre, placed[:, 2, 3].min()
    T_base_part = np.linalg.inv(base) @ placed
    plan = corners[:, :2] - centre
    radius = float(np.linalg.norm(plan, axis=1).max())
    samples, sample_part = _top_samples(brick_shapes, T_base_part, radius, spacing)
    return ComponentTemplate(component_key(state, component, shapes), parts, brick_shapes,
                             np.array([features[p] for p in parts], dtype=np.float64), T_base_part, radius, samples,
                             sample_part)


def _top_samples(shapes: tuple[BrickShape, ...], T_base_part: Array, radius: float,
                 spacing: float) -> tuple[Array, NDArray[np.intp]]:
    """Top-surface points (M, 3) of the placed bricks on a lattice of ``spacing`` seen from above,
    and the brick each lies on (M,)."""
    steps = np.arange(-radius, radius + spacing / 2, spacing)
    x, y = (grid.ravel() for grid in np.meshgrid(steps, steps))
    above = 1.0 + max(float(pose[2, 3]) + shape.height + shape.stud_height for shape, pose in zip(shapes, T_base_part))
    origins = np.stack([x, y, np.full_like(x, above)], axis=1)
    hits = cast_rays(origins, np.tile([0.0, 0.0, -1.0], (len(x), 1)), list(zip(shapes, T_base_part)))
    seen = hits.brick >= 0
    points = origins[seen] - hits.distance[seen, None] * np.array([0.0, 0.0, 1.0])
    return points, hits.brick[seen]


def state_key(state: AssemblyState, shapes: Mapping[str, BrickShape]) -> frozenset[ComponentKey]:
    """A state as the image sees it: the :func:`component_key` of each component of two or more
    parts (loose bricks are not rendered)."""
    return frozenset(component_key(state, c, shapes) for c in state.components if len(c) > 1)
