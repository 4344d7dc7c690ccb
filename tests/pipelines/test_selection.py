"""Nested choice of the segmenter's settings (factorasm.pipelines.selection): it chooses what
the inner folds favour, reads nothing of a fold's test videos, and refuses bad grids."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from factorasm.errors import SegmentalInputError
from factorasm.experiments.segment_folds import run_fold
from factorasm.pipelines.selection import SettingsGrid, deal_folds, parse_grid, select_settings
from tests.experiments.test_segment import CLASSES, FAST, TRUE_BIAS, simulated_dataset, simulated_video


def test_the_inner_folds_choose_the_learned_bias_where_the_classifier_is_biased():
    dataset = simulated_dataset(6, bias=3 * TRUE_BIAS, signal=1.5)
    chosen = select_settings(dataset.videos, CLASSES, 0, FAST, parse_grid(["learn_bias=false,true"], 2))
    assert chosen.settings.learn_bias is True
    (off, off_score), (on, on_score) = chosen.scores
    assert off == {"learn_bias": False} and on == {"learn_bias": True} and on_score > off_score
    assert json.loads(json.dumps(chosen.to_json()))["chosen"] == {"learn_bias": True}


def test_a_folds_selection_never_reads_its_test_video():
    dataset = simulated_dataset(7)
    other = simulated_video(np.random.default_rng(3), dataset.videos[1].name, bias=-TRUE_BIAS, frames=300)
    changed = dataclasses.replace(dataset, videos=(dataset.videos[0], other, *dataset.videos[2:]))
    grid = parse_grid(["downsample=2,4", "durations=auto,uniform"], 2)
    first = run_fold(dataset, [1], FAST, ("semi-markov",), grid)
    second = run_fold(changed, [1], FAST, ("semi-markov",), grid)
    assert json.dumps(first["fitted"]) == json.dumps(second["fitted"])  # the scores of all four candidates too
    assert len(first["fitted"]["selection"]["candidates"]) == 4
    chosen = first["fitted"]["selection"]["chosen"]  # and the fold's segmenter is fitted with it
    assert (first["fitted"]["semi-markov"]["duration_family"] == "uniform") == (chosen["durations"] == "uniform")
    assert first["fitted"]["semi-markov"]["w_obs"] == pytest.approx(chosen["downsample"]
                                                                    * first["fitted"]["semi-markov"]["w_frame"])
    leaky = run_fold(dataclasses.replace(changed, videos=(*changed.videos, other)), [1], FAST, ("semi-markov",), grid)
    assert leaky["fitted"]["selection"] != second["fitted"]["selection"]  # the control: a leak shows


def test_inner_folds_depend_on_names_and_seed_only_and_bad_grids_are_named():
    names = ["d", "a", "c", "b", "e", "f"]
    groups = [{names[k] for k in g} for g in deal_folds(names, 3, 5)]
    again = names[::-1]
    assert [{again[k] for k in g} for g in deal_folds(again, 3, 5)] == groups
    grid = parse_grid(["downsample=10,25", "learn-bias=true,false"])
    assert [(c.downsample, c.learn_bias) for c in grid.candidates(FAST)] == [(10, True), (10, False), (25, True),
                                                                           (25, False)]
    for entries, message in ((["w_obs=1,2"], "NAME one of downsample"), (["downsample"], "expected NAME=V1"),
                             (["learn_bias=yes"], "takes true or false"), (["downsample=ten"], "is not a int"),
                             (["downsample=2", "downsample=3"], "names downsample twice"),
                             (["durations=gamma"], "durations = 'gamma': must be one of")):
        with pytest.raises(SegmentalInputError, match=message):
            parse_grid(entries).candidates(FAST)
    with pytest.raises(SegmentalInputError, match="inner folds must be an integer >= 2"):
        SettingsGrid({"downsample": (2,)}, 1)
