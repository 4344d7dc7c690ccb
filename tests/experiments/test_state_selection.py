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

    states = [AssemblyState.empty(model), on_red(0), on_red(1), on_red(2)]
    # on_red(2) is on_red(0) with the 2x4 turned half round: the same state as the image sees it
    sequences = {"a": [states[0], states[1]], "b": [states[0], states[2]], "c": [states[0], states[1]],
                 "d": [states[0], states[2]],
                 "e": [states[0], AssemblyState.from_joints(model, [Joint("green_2x2", "anti_stud_1", "red_2x4",
                                                                          "stud_1")])]}
    states.append(sequences["e"][1])  # only video e passes through it: never in its own vocabulary
    keys = [state_key(s, brick_shapes(model)) for s in states]
    return states, sequences, keys


def _figures(world, score):
    states, sequences, keys = world
    index = {s: i for i, s in enumerate(states)}
    scores = {name: np.array([[score(index[t], s) for s in range(len(states))] for t in truth])
              for name, truth in sequences.items()}
    hidden = {name: [0.0, 0.5] for name in sequences}

    def scores_of(name, training):
        assert name not in training and sorted(training) == sorted(set(sequences) - {name})  # leave one out
        return scores[name]

    return selection_figures(list(sequences), sequences, states, keys, scores_of, hidden)


def test_an_oracle_scores_every_figure_full_and_its_mutant_loses_the_rivals(world) -> None:
    oracle = _figures(world, lambda truth, s: float(s == truth))
    # 9 keyframes count: video e's last state is in no other video's vocabulary
    assert oracle["true_state_best_of"] == 9 and oracle["true_state_best"] == oracle["true_state_best_shared"] == 1.0
    assert oracle["stud_offset_precision"] == 1.0 and oracle["stud_offset_keyframes"] == 4  # shift 0 vs 1
    assert oracle["tied_share"] == 0.0 and oracle["per_video_edit"][:4] == [100.0] * 4
    assert oracle["per_video_edit"][4] < 100.0  # e's unseen state cannot be predicted
    assert oracle["by_hands"]["hands"]["keyframes"] == 4 and oracle["by_hands"]["clear"]["keyframes"] == 5
    rival = {0: 0, 1: 2, 2: 1, 3: 1, 4: 4}
    mutant = _figures(world, lambda truth, s: float(s == rival[truth]))
    assert mutant["stud_offset_precision"] == 0.0 and mutant["true_state_best"] == 5 / 9  # the empty keyframes
    assert mutant["by_hands"]["hands"]["true_state_best_shared"] == 0.0


def test_flat_scores_share_their_ties(world) -> None:
    flat = _figures(world, lambda truth, s: 0.0)
    assert flat["tied_share"] == 1.0
    # a to d: four states the image tells apart (on_red(2) is on_red(0)); e: three, its own state is not one
    assert flat["true_state_best_shared"] == pytest.approx((8 / 4 + 1 / 3) / 9)
    assert flat["stud_offset_precision"] == pytest.approx(1 / 2)


def test_the_hands_share_reads_the_twin_truth_and_none_where_nothing_shows(tmp_path) -> None:
    path = tmp_path / "v.npz"
    np.savez(path, search_frames=np.array([3, 7, 9]), visible=np.array([50, 0, 10]),
             unoccluded=np.array([100, 0, 10]))
    assert hidden_by_hands(path, [3, 7, 9, 11]) == [0.5, None, 0.0, None]
    assert hidden_by_hands(tmp_path / "missing.npz", [3]) == [None]
