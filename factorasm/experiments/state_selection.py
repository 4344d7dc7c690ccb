"""How well a route's per-keyframe scores pick the true state: the figures both image routes share.

Given each keyframed video's scores of the candidate states (K, S), and its true state per
keyframe, :func:`selection_figures` runs the paper's protocol (Sec. V-B): leave one video out,
ground-truth segments and keyframes, no sequence model. A test video's vocabulary is every
state the *other* keyframed videos pass through. States are compared as the image sees them
(:func:`~factorasm.factors.image.templates.state_key`): the same bricks, by colour, in the
same relative poses. It reports:

- ``video_only_edit``: each keyframe predicts the vocabulary state of highest score (the first
  of equal ones), and the edit score compares the predicted and true sequences.
- ``true_state_best``: how often that prediction is the true state, over keyframes whose true
  state is in the vocabulary. ``true_state_best_shared`` shares ties instead: a keyframe whose
  best score ``n`` states share, the truth among them, counts ``1/n``. ``tied_share``: the share
  of those keyframes whose best score more than one state reaches.
- ``stud_offset_precision``: over keyframes where the vocabulary holds a *rival* of the truth
  (the same pairs of bricks joined, at other studs or turns), how often the truth scores above
  every rival (ties shared as above). This is the "which tells stud offsets apart" figure.
- ``by_hands``: ``true_state_best_shared`` over keyframes where the hands hide at least
  ``hands_share`` of the assembly's pixels and over those where they hide less. The split uses
  the simulation's visibility counts (``DATA/truth/VIDEO.npz``), not any mask of the factors.

A route whose scores depend on fitted values gets them per fold: ``scores_of(video, training)``
returns the test video's (K, S) scores given the names of the training videos.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.evaluation.scores import edit_score
from factorasm.evaluation.summaries import format_mean_std

Array = NDArray[np.float64]
ScoresOf = Callable[[str, Sequence[str]], Array]


def joined_pairs(state: AssemblyState) -> frozenset[frozenset[str]]:
    """The pairs of parts ``state`` joins, whichever contacts join them."""
    return frozenset(frozenset((joint.part_a, joint.part_b)) for joint in state.joints)


def tie_shared_hit(scores: Array, truth: int, columns: NDArray[np.intp], canonical: NDArray[np.int64]) -> float:
    """``1/n`` when the truth (a canonical state index) is among the ``n`` distinct canonical
    states of ``columns`` reaching the best score, else 0."""
    values = scores[columns]
    best = {int(c) for c in canonical[columns[values == values.max()]]}
    return 1.0 / len(best) if truth in best else 0.0


def hidden_by_hands(truth_path: Path, capture_frames: Sequence[int]) -> list[float | None]:
    """The share of the assembly's pixels the hands hide at each capture frame (None where the
    simulation did not count it or nothing joined shows), from a twin's truth file."""
    if not truth_path.is_file():
        return [None] * len(capture_frames)
    with np.load(truth_path) as stored:
        frames, visible, unoccluded = stored["search_frames"], stored["visible"], stored["unoccluded"]
    shares: list[float | None] = []
    for frame in capture_frames:
        where = np.flatnonzero(frames == frame)
        if len(where) == 0 or unoccluded[where[0]] == 0:
            shares.append(None)
        else:
            shares.append(float(1.0 - visible[where[0]] / unoccluded[where[0]]))
    return shares


def selection_figures(names: Sequence[str], sequences: dict[str, list[AssemblyState]], states: Sequence[AssemblyState],
                      keys: Sequence[object], scores_of: ScoresOf, hidden: dict[str, list[float | None]],
                      hands_share: float = 0.1) -> dict[str, object]:
    """The figures of the module docstring over the videos ``names``: ``sequences`` their true
    states per keyframe, ``states`` the candidates (S) with their image ``keys``, ``hidden`` each
    video's hands share per keyframe (:func:`hidden_by_hands`)."""
    first: dict[object, int] = {}
    canonical = np.array([first.setdefault(key, s) for s, key in enumerate(keys)], dtype=np.int64)
    index = {state: s for s, state in enumerate(states)}
    pairs = [joined_pairs(state) for state in states]
    edits, hits, shared, tied, total = [], 0, 0.0, 0, 0
    rival_hits, rival_total = 0.0, 0
    by_hands: dict[str, list[float]] = {"hands": [], "clear": []}
    for name in names:
        training = [other for other in names if other != name]
        others = {keys[index[s]] for other in training for s in sequences[other]}
        columns = np.array([s for s in range(len(states)) if keys[s] in others], dtype=np.intp)
        scores = scores_of(name, training)
        truth = sequences[name]
        predicted = [int(canonical[columns[np.argmax(scores[k, columns])]]) for k in range(len(truth))]
        labels = [int(canonical[index[state]]) if keys[index[state]] in others else -1 - k
                  for k, state in enumerate(truth)]
        edits.append(edit_score(np.array(predicted), np.array(labels)))
        for k, (guess, label) in enumerate(zip(predicted, labels)):
            if label < 0:
                continue
            total += 1
            hits += guess == label
            share = tie_shared_hit(scores[k], label, columns, canonical)
            shared += share
            values = scores[k, columns]
            tied += len({int(c) for c in canonical[columns[values == values.max()]]}) > 1
            share_hidden = hidden[name][k]
            if share_hidden is not None:
                by_hands["hands" if share_hidden >= hands_share else "clear"].append(share)
            t = index[truth[k]]
            rivals = np.array([s for s in columns if pairs[s] == pairs[t] and canonical[s] != label], dtype=np.intp)
            if len(rivals):
                rival_total += 1
                rival_hits += tie_shared_hit(scores[k], label, np.concatenate([[t], rivals]), canonical)
    return {
        "videos": len(names), "video_only_edit": format_mean_std(np.array(edits)), "per_video_edit": edits,
        "true_state_best": hits / max(total, 1), "true_state_best_shared": shared / max(total, 1),
        "true_state_best_of": total, "tied_share": tied / max(total, 1),
        "stud_offset_precision": rival_hits / max(rival_total, 1), "stud_offset_keyframes": rival_total,
        "by_hands": {split: {"true_state_best_shared": float(np.mean(v)) if v else None, "keyframes": len(v)}
                     for split, v in by_hands.items()},
        "hands_share": hands_share,
    }
