"""The IKEA ASM export reader: real classifiers' outputs read into framewise log-scores give
the raw top-1 figures their SOURCE.md states, and every format problem names file, line, field."""

from __future__ import annotations

import csv
import gzip
import json

import numpy as np
import pytest

from factorasm.data.readers.ikea_asm import ikea_asm_classifiers, read_ikea_asm
from factorasm.errors import DatasetFormatError
from factorasm.evaluation.metrics import edit_score, pooled_f1_at_k
from tests.conftest import shared_folder

# SOURCE.md of ../shared/data/ikea-asm-dev (measured by whoever wrote it, not by this reader):
# accuracy over all frames; edit (mean over videos) and F1@10/25/50 pooled, NA as background.
RAW_TOP1 = {"clip_based__c3d_and_p3d__c3d": (48.0, 25.1, 28.6, 22.4, 13.7),
            "clip_based__i3d__depth": (37.3, 15.4, 15.0, 9.4, 4.1),
            "pose_based__ST_GCN_64": (45.4, 30.6, 36.3, 31.5, 20.3)}


@pytest.mark.shared
@pytest.mark.parametrize("classifier", sorted(RAW_TOP1))
def test_real_classifier_outputs_give_the_raw_top1_figures_of_their_source(classifier):
    folder = shared_folder("ikea-asm-dev")
    assert ikea_asm_classifiers(folder) == sorted(RAW_TOP1)
    data = read_ikea_asm(folder, classifier)
    assert len(data.videos) == 117 and sum(len(v.truth) for v in data.videos) == 320_390
    assert len(data.labels) == 33 and data.labels[data.background] == "NA"
    for video in data.videos:
        assert video.log_scores.shape == (len(video.truth), 33)
        np.testing.assert_allclose(np.exp(video.log_scores).sum(axis=1), 1.0, atol=1e-3)
    predicted = [v.log_scores.argmax(axis=1) for v in data.videos]
    truth = [v.truth for v in data.videos]
    accuracy = 100 * np.mean(np.concatenate([p == t for p, t in zip(predicted, truth)]))
    edit = np.mean([edit_score(p, t, data.background) for p, t in zip(predicted, truth)])
    f1 = [pooled_f1_at_k(predicted, truth, k, data.background) for k in (10, 25, 50)]
    assert [round(x, 1) for x in (accuracy, edit, *f1)] == list(RAW_TOP1[classifier])


LABELS = ["NA", "pick up leg", "spin leg"]
PREDICTIONS = "tiny.segments_pred.csv.gz"


def write(path, header, rows):
    with gzip.open(path, "wt", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)


def distribution(*probabilities, names=LABELS):
    return json.dumps(dict(zip(names, probabilities)))


@pytest.fixture()
def tiny(tmp_path):
    write(tmp_path / "gt_segments.csv.gz", ["case_id", "case_name", "start_timestamp", "end_timestamp", "gt_label",
                                            "gt_label_name"],
          [[0, "Table/a", 0, 2, 0, "NA"], [0, "Table/a", 3, 5, 2, "spin leg"], [1, "Table/b", 0, 3, 1, "pick up leg"]])
    write(tmp_path / PREDICTIONS, ["case_id", "case_name", "start_timestamp", "end_timestamp", "pred_label",
                                   "pred_label_name", "avg_probs_json"],
          [[0, "Table/a", 0, 3, 0, "NA", distribution(0.6, 0.4, 0.0)],
           [0, "Table/a", 4, 5, 2, "spin leg", distribution(0.1, 0.2, 0.7)],
           [1, "Table/b", 0, 3, 1, "pick up leg", distribution(0.2, 0.5, 0.3)]])
    return tmp_path


def test_runs_become_framewise_log_scores_and_labels(tiny):
    data = read_ikea_asm(tiny, "tiny")
    assert data.labels == tuple(LABELS) and data.background == 0 and [v.name for v in data.videos] == ["Table/a", "Table/b"]
    first = data.videos[0]
    assert first.truth.tolist() == [0, 0, 0, 2, 2, 2]
    np.testing.assert_allclose(np.exp(first.log_scores[:4]), np.tile([0.6, 0.4, 0.0], (4, 1)))
    assert np.isneginf(first.log_scores[0, 2])  # probability 0: impossible, not a NaN
    np.testing.assert_allclose(np.exp(first.log_scores[4:]), np.tile([0.1, 0.2, 0.7], (2, 1)))


def rewrite(folder, name, column, row, value):
    path = folder / name
    with gzip.open(path, "rt", newline="") as handle:
        rows = list(csv.reader(handle))
    rows[row + 1][rows[0].index(column)] = value
    write(path, rows[0], rows[1:])


@pytest.mark.parametrize(("name", "column", "row", "value", "message"), [
    (PREDICTIONS, "start_timestamp", 1, "5", (r"tiny.segments_pred.csv.gz, line 3, field 'start_timestamp': video "
                                             r"'Table/a': frame 5 leaves frames 4..4 uncovered")),
    (PREDICTIONS, "start_timestamp", 1, "3", r"line 3, field 'start_timestamp': video 'Table/a': frame 3 overlaps"),
    (PREDICTIONS, "avg_probs_json", 2, distribution(0.2, 0.5, 0.5),
     r"line 4, field 'avg_probs_json': probabilities sum to 1.200000"),
    (PREDICTIONS, "avg_probs_json", 2, distribution(0.2, 0.5, 0.3, names=["NA", "spin leg", "pick up leg"]),
     r"line 4, field 'avg_probs_json': its labels differ"),
    (PREDICTIONS, "avg_probs_json", 0, "{oops", r"line 2, field 'avg_probs_json': not JSON"),
    (PREDICTIONS, "pred_label_name", 0, "spin leg", r"line 2, field 'pred_label_name': 'spin leg', but label 0 is 'NA'"),
    ("gt_segments.csv.gz", "gt_label", 1, "7", r"gt_segments.csv.gz, line 3, field 'gt_label': label 7 outside 0..2"),
    ("gt_segments.csv.gz", "end_timestamp", 2, "4", (r"gt_segments.csv.gz, line 4, field 'end_timestamp': video "
                                                     r"'Table/b' has 5 labelled frames but 4 scored frames")),
    ("gt_segments.csv.gz", "case_name", 2, "Table/c", r"field 'case_name': video 'Table/\w' is in this file only"),
])
def test_format_problems_name_the_file_line_and_field(tiny, name, column, row, value, message):
    rewrite(tiny, name, column, row, value)
    with pytest.raises(DatasetFormatError, match=message):
        read_ikea_asm(tiny, "tiny")


def test_a_row_with_too_few_or_too_many_fields_is_named(tiny):
    with gzip.open(tiny / PREDICTIONS, "rt", newline="") as handle:
        rows = list(csv.reader(handle))
    write(tiny / PREDICTIONS, rows[0], [rows[1], rows[2][:4], rows[3]])
    with pytest.raises(DatasetFormatError, match=r"line 3, field '\(row\)': 4 fields, but the header has 7"):
        read_ikea_asm(tiny, "tiny")
    write(tiny / PREDICTIONS, rows[0], [rows[1], [*rows[2], "extra"], rows[3]])
    with pytest.raises(DatasetFormatError, match=r"line 3, field '\(row\)': 8 fields, but the header has 7"):
        read_ikea_asm(tiny, "tiny")


def test_a_missing_classifier_or_column_is_named(tiny):
    with pytest.raises(DatasetFormatError, match=r"nope.segments_pred.csv.gz, field '\(file\)': no such file; "
                                                 r"classifiers here: tiny"):
        read_ikea_asm(tiny, "nope")
    write(tiny / PREDICTIONS, ["case_name", "start_timestamp"], [["Table/a", 0]])
    with pytest.raises(DatasetFormatError, match=r"line 1, field 'end_timestamp': missing column"):
        read_ikea_asm(tiny, "tiny")
