"""Where a frame shows brick tops: colour patches, and the template poses they suggest.

The search's starting points (:mod:`.registration`) come from the frame, not from a grid: the
foreground pixels (:class:`~.views.FrameView`) whose colour feature lies within ``radius`` of a
brick colour's (the nearest one) are back-projected into the table frame and split into
**patches**: first by height (sorted heights cut where two neighbours lie more than
``height_gap`` apart), then by place (points closer than ``link`` joined, connected components
of that graph). A patch is what one colour shows at one height: a brick's top, or the tops of
two same-coloured bricks side by side. It gives a centre, a height and a principal axis (the
major eigenvector of its points' plan covariance).

A template brick ``j`` of that colour whose top shows from above (:class:`~.templates.ComponentTemplate`'s
samples) suggests a pose per patch (:func:`suggested_poses`): the base frame turned so that the
plan axis of the brick's visible samples lies along the patch's (both ways where both are
elongated, else four ways: a square's axes are unordered), moved so that their centroid lies on
the patch's centre, and raised so that the brick's top meets the patch's height (a base within
``rest`` of the table is put on it; one further below is dropped).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from factorasm.factors.image.table import back_project
from factorasm.factors.image.templates import ComponentTemplate
from factorasm.factors.image.views import FrameView

Array = NDArray[np.float64]
ELONGATED = 2.0
"""Points whose major plan variance exceeds the minor this many times have an axis; a 2x4
brick's top (variance ratio 4) has, a 2x2's (1) has not."""


@dataclass(frozen=True)
class Patch:
    """One colour at one height (module docstring): ``colour`` (index into the palette),
    ``centre`` (2,) and ``height`` in the table frame (metres), ``axis_angle`` (radians) and
    ``size`` (points), and whether it is ``elongated`` (:data:`ELONGATED`)."""

    colour: int
    centre: Array
    height: float
    axis_angle: float
    size: int
    elongated: bool


def colour_classes(features: Array, palette: Array, radius: float = 0.6) -> NDArray[np.intp]:
    """(N,) the index of the nearest ``palette`` (C, 2) feature of each of ``features`` (N, 2),
    -1 where none lies within ``radius``."""
    distance = ((features[:, None, :] - palette[None]) ** 2).sum(axis=-1)
    nearest = np.argmin(distance, axis=1)
    return np.where(distance[np.arange(len(features)), nearest] < radius ** 2, nearest, -1)


def _principal_axis(xy: Array) -> tuple[float, bool]:
    """The angle of the major axis of (N, 2) points' covariance, and whether they are
    elongated (major variance over twice the minor); (0, False) for fewer than 3 points."""
    if len(xy) < 3:
        return 0.0, False
    values, vectors = np.linalg.eigh(np.cov(xy.T))
    major = vectors[:, np.argmax(values)]
    return float(np.arctan2(major[1], major[0])), bool(values.max() > ELONGATED * max(values.min(), 1e-12))


def colour_patches(view: FrameView, palette: Array, radius: float = 0.6, height_gap: float = 0.005,
                   link: float = 0.006, min_size: int = 4) -> list[Patch]:
    """The patches of a view (module docstring), each of at least ``min_size`` points."""
    points = back_project(view.camera, view.depth)[view.foreground]
    classes = colour_classes(view.feature[view.foreground], palette, radius)
    table = (points - view.T_camera_table[:3, 3]) @ view.T_camera_table[:3, :3]
    patches = []
    for colour in range(len(palette)):
        chosen = table[classes == colour]
        if len(chosen) < min_size:
            continue
        chosen = chosen[np.argsort(chosen[:, 2])]
        cuts = np.flatnonzero(np.diff(chosen[:, 2]) > height_gap) + 1
        for layer in np.split(chosen, cuts):
            if len(layer) < min_size:
                continue
            pairs = cKDTree(layer[:, :2]).query_pairs(link, output_type="ndarray")
            graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(layer),) * 2)
            count, labels = connected_components(graph, directed=False)
            for label in range(count):
                member = layer[labels == label]
                if len(member) >= min_size:
                    angle, elongated = _principal_axis(member[:, :2])
                    patches.append(Patch(colour, member[:, :2].mean(axis=0), float(np.median(member[:, 2])), angle,
                                         len(member), elongated))
    return patches


def suggested_poses(template: ComponentTemplate, part_colours: NDArray[np.intp], patches: list[Patch],
                    rest_height: Callable[[float], float | None]) -> Array:
    """(P, 6) base poses (x, y, z, yaw, roll, pitch) that put a visible brick of ``template``
    on a patch of its colour (module docstring); ``part_colours`` (K,) the palette index of each
    template part; ``rest_height(z)`` the height a base at ``z`` rests at (None: held there;
    :meth:`~.registration.SearchSettings.rest_height`), a base below the table's is dropped
    and a resting one snapped to its height."""
    poses = []
    for part in template.visible_parts:
        mine = template.samples[template.sample_part == part]
        centroid, top = mine[:, :2].mean(axis=0), float(np.median(mine[:, 2]))
        angle, elongated = _principal_axis(mine[:, :2])
        for patch in patches:
            if patch.colour != part_colours[part]:
                continue
            z = patch.height - top
            level = rest_height(z)
            if level is None and z < 0:
                continue
            z = z if level is None else level
            turns = (0, 2) if elongated and patch.elongated else (0, 1, 2, 3)
            for quarter in turns:
                yaw = patch.axis_angle - angle + quarter * np.pi / 2
                c, s = np.cos(yaw), np.sin(yaw)
                x, y = patch.centre - np.array([c * centroid[0] - s * centroid[1], s * centroid[0] + c * centroid[1]])
                poses.append([x, y, z, yaw, 0.0, 0.0])
    return np.array(poses).reshape(-1, 6)
