"""One check for a weight chosen from a grid: did the folds choose an edge of the grid?

Both estimators choose a weight from a grid of candidates on their training videos (the
assembly pipeline's segment-level ``w_obs`` from :attr:`FoldSettings.w_obs_grid
<factorasm.pipelines.protocol.FoldSettings>`, the segmenter's per-frame ``w_frame`` from
:attr:`SegmenterSettings.w_frame_grid <factorasm.pipelines.segmenter.SegmenterSettings>`). A
choice at the smallest or the largest value may mean the best weight lies beyond the grid.
:func:`grid_edge_warning` says so once for a whole run, counting folds (one chosen value per
fold), whether the run has one fold (``fit``) or many (``crossval``; ``segment``'s
cross-validation over each fold's ``w_frame``).
"""

from __future__ import annotations

from collections.abc import Sequence


class GridEdgeWarning(UserWarning):
    """A weight chosen at an edge of its grid (:func:`grid_edge_warning`)."""


def grid_edge_warning(chosen_per_fold: Sequence[float], grid: Sequence[float], name: str) -> str | None:
    """The warning for the weight ``name`` of which each fold chose one value of ``grid``
    (``chosen_per_fold``: one value per fold, not per video), or ``None`` where no fold chose
    the grid's smallest or largest value, or the grid has a single value (nothing was chosen).

    For example ``w_obs chose the lower edge (0.002) of its grid in 3 of 3 folds; its grid runs
    from 0.002 to 1: the best value may lie beyond it; widen the grid (w_obs_grid,
    --w-obs-grid)``. The remedy names the setting ``{name}_grid`` and its command-line flag."""
    values = sorted({float(w) for w in grid})
    if len(values) < 2 or not chosen_per_fold:
        return None
    low, high = values[0], values[-1]
    lower = sum(float(w) == low for w in chosen_per_fold)
    upper = sum(float(w) == high for w in chosen_per_fold)
    if not lower and not upper:
        return None
    found = [(edge, value, count) for edge, value, count in (("lower", low, lower), ("upper", high, upper)) if count]
    edges = [f"the {edge} edge ({value:g}) in {count}" for edge, value, count in found]
    edges[0] = edges[0].replace(") in", ") of its grid in", 1)
    folds = len(chosen_per_fold)
    return (f"{name} chose {' and '.join(edges)} of {folds} fold{'s' if folds != 1 else ''}; its grid runs from "
            f"{low:g} to {high:g}: the best value may lie beyond it; widen the grid "
            f"({name}_grid, --{name.replace('_', '-')}-grid)")
