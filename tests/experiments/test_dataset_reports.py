"""``check``, ``audit``, ``plot`` and ``labels`` as functions: what they report, with counts in the singular where one."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from factorasm.errors import FactorasmError
from factorasm.experiments.dataset_reports import audit_folder, dataset_summary, plot_dataset_video, replay_labels

SAVED_DATASET = Path(__file__).resolve().parents[1] / "data" / "saved_before_move" / "dataset"


def test_the_summary_says_what_a_one_video_dataset_holds_in_the_singular(tmp_path):
    summary = dataset_summary(SAVED_DATASET)
    (video,) = summary.videos
    assert video.name == "p01_youtuber" and video.actions == 8 and video.detections > video.frames > 100
    assert video.span[0] < video.span[1] and video.streams == ()
    lines = summary.lines()
    assert lines[0].startswith(f"{SAVED_DATASET}: dataset 'ikea_chair_twin', model 'ikea_chair'")
    assert "2 cameras (" in lines[0] and lines[0].endswith(", 36 markers on 6 parts")
    assert lines[1].startswith("  p01_youtuber: ") and lines[1].endswith(", 8 labelled actions")
    assert lines[-1] == f"1 video, 1 labelled; {summary.distinct_states} distinct states in the labels (up to symmetry); valid"
    unlabelled = Path(shutil.copytree(SAVED_DATASET, tmp_path / "data"))
    (unlabelled / "p01_youtuber" / "labels.csv").unlink()
    lines = dataset_summary(unlabelled).lines()
    assert lines[1].endswith(", unlabelled") and lines[-1].startswith("1 video, 0 labelled; 0 distinct states")


def test_a_broken_dataset_is_refused_naming_its_file_and_line(tmp_path):
    data = Path(shutil.copytree(SAVED_DATASET, tmp_path / "data"))
    labels = data / "p01_youtuber" / "labels.csv"
    labels.write_text("start,end,action,object,target,contacts\n1,2,connect,left_side,x,a-b\n")
    with pytest.raises(FactorasmError, match="p01_youtuber/labels.csv, line 2"):
        dataset_summary(data)


def test_labels_replay_one_line_per_action_then_the_counts(tmp_path):
    lines = replay_labels("ikea_chair", SAVED_DATASET / "p01_youtuber" / "labels.csv")
    assert len(lines) == 9 and lines[-1].startswith("8 actions, ") and lines[-1].endswith(" up to symmetry")
    one = tmp_path / "labels.csv"
    one.write_text("start,end,action,object,target,contacts\n1,2,connect,left_side,front_beam,hole_1-hole_1\n")
    assert replay_labels("ikea_chair", one)[-1] == "1 action, 2 distinct states up to symmetry"


def test_audit_needs_something_to_audit_and_plot_names_the_videos(tmp_path):
    data = Path(shutil.copytree(SAVED_DATASET, tmp_path / "data"))
    for table in (data / "p01_youtuber").glob("markers_*.csv"):
        table.write_text(table.read_text().splitlines()[0] + "\n")  # the header only: no detections
    with pytest.raises(FactorasmError, match="no marker detections and no IMU tables: nothing to audit"):
        audit_folder(data)
    assert audit_folder(SAVED_DATASET)["connect_actions"] > 0
    with pytest.raises(FactorasmError, match="no video 'p09_nope' in .*; videos: p01_youtuber"):
        plot_dataset_video(SAVED_DATASET, "p09_nope", tmp_path / "x.png")
    path = plot_dataset_video(SAVED_DATASET, "p01_youtuber", tmp_path / "v.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
    assert json.loads((SAVED_DATASET / "dataset.json").read_text())["videos"] == ["p01_youtuber"]
