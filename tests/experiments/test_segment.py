"""``factorasm segment``: the score-file layout, the segmenter's fitting (bias recovery, no
leakage from test videos), saving and applying, the baselines (the command: tests/cli)."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest

from factorasm.data.readers.scores import ScoredDataset, ScoredVideo, read_scores, write_scores
from factorasm.errors import DatasetFormatError, SegmentalInputError
from factorasm.pipelines.files import PipelineError
from factorasm.experiments.segment_folds import DEFAULT_METHODS, SegmentRunError, run_fold, true_boundary_labels
from factorasm.experiments.segmentation import cross_validate, fold_videos
from factorasm.pipelines.segmenter import (
    SegmenterSettings,
    block_means,
    expand,
    fit_segmenter,
    load_segmenter,
    save_segmenter,
)
from factorasm.segmental import labels_to_segments

CLASSES = ("background", "reach", "grasp", "screw")
TRUE_BIAS = np.array([1.2, -0.8, 0.6, -1.0])


def simulated_video(rng: np.random.Generator, name: str, bias: np.ndarray = TRUE_BIAS, frames: int = 240,
                    signal: float = 2.0) -> ScoredVideo:
    """Segments of 15-45 frames in random classes (no repeats); a classifier whose logits are
    ``signal`` on the true class, unit Gaussian noise and a per-class ``bias``, log-softmaxed."""
    truth = []
    state = int(rng.integers(len(CLASSES)))
    while len(truth) < frames:
        truth += [state] * int(rng.integers(15, 46))
        state = int(rng.choice([c for c in range(len(CLASSES)) if c != state]))
    truth = np.array(truth[:frames], dtype=np.intp)
    logits = signal * np.eye(len(CLASSES))[truth] + rng.normal(size=(frames, len(CLASSES))) + bias
    log_scores = logits - np.logaddexp.reduce(logits, axis=1, keepdims=True)
    return ScoredVideo(name, log_scores, truth)


def simulated_dataset(videos: int = 12, seed: int = 0, **kwargs) -> ScoredDataset:
    rng = np.random.default_rng(seed)
    return ScoredDataset("simulated", CLASSES, 0, tuple(simulated_video(rng, f"v{k:02d}", **kwargs)
                                                        for k in range(videos)), __import__("pathlib").Path("sim"))


FAST = SegmenterSettings(downsample=3, w_frame_grid=(0.3, 1.0), learn_videos=8, max_steps=15)


# ------------------------------------------------------------------------------ the layout
def test_written_scores_read_back_identical_and_csv_scores_too(tmp_path):
    dataset = simulated_dataset(3)
    write_scores(dataset, tmp_path)
    read = read_scores(tmp_path, "log", background="background")
    assert read.labels == CLASSES and read.background == 0
    for a, b in zip(dataset.videos, read.videos):
        assert a.name == b.name
        np.testing.assert_array_equal(a.log_scores, b.log_scores)
        np.testing.assert_array_equal(a.truth, b.truth)
    # the same videos as probabilities in CSV files, and one video without labels
    for video in dataset.videos:
        (tmp_path / "scores" / f"{video.name}.npy").unlink()
        with open(tmp_path / "scores" / f"{video.name}.csv", "w", newline="") as handle:
            csv.writer(handle).writerows([CLASSES, *np.exp(video.log_scores).tolist()])
    (tmp_path / "groundTruth" / "v01.txt").unlink()
    read = read_scores(tmp_path, "probabilities")
    for a, b in zip(dataset.videos, read.videos):
        np.testing.assert_allclose(b.log_scores, a.log_scores, atol=1e-12)
    assert not read.videos[1].labelled and read.background is None


@pytest.fixture()
def layout(tmp_path):
    write_scores(simulated_dataset(2), tmp_path)
    return tmp_path


def _save_npy(path, change):
    array = np.load(path)
    change(array)
    np.save(path, array)


@pytest.mark.parametrize(("edit", "kind", "message"), [
    (lambda f: _save_npy(f / "scores" / "v01.npy", lambda a: a.__setitem__((7, 2), np.nan)), "log",
     r"v01.npy, line 8, field 'grasp': frame 7: score nan is NaN"),
    (lambda f: _save_npy(f / "scores" / "v00.npy", lambda a: a.__setitem__((3, 1), np.inf)), "log",
     r"v00.npy, line 4, field 'reach': frame 3: score inf is \+inf"),
    (lambda f: None, "probabilities", r"v00.npy, line 1, field 'background': frame 0: score -[\d.]+ is outside \[0, 1\]"),
    (lambda f: _save_npy(f / "scores" / "v01.npy", lambda a: a.__setitem__(slice(None), np.exp(a))), "log",
     r"v01.npy, line 1, field '\(every row\)': every row lies in \[0, 1\] and sums to 1: these are probabilities"),
    (lambda f: (f / "groundTruth" / "v01.txt").write_text("reach\n" * 5 + "jump\n"), "log",
     r"v01.txt, line 6, field 'label': unknown class 'jump'; the classes of mapping.txt are: background, reach"),
    (lambda f: (f / "groundTruth" / "v01.txt").write_text("reach\n" * 200), "log",
     r"v01.txt, line 200, field '\(frames\)': 200 labelled frames, but v01.npy scores 240 frames"),
    (lambda f: (f / "mapping.txt").write_text("0 background\n2 reach\n"), "log",
     r"mapping.txt, line 2, field 'INDEX NAME': expected '1 NAME'"),
    (lambda f: (f / "groundTruth" / "v09.txt").write_text("reach\n"), "log",
     r"v09.txt, field '\(file\)': labels of a video without scores"),
])
def test_bad_score_files_name_the_file_row_and_field(layout, edit, kind, message):
    edit(layout)
    with pytest.raises(DatasetFormatError, match=message):
        read_scores(layout, kind)


def test_csv_rows_blank_lines_and_short_headers_are_named(layout):
    (layout / "scores" / "v00.npy").unlink()
    (layout / "scores" / "v01.npy").unlink()
    (layout / "groundTruth" / "v01.txt").unlink()
    (layout / "groundTruth" / "v00.txt").write_text("reach\n" * 2)
    path = layout / "scores" / "v00.csv"
    path.write_text(",".join(CLASSES) + "\n0.1,0.2,0.3,0.4\n0.1,0.2,0.3,0.4\n\n\n")  # trailing blank lines: fine
    assert read_scores(layout, "probabilities").videos[0].log_scores.shape == (2, 4)
    path.write_text(",".join(CLASSES) + "\n0.1,0.2,0.3,0.4\n\n0.1,0.2,0.3,0.4\n")
    with pytest.raises(DatasetFormatError, match=r"v00.csv, line 3, field '\(row\)': a blank line between frames"):
        read_scores(layout, "probabilities")
    path.write_text(",".join(CLASSES[:3]) + "\n0.1,0.2,0.3\n")
    with pytest.raises(DatasetFormatError, match=r"column 3 is '\(nothing\)' but class 3 of mapping.txt is 'screw'"):
        read_scores(layout, "probabilities")


def test_csv_scores_whose_classes_differ_from_the_mapping_are_refused(layout):
    (layout / "scores" / "v00.npy").unlink()
    with open(layout / "scores" / "v00.csv", "w", newline="") as handle:
        csv.writer(handle).writerows([["background", "grasp", "reach", "screw"], [0.25] * 4])
    with pytest.raises(DatasetFormatError, match=r"v00.csv, line 1, field '\(header\)': column 1 is 'grasp' but "
                                                 r"class 1 of mapping.txt is 'reach'"):
        read_scores(layout, "probabilities")
    (layout / "scores" / "v00.csv").unlink()
    (layout / "groundTruth" / "v00.txt").unlink()
    with pytest.raises(DatasetFormatError, match=r"field 'background': no class 'idle'; the classes are"):
        read_scores(layout, "log", background="idle")


# ------------------------------------------------------------------------------ the segmenter
def test_blocks_average_frames_and_expand_back():
    scores = np.arange(14.0).reshape(7, 2)
    np.testing.assert_allclose(block_means(scores, 3, -100.0), [[2, 3], [8, 9], [12, 13]])
    assert expand(np.array([4, 5, 6]), 3, 7).tolist() == [4, 4, 4, 5, 5, 5, 6]


def test_the_learned_bias_undoes_a_known_classifier_bias():
    dataset = simulated_dataset(16, seed=3)
    settings = dataclasses.replace(FAST, learn_videos=16, l2=0.001, max_steps=40)
    segmenter = fit_segmenter(dataset.videos, CLASSES, 0, settings)
    learned = segmenter.bias - segmenter.bias.mean()
    expected = -(TRUE_BIAS - TRUE_BIAS.mean())  # a common shift of all classes changes no labelling
    assert np.abs(learned - expected).max() < 0.35, (learned, expected)
    unbiased = fit_segmenter(simulated_dataset(16, seed=3, bias=np.zeros(4)).videos, CLASSES, 0, settings)
    assert np.abs(unbiased.bias - unbiased.bias.mean()).max() < 0.25


def test_nothing_of_a_test_video_reaches_its_folds_fit():
    dataset = simulated_dataset(8)
    rng = np.random.default_rng(9)
    other = simulated_video(rng, dataset.videos[2].name, bias=-TRUE_BIAS, frames=300)
    # a 200-frame segment: any leak would change max_duration, the durations and the counts
    other = dataclasses.replace(other, truth=np.concatenate([np.full(200, 3), other.truth[200:]]).astype(np.intp))
    changed = dataclasses.replace(dataset, videos=(*dataset.videos[:2], other, *dataset.videos[3:]))
    settings = dataclasses.replace(FAST, learn_videos=4)  # a seeded subset of the 7 training videos
    first = run_fold(dataset, [2], settings, DEFAULT_METHODS)
    second = run_fold(changed, [2], settings, DEFAULT_METHODS)
    assert json.dumps(first["fitted"]) == json.dumps(second["fitted"])  # bit for bit, every rung
    temperatures = [{m: c["temperature"] for m, c in run["calibration"].items()} for run in (first, second)]
    assert temperatures[0] == temperatures[1] and set(temperatures[0]) == set(DEFAULT_METHODS)
    assert len(second["predictions"]["semi-markov"][0]) == 300
    leaky = run_fold(dataclasses.replace(changed, videos=(*changed.videos, other)), [2], settings, ("semi-markov",))
    assert json.dumps(leaky["fitted"]) != json.dumps(second["fitted"])  # the comparison can fail


def test_a_saved_segmenter_predicts_what_it_did_and_decodes_unlabelled_videos(tmp_path):
    dataset = simulated_dataset(6)
    segmenter = fit_segmenter(dataset.videos, CLASSES, 0, FAST)
    save_segmenter(segmenter, tmp_path / "seg")
    loaded = load_segmenter(tmp_path / "seg")
    assert loaded.trained_on == tuple(v.name for v in dataset.videos) and loaded.settings == FAST
    new = simulated_video(np.random.default_rng(5), "new")
    np.testing.assert_array_equal(loaded.predict(new.log_scores), segmenter.predict(new.log_scores))
    with pytest.raises(PipelineError, match="already exists"):
        save_segmenter(segmenter, tmp_path / "seg")
    document = json.loads((tmp_path / "seg" / "pipeline.json").read_text())
    (tmp_path / "seg" / "pipeline.json").write_text(json.dumps({**document, "kind": "assembly"}))
    with pytest.raises(PipelineError, match=r"pipeline.json: a 'assembly' pipeline \(use factorasm fit"):
        load_segmenter(tmp_path / "seg")


def test_applying_a_segmenter_says_which_videos_it_was_fitted_on_and_takes_its_own_background(tmp_path, capsys):
    from factorasm.cli.main import main

    dataset = simulated_dataset(4)
    write_scores(dataset, tmp_path / "data")
    assert main(["segment", str(tmp_path / "data"), "--scores", "log", "--background", "background",
                 "--downsample", "3", "--w-frame-grid", "0.3,1", "--save", str(tmp_path / "seg")]) == 0
    assert main(["segment", str(tmp_path / "data"), "--scores", "log", "--background", "background",
                 "--pipeline", str(tmp_path / "seg"), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr()
    assert "fitted on 4 of these labelled videos" in printed.err + printed.out
    assert json.loads((tmp_path / "out" / "apply.json").read_text())["labelled_videos_it_was_fitted_on"] == [
        "v00", "v01", "v02", "v03"]
    applied = np.load(tmp_path / "out" / "marginals" / "semi-markov" / "v01.npy")
    segmenter = load_segmenter(tmp_path / "seg")
    np.testing.assert_allclose(applied, segmenter.marginals(dataset.videos[1].log_scores), atol=1e-6)
    assert segmenter.temperature != 1.0  # fitted and saved
    (row,) = list(csv.DictReader((tmp_path / "out" / "summary.csv").open()))
    assert 0 <= float(row["ece"]) <= 100 and float(row["temperature"]) == pytest.approx(segmenter.temperature, abs=1e-3)
    assert main(["segment", str(tmp_path / "data"), "--scores", "log", "--background", "reach",
                 "--pipeline", str(tmp_path / "seg"), "--out", str(tmp_path / "out2")]) == 2
    assert "fitted with background background" in capsys.readouterr().err
    unseen = simulated_dataset(2, seed=9)
    unseen = dataclasses.replace(unseen, videos=tuple(dataclasses.replace(v, name=f"new{k}")
                                                      for k, v in enumerate(unseen.videos)))
    write_scores(unseen, tmp_path / "new")
    assert main(["segment", str(tmp_path / "new"), "--scores", "log", "--pipeline", str(tmp_path / "seg"),
                 "--out", str(tmp_path / "out3")]) == 0
    printed = capsys.readouterr()
    assert "of these labelled video" not in printed.err + printed.out


def test_fitting_refuses_unlabelled_videos_and_bad_settings():
    video = simulated_dataset(1).videos[0]
    with pytest.raises(SegmentalInputError, match="v00 has no labels"):
        fit_segmenter([dataclasses.replace(video, truth=None)], CLASSES, 0)
    with pytest.raises(SegmentalInputError, match=r"downsample = 0: must be an integer >= 1"):
        SegmenterSettings(downsample=0)
    with pytest.raises(SegmentalInputError, match=r"durations = 'gamma': must be one of auto, histogram"):
        SegmenterSettings(durations="gamma")
    segmenter = fit_segmenter([video], CLASSES, 0, FAST)
    with pytest.raises(SegmentalInputError, match=r"log-scores row 4, class 1: nan"):
        segmenter.predict(np.where(np.arange(4)[None] == 1, np.where(np.arange(240)[:, None] == 4, np.nan, 0.0),
                                   video.log_scores))


def test_folds_are_leave_one_out_or_dealt_from_the_sorted_names_by_a_seed():
    names = ["c", "a", "e", "b", "d"]
    assert fold_videos(names[:3], "loo") == [[0], [1], [2]]
    folds = fold_videos(names, 2, seed=0)
    assert sorted(k for fold in folds for k in fold) == list(range(5)) and sorted(map(len, folds)) == [2, 3]
    assert all(fold == sorted(fold) for fold in folds)
    by_name = [{names[k] for k in fold} for fold in folds]
    shuffled = ["d", "b", "a", "e", "c"]  # the same videos listed in another reader's order
    assert [{shuffled[k] for k in fold} for fold in fold_videos(shuffled, 2, seed=0)] == by_name
    seeds = {tuple(frozenset(names[k] for k in fold) for fold in fold_videos(names, 2, seed)) for seed in range(8)}
    assert len(seeds) > 1  # the seed draws the folds
    with pytest.raises(SegmentRunError, match="folds must be 'loo' or an integer 2..5"):
        fold_videos(names, 6)
    with pytest.raises(SegmentalInputError, match="video names repeat"):
        fold_videos(["a", "a", "b"], 2)


def test_the_same_data_listed_in_another_order_gives_the_same_figures(tmp_path):
    dataset = simulated_dataset(6)
    reordered = dataclasses.replace(dataset, videos=tuple(dataset.videos[k] for k in (3, 0, 4, 1, 5, 2)))
    rows = cross_validate(dataset, tmp_path / "a", FAST, folds=3, methods=("argmax", "semi-markov"), plots=False)
    again = cross_validate(reordered, tmp_path / "b", FAST, folds=3, methods=("argmax", "semi-markov"), plots=False)
    assert [r.keys() for r in rows] == [r.keys() for r in again]
    for row, other in zip(rows, again):  # means over videos summed in another order: equal to rounding
        assert all(row[k] == pytest.approx(other[k], rel=1e-12) for k in row if k != "method")
    for name in ("v00", "v04"):
        assert ((tmp_path / "a" / "predictions" / "semi-markov" / f"{name}.txt").read_text()
                == (tmp_path / "b" / "predictions" / "semi-markov" / f"{name}.txt").read_text())
    # the control: folds by list position (the old round-robin) put other videos together
    position = [{dataset.videos[k].name for k in range(f, 6, 3)} for f in range(3)]
    reversed_position = [{reordered.videos[k].name for k in range(f, 6, 3)} for f in range(3)]
    assert sorted(map(sorted, position)) != sorted(map(sorted, reversed_position))


# ------------------------------------------------------------------------------ runs
def test_cross_validation_writes_every_method_and_resumes(tmp_path):
    dataset = simulated_dataset(6)
    out = tmp_path / "run"
    rows = cross_validate(dataset, out, FAST, folds=3, plots=True)
    assert [r["method"] for r in rows] == ["argmax", "hmm", "hmm-blocks", "semi-markov-uniform", "semi-markov"]
    by_method = {r["method"]: r for r in rows}
    assert by_method["semi-markov"]["edit"] > by_method["argmax"]["edit"]  # the noisy argmax over-segments
    summary = list(csv.DictReader((out / "summary.csv").open()))
    assert float(summary[4]["f1@50"]) == pytest.approx(by_method["semi-markov"]["f1@50"], abs=1e-3)
    lines = (out / "predictions" / "semi-markov" / "v03.txt").read_text().split()
    assert len(lines) == 240 and set(lines) <= set(CLASSES)
    assert (out / "plots" / "v05.png").stat().st_size > 0
    (out / "summary.csv").unlink()
    (out / "folds" / "fold_001.json").unlink()
    with pytest.raises(SegmentRunError, match="pass --resume"):
        cross_validate(dataset, out, FAST, folds=3)
    again = cross_validate(dataset, out, FAST, folds=3, resume=True, plots=False)
    assert again == rows
    config = json.loads((out / "config.json").read_text())  # a run recorded before w_obs_grid was renamed
    config["settings"]["w_obs_grid"] = config["settings"].pop("w_frame_grid")
    (out / "config.json").write_text(json.dumps(config))
    (out / "folds" / "fold_001.json").unlink()
    assert cross_validate(dataset, out, FAST, folds=3, resume=True, plots=False) == rows
    with pytest.raises(SegmentRunError, match="differs in settings"):
        cross_validate(dataset, out, dataclasses.replace(FAST, downsample=2), folds=3, resume=True)
    relabelled = dataclasses.replace(dataset, videos=(*dataset.videos[:5], dataclasses.replace(
        dataset.videos[5], truth=np.roll(dataset.videos[5].truth, 1))))
    with pytest.raises(SegmentRunError, match="differs in digests"):
        cross_validate(relabelled, out, FAST, folds=3, resume=True)
    unlabelled = dataclasses.replace(dataset, videos=(dataclasses.replace(dataset.videos[0], truth=None),
                                                      *dataset.videos[1:]))
    with pytest.raises(SegmentRunError, match="no labels for v00"):
        cross_validate(unlabelled, tmp_path / "other", FAST)


def test_a_run_writes_every_methods_tempered_marginals_and_their_calibration(tmp_path):
    dataset = simulated_dataset(6, signal=1.0)
    rows = cross_validate(dataset, tmp_path / "run", FAST, folds=3, plots=True)
    for method in DEFAULT_METHODS:
        values = np.load(tmp_path / "run" / "marginals" / method / "v02.npy")
        assert values.shape == (240, len(CLASSES)) and values.dtype == np.float32
        np.testing.assert_allclose(values.sum(axis=1), 1.0, atol=1e-5)
        assert (values >= 0).all()
    argmax = np.load(tmp_path / "run" / "marginals" / "argmax" / "v02.npy").argmax(axis=1)
    np.testing.assert_array_equal(argmax, dataset.videos[2].log_scores.argmax(axis=1))  # tempering keeps the argmax
    fold = json.loads((tmp_path / "run" / "folds" / "fold_000.json").read_text())
    for row in rows:
        assert 0 <= row["ece"] <= 100 and 0 <= row["ece_raw"] <= 100
        temperatures = sorted(json.loads((tmp_path / "run" / "folds" / f"fold_{k:03d}.json").read_text())
                              ["calibration"][row["method"]]["temperature"] for k in range(3))
        assert row["temperature"] == pytest.approx(temperatures[1])
    assert sum(fold["calibration"]["semi-markov"]["after"]["frames"]) == 240 * 2  # the fold's two test videos
    assert (tmp_path / "run" / "plots" / "reliability.png").stat().st_size > 0
    cross_validate(dataset, tmp_path / "bare", FAST, folds=3, methods=["argmax"], plots=False, marginals=False)
    assert not (tmp_path / "bare" / "marginals").exists()


def test_a_weight_at_the_edge_of_its_grid_is_reported_once_counting_folds(tmp_path):
    messages = []
    cross_validate(simulated_dataset(6), tmp_path / "edge", dataclasses.replace(FAST, w_frame_grid=(50.0, 100.0)),
                   folds=3, methods=["semi-markov"], plots=False, progress=messages.append)
    (warning,) = [m for m in messages if m.startswith("warning: w_frame chose")]
    assert " of 3 folds;" in warning and warning.endswith("(w_frame_grid, --w-frame-grid)")
    messages.clear()  # the control: an interior choice says nothing
    cross_validate(simulated_dataset(6), tmp_path / "inside", dataclasses.replace(FAST, w_frame_grid=(1e-4, 0.3, 100.0)),
                   folds=3, methods=["semi-markov"], plots=False, progress=messages.append)
    assert not [m for m in messages if m.startswith("warning:")]


def test_the_block_hmm_decodes_exactly_what_the_segmenter_decodes(monkeypatch):
    """Rung 3 is given rung 5's inputs: its block means and its learned bias (the test fails if
    the HMM rung decodes raw frames, or block means without the bias)."""
    from factorasm.pipelines import baselines
    from factorasm.segmental import SemiMarkovCRF

    seen: dict[str, list[np.ndarray]] = {"hmm": [], "crf": []}
    hmm_predict, crf_decode = baselines.CountedHMM.predict, SemiMarkovCRF.decode
    monkeypatch.setattr(baselines.CountedHMM, "predict",
                        lambda self, emissions: seen["hmm"].append(emissions) or hmm_predict(self, emissions))
    monkeypatch.setattr(SemiMarkovCRF, "decode", lambda self, scores, *rest: (
        seen["crf"].append(scores) if np.ndim(scores) == 2 else None) or crf_decode(self, scores, *rest))
    dataset = simulated_dataset(5, signal=1.0)
    result = run_fold(dataset, [4], FAST, ("hmm-blocks", "semi-markov"))
    test_hmm, test_crf = seen["hmm"][-1], seen["crf"][-1]  # the held-out video's, decoded last
    assert test_hmm.shape == (80, len(CLASSES))  # 240 frames in blocks of 3
    np.testing.assert_array_equal(test_hmm, test_crf)
    bias = np.array(result["fitted"]["semi-markov"]["bias"])
    assert np.abs(bias).max() > 0.05  # a bias was learned, so dropping it would show
    np.testing.assert_allclose(test_hmm - bias, block_means(dataset.videos[4].log_scores, 3, FAST.floor), atol=1e-12)
    assert result["fitted"]["hmm-blocks"]["w_frame"] in {*FAST.w_frame_grid, 1.0}


def test_the_observation_weight_can_be_learned_by_the_cll_instead_of_the_grid():
    dataset = simulated_dataset(6)
    segmenter = fit_segmenter(dataset.videos, CLASSES, 0, dataclasses.replace(FAST, learn_w_obs=True))
    assert "w_frame_objective" not in segmenter.fitted
    assert segmenter.crf.w_obs not in [w * FAST.downsample for w in FAST.w_frame_grid]
    assert segmenter.fitted["w_frame"] == pytest.approx(segmenter.crf.w_obs / FAST.downsample)


def test_the_true_boundaries_diagnostic_labels_each_true_segment_by_its_summed_scores():
    video = simulated_dataset(1).videos[0]
    predicted = true_boundary_labels(video)
    segments = labels_to_segments(video.truth)
    assert [s.start for s in labels_to_segments(predicted)] == [s.start for s in segments if s.start == 0 or
                                                                  predicted[s.start] != predicted[s.start - 1]]
    for s in segments:
        assert (predicted[s.start:s.end + 1] == video.log_scores[s.start:s.end + 1].sum(axis=0).argmax()).all()


def test_uniform_durations_leave_the_duration_term_out():
    segmenter = fit_segmenter(simulated_dataset(4).videos, CLASSES, 0, dataclasses.replace(FAST, durations="uniform"))
    assert segmenter.crf.duration_log_prob is None and segmenter.duration_family == "uniform"
    assert segmenter.crf.w_dur == 1.0  # nothing to learn
