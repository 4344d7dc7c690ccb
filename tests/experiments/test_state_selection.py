"""The selection figures both image routes share, on hand-made scores: an oracle scores 1 on the
truth, its mutant prefers the truth's stud-offset rival, and flat scores tie everything."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, Joint, load_model
from factorasm.experiments.state_selection import hidden_by_hands, selection_figures
from factorasm.factors.image import brick_shapes
from factorasm.factors.image.templates import state_key


@pytest.fixture(scope="module")
def world():
    model = load_model("duplo_blocks")

    def on_red(shift: int) -> AssemblyState:
        row = [1, 2, 3, 4]
        pairs = [(1, row[shift]), (2, row[shift + 1]), (3, row[shift] + 4), (4, row[shift + 1] + 4)]
        return AssemblyState.from_joints(model, [Joint("blue_2x2", f"anti_stud_{a}", "red_2x4", f"stud_{b}")
                                                 for a, b in pairs])

    states = [AssemblyState.empty(model), on_red(0), on_red(1)]
    sequences = {"a": [states[0], states[1]], "b": [states[0], states[2]], "c": [states[0], states[1]],
                 "d": [states[0], states[2]]}
    keys = [state_key(s, brick_shapes(model)) for s in states]
    return states, sequences, keys


def _figures(world, score):
    states, sequences, keys = world
    index = {s: i for i, s in enumerate(states)}
    scores = {name: np.array([[score(index[t], s) for s in range(3)] for t in truth])
              for name, truth in sequences.items()}
    hidden = {name: [0.0, 0.5] for name in sequences}
    return selection_figures(list(sequences), sequences, states, keys, lambda name, training: scores[name], hidden)


def test_an_oracle_scores_every_figure_full_and_its_mutant_loses_the_rivals(world) -> None:
    oracle = _figures(world, lambda truth, s: float(s == truth))
    assert oracle["true_state_best"] == oracle["true_state_best_shared"] == 1.0
    assert oracle["stud_offset_precision"] == 1.0 and oracle["stud_offset_keyframes"] == 4  # shift 0 vs 1
    assert oracle["tied_share"] == 0.0 and oracle["video_only_edit"] == "100.0+/-0.0"
    assert oracle["by_hands"]["hands"]["keyframes"] == 4 and oracle["by_hands"]["clear"]["keyframes"] == 4
    rival = {0: 0, 1: 2, 2: 1}
    mutant = _figures(world, lambda truth, s: float(s == rival[truth]))
    assert mutant["stud_offset_precision"] == 0.0 and mutant["true_state_best"] == 0.5  # only the empty keyframes
    assert mutant["by_hands"]["hands"]["true_state_best_shared"] == 0.0


def test_flat_scores_share_their_ties(world) -> None:
    flat = _figures(world, lambda truth, s: 0.0)
    assert flat["tied_share"] == 1.0
    assert flat["true_state_best_shared"] == pytest.approx(1 / 3)  # three states the image tells apart
    assert flat["stud_offset_precision"] == pytest.approx(1 / 2)


def test_the_hands_share_reads_the_twin_truth_and_none_where_nothing_shows(tmp_path) -> None:
    path = tmp_path / "v.npz"
    np.savez(path, search_frames=np.array([3, 7, 9]), visible=np.array([50, 0, 10]),
             unoccluded=np.array([100, 0, 10]))
    assert hidden_by_hands(path, [3, 7, 9, 11]) == [0.5, None, 0.0, None]
    assert hidden_by_hands(tmp_path / "missing.npz", [3]) == [None]
