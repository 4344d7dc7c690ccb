"""Blocks states drawn as small isometric pictures, and the blocks experiment's two figures.

:func:`draw_state` draws each component of two or more bricks as boxes in its bricks' colours,
seen from above and in front (an isometric projection ``u = (x - y) cos 30, v = (x + y) sin 30 +
z``), the components side by side, each brick's faces that look at the viewer in far-to-near
order (the painter's algorithm), tops lighter than sides. It is a picture for people, not a
renderer any factor uses.

:func:`plot_sequences` is the paper's error figure (its Fig. "Example of an error"): one video's
predicted states over its true ones, segment by segment, wrong ones framed in red.
:func:`plot_confusions` shows the (true, predicted) pairs that occur most often among the test
segments, with their counts.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.experiments.plots import _pyplot, _save
from factorasm.factors.image import brick_shapes

VIEWER = np.array([-1.0, -1.0, 1.0]) / np.sqrt(3.0)
"""Direction from the scene to the viewer of the projection."""
GAP_M = 0.03
"""Space between the components of one state."""
_FACES = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))
"""The six faces of a box as corner indices (corner k has x, y, z sign bits 4, 2, 1)."""


def _project(points: np.ndarray) -> np.ndarray:
    """(N, 2) isometric image coordinates of (N, 3) points."""
    return np.stack([(points[:, 0] - points[:, 1]) * np.cos(np.pi / 6),
                     (points[:, 0] + points[:, 1]) * np.sin(np.pi / 6) + points[:, 2]], axis=1)


def state_faces(state: AssemblyState) -> list[tuple[np.ndarray, tuple[float, float, float], float]]:
    """The faces the viewer sees of the state's multi-brick components: (4, 2) projected
    corners, a colour and a depth (larger is farther), in drawing order (far first); each
    component in its first brick's frame, the components side by side across the picture."""
    model: AssemblyModel = state.model
    shapes = brick_shapes(model)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (0, 1)], dtype=float)
    faces, offset = [], 0.0
    for component in sorted((c for c in state.components if len(c) > 1), key=lambda c: sorted(c)):
        poses = state.component_poses(component[0])
        seen = []
        for part in component:
            shape = shapes[model.type_of(part).name]
            points = (poses[part][:3, :3] @ (signs * [shape.half_x, shape.half_y, shape.height]).T).T + poses[part][:3, 3]
            colour = tuple(model.part_colors.get(part, (0.6, 0.6, 0.6)))
            centre = points.mean(axis=0)
            for face in _FACES:
                quad = points[list(face)]
                normal = quad.mean(axis=0) - centre
                if normal @ VIEWER > 1e-9:
                    shade = 1.0 if normal[2] > 0.5 * np.linalg.norm(normal) else 0.7
                    seen.append((_project(quad), tuple(min(1.0, c * shade) for c in colour),
                                 float(quad.mean(axis=0) @ -VIEWER)))
        left = min(corners[:, 0].min() for corners, _, _ in seen)
        right = max(corners[:, 0].max() for corners, _, _ in seen)
        faces += [(corners + [offset - left, 0.0], colour, depth) for corners, colour, depth in seen]
        offset += right - left + GAP_M
    return sorted(faces, key=lambda face: -face[2])


def draw_state(axis, state: AssemblyState) -> None:  # noqa: ANN001 - a matplotlib axis
    """Draw ``state`` (module docstring) into ``axis``, whose frame it leaves visible."""
    from matplotlib.patches import Polygon

    faces = state_faces(state)
    for corners, colour, _ in faces:
        axis.add_patch(Polygon(corners, closed=True, facecolor=colour, edgecolor="0.2", linewidth=0.3))
    if faces:
        points = np.concatenate([corners for corners, _, _ in faces])
        low, high = points.min(axis=0), points.max(axis=0)
        pad = 0.1 * max(high - low) + 1e-3
        axis.set_xlim(low[0] - pad, high[0] + pad)
        axis.set_ylim(low[1] - pad, high[1] + pad)
    else:
        axis.text(0.5, 0.5, "nothing\njoined", ha="center", va="center", fontsize=5, transform=axis.transAxes)
    axis.set_aspect("equal")
    axis.set_xticks([])
    axis.set_yticks([])


def plot_sequences(states: Sequence[AssemblyState], truth: Sequence[int], predicted: Sequence[int], out: str | Path,
                   title: str) -> Path:
    """Write the paper's error figure for one video (module docstring): top row predicted,
    bottom row true, one column per segment."""
    pyplot = _pyplot()
    count = len(truth)
    figure, axes = pyplot.subplots(2, count, figsize=(max(1.1 * count, 4), 2.6), squeeze=False)
    for m in range(count):
        for row, index in enumerate((predicted[m], truth[m])):
            axis = axes[row, m]
            draw_state(axis, states[index])
            wrong = row == 0 and predicted[m] != truth[m]
            for spine in axis.spines.values():
                spine.set_color("#c00000" if wrong else "0.7")
                spine.set_linewidth(1.6 if wrong else 0.5)
        axes[1, m].set_xlabel(f"s{m}", fontsize=6)
    axes[0, 0].set_ylabel("predicted", fontsize=7)
    axes[1, 0].set_ylabel("true", fontsize=7)
    figure.suptitle(title, fontsize=8)
    return _save(figure, out)


def plot_confusions(states: Sequence[AssemblyState], pairs: Mapping[str, Sequence[tuple[Sequence[int], Sequence[int]]]],
                    out: str | Path, shown: int = 8) -> Path:
    """Write the ``shown`` (true, predicted) pairs of different states that occur most often
    over ``pairs`` (``{video: (truth, predicted)}``), each true state over the one predicted
    for it, with the count."""
    pyplot = _pyplot()
    counts = Counter((int(t), int(p)) for truth, predicted in pairs.values() for t, p in zip(truth, predicted) if t != p)
    common = counts.most_common(shown)
    columns = max(len(common), 1)
    figure, axes = pyplot.subplots(2, columns, figsize=(max(1.4 * columns, 4), 3.0), squeeze=False)
    for k, ((true, guess), count) in enumerate(common):
        draw_state(axes[0, k], states[true])
        draw_state(axes[1, k], states[guess])
        axes[0, k].set_title(f"{count} segments", fontsize=6)
    if not common:
        axes[0, 0].text(0.5, 0.5, "no segment wrong", ha="center", va="center", transform=axes[0, 0].transAxes)
    axes[0, 0].set_ylabel("true", fontsize=7)
    axes[1, 0].set_ylabel("predicted", fontsize=7)
    total = sum(len(truth) for truth, _ in pairs.values())
    figure.suptitle(f"the states most often confused ({sum(counts.values())} of {total} test segments wrong)",
                    fontsize=8)
    return _save(figure, out)
