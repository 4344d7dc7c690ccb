"""The on-disk dataset format: round trip, marker-to-part poses, and every validation error."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from factorasm.assembly.labels import parse_paper_label
from factorasm.data.format.dataset import MarkerTable, load_dataset, read_manifest, write_dataset
from factorasm.twins.common.simulated_poses import simulate_pose_observations
from factorasm.errors import DatasetFormatError, LabelFormatError, ModelFileError
from factorasm.geometry.lie import se3_exp, se3_log
from factorasm.geometry.se3 import invert
from tests.conftest import CHAIR_BUILD, ROOT

MODEL = ROOT / "models" / "ikea_chair.toml"


@pytest.fixture()
def written(tmp_path, chair):
    """A two-camera, two-video dataset of noise-free detections of known part poses."""
    rng = np.random.default_rng(0)
    cameras = {"top": se3_exp(rng.normal(size=6)), "bottom": se3_exp(rng.normal(size=6))}
    bundles = {part: {10 * k + m: se3_exp(rng.normal(size=6) * 0.1) for m in range(2)}
               for k, part in enumerate(chair.part_names)}
    rows = [parse_paper_label(text, start=2.0 * i + 0.5, end=2.0 * i + 1.5) for i, text in enumerate(CHAIR_BUILD)]
    from factorasm.assembly.labels import state_sequence

    states = state_sequence(rows, chair)
    truth = simulate_pose_observations([states[min(t // 4, 8)] for t in range(36)], seed=1,
                                       sigma_rot_deg=0.0, sigma_trans_m=0.0)
    times = np.arange(36) * 0.5
    videos, expected = {}, {}
    for video in ("p01_efficient", "p01_youtuber"):
        tables = {}
        for camera, world_camera in cameras.items():
            stamp, marker, poses = [], [], []
            for t in range(36):
                for k, part in enumerate(chair.part_names):
                    for m, part_marker in bundles[part].items():
                        if rng.random() < 0.3:
                            continue  # occluded
                        stamp.append(times[t])
                        marker.append(m)
                        poses.append(invert(world_camera) @ truth.poses[t, k] @ part_marker)
            tables[camera] = MarkerTable.from_poses(np.array(stamp), np.array(marker), np.array(poses))
        videos[video] = (tables, rows)
        expected[video] = truth
    root = write_dataset(tmp_path / "twin", "chair_test", MODEL, 2.0, cameras, bundles, videos)
    return root, videos, expected


def test_round_trip_gives_identical_tables_and_labels(written):
    root, videos, _ = written
    dataset = load_dataset(root)
    assert dataset.name == "chair_test" and dataset.frame_rate_hz == 2.0 and len(dataset.videos) == 2
    for video in dataset.videos:
        tables, rows = videos[video.name]
        for camera, table in tables.items():
            np.testing.assert_array_equal(video.markers[camera].timestamp, table.timestamp)
            np.testing.assert_array_equal(video.markers[camera].marker, table.marker)
            np.testing.assert_array_equal(video.markers[camera].values, table.values)
        assert [dataclasses.replace(r, line=0) for r in video.labels] == rows


def test_markers_in_two_cameras_give_the_true_part_poses(written):
    root, _, expected = written
    dataset = load_dataset(root)
    for video in dataset.videos:
        times, observations = dataset.part_observations(video)
        truth = expected[video.name]
        np.testing.assert_allclose(times, np.arange(36) * 0.5)
        seen = observations.observed
        assert seen.mean() > 0.9  # a part is missing only when all four of its sightings are
        np.testing.assert_allclose(observations.poses[seen], truth.poses[seen], atol=1e-9)


def corrupt(root, relative, transform):
    path = root / relative
    path.write_text(transform(path.read_text()))
    return path


def test_stream_errors_name_the_file_line_and_field(written):
    root, _, _ = written
    markers = "p01_efficient/markers_top.csv"
    lines = (root / markers).read_text().splitlines()
    cases = [
        (lambda t: t.replace("timestamp,", "time,", 1), DatasetFormatError, r"markers_top.csv, line 1, field 'header': missing column\(s\) timestamp"),
        (lambda t: "\n".join([lines[0], lines[-1], *lines[1:-1]]), DatasetFormatError, r"line 3, field 'timestamp': time goes back from 17.5 to 0.0"),
        (lambda t: "\n".join([lines[0], lines[1].replace(",", ",x", 1), *lines[2:]]), DatasetFormatError, r"line 2, field 'marker': not a number"),
        (lambda t: "\n".join([lines[0], ",".join([*lines[1].split(",")[:1], "999", *lines[1].split(",")[2:]]), *lines[2:]]), DatasetFormatError, r"line 2, field 'marker': marker 999 is on no part"),
        (lambda t: "\n".join([lines[0], ",".join([*lines[1].split(",")[:-1], "7.0"]), *lines[2:]]), DatasetFormatError, r"line 2, field 'qx': quaternion norm"),
        (lambda t: "\n".join([lines[0], lines[1] + ",1", *lines[2:]]), DatasetFormatError, r"line 2, field '\(row\)': has 10 fields"),
    ]
    original = (root / markers).read_text()
    for transform, error, pattern in cases:
        corrupt(root, markers, transform)
        with pytest.raises(error, match=pattern):
            load_dataset(root)
        (root / markers).write_text(original)
    load_dataset(root)


def test_label_errors_name_the_file_line_and_field(written):
    root, _, _ = written
    labels = "p01_youtuber/labels.csv"
    original = (root / labels).read_text()
    for transform, pattern in (
        (lambda t: t.replace("hole_1-hole_1", "hole_9-hole_1", 1), r"labels.csv, line 2, field 'contacts'"),
        (lambda t: t.replace("left_side,front_beam", "left_side,stool", 1), r"line 2, field 'target'"),
        (lambda t: t.replace("2.5,3.5", "1.0,3.5", 1), r"line 3, field 'start': \[1.0, 3.5\] overlaps the action of line 2"),
    ):
        corrupt(root, labels, transform)
        with pytest.raises(LabelFormatError, match=pattern):
            load_dataset(root)
        (root / labels).write_text(original)
    (root / labels).unlink()
    unlabelled = {v.name: v for v in load_dataset(root).videos}  # a video without labels.csv loads unlabelled
    assert not unlabelled["p01_youtuber"].labelled and unlabelled["p01_youtuber"].labels == []
    assert unlabelled["p01_efficient"].labelled and unlabelled["p01_efficient"].labels


def test_manifest_errors_name_the_key_and_the_choices(written, chair):
    root, _, _ = written
    manifest = json.loads((root / "dataset.json").read_text())

    def rewrite(**changes):
        broken = {**manifest, **changes}
        for key, value in list(broken.items()):
            if value is None:
                del broken[key]
        (root / "dataset.json").write_text(json.dumps(broken))

    cases = [
        ({"frame_rate_hz": None}, "field 'frame_rate_hz': is required"),
        ({"fps": 2}, "field 'fps': unknown key; valid keys: format, name, model"),
        ({"format": "other/9"}, "unsupported format 'other/9'"),
        ({"frame_rate_hz": 0}, "field 'frame_rate_hz': must be a number > 0"),
        ({"markers": {"stool": {}}}, "field 'markers.stool': unknown part; the model 'ikea_chair' has left_side"),
        ({"markers": {"seat": {"1": [0, 0, 0, 0, 0, 0, 1]}, "backrest": {"1": [0, 0, 0, 0, 0, 0, 1]}}}, "marker 1 is already on part 'seat'"),
        ({"cameras": {"top": [0, 0, 0, 0, 0, 0]}}, "field 'cameras.top': must be \\[x, y, z, qx, qy, qz, qw\\]"),
        ({"cameras": {"top": [0, 0, 0, 0, 0, 0, 2]}}, "field 'cameras.top': quaternion norm is not 1"),
        ({"videos": ["p01_efficient", "p01_efficient"]}, "field 'videos': must be a list of distinct folder names"),
        ({"videos": ["nowhere"]}, "field 'videos': no folder"),
    ]
    for changes, pattern in cases:
        rewrite(**changes)
        with pytest.raises(DatasetFormatError, match=pattern):
            load_dataset(root)
    rewrite(cameras={"top": manifest["cameras"]["top"]})
    with pytest.raises(DatasetFormatError, match="markers_bottom.csv, field '\\(file\\)': no camera of that name"):
        load_dataset(root)
    rewrite(model="ikea_chair")
    assert load_dataset(root).model.fingerprint == chair.fingerprint  # a shipped model by name
    assert load_dataset(root, model=MODEL).model.fingerprint == chair.fingerprint  # given: it replaces the manifest's
    with pytest.raises(ModelFileError, match="no shipped model of that name"):
        load_dataset(root, model="stool")
    with pytest.raises(DatasetFormatError, match="field 'model': names .*ikea_chair.toml, which describes another "
                                                 "assembly than the model given"):
        load_dataset(root, model="duplo")
    (root / "dataset.json").write_text("{")
    with pytest.raises(DatasetFormatError, match="dataset.json, line 1, field '\\(syntax\\)'"):
        load_dataset(root)


@pytest.mark.parametrize("named", ["missing.toml", "models/missing.toml", "missing"])
def test_a_manifest_model_that_does_not_exist_is_refused_even_with_a_model_given(written, chair, named):
    root, _, _ = written
    manifest = json.loads((root / "dataset.json").read_text())
    (root / "dataset.json").write_text(json.dumps({**manifest, "model": named}))
    tried = re.escape(str((root / named).resolve()))
    expected = (f"dataset.json, field 'model': names '{named}': there is no file {tried} and no shipped model of that "
                f"name; the field takes a model file's path \\(relative to dataset.json, or absolute\\) or a shipped "
                f"model's name \\(duplo, duplo_blocks, ikea_chair\\)")
    for given in (None, MODEL, "ikea_chair", chair):  # a model given replaces the manifest's, which must still exist
        with pytest.raises(DatasetFormatError, match=expected):
            load_dataset(root, model=given)
    with pytest.raises(DatasetFormatError, match=expected):
        read_manifest(root)  # what `stats` reads
    (root / "dataset.json").write_text(json.dumps(manifest))  # control: the file it named loads
    assert load_dataset(root, model=chair).model is chair


def test_image_streams_are_detected_at_load_time_and_imu_columns_read(tmp_path, chair):
    import cv2

    from factorasm.data.sensing.markers import render_markers

    camera = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]])
    bundle = {}
    for marker, (x, y) in zip((3, 4, 5), ((-0.12, -0.06), (0.12, -0.06), (0.0, 0.1))):
        bundle[marker] = np.diag([1.0, -1.0, -1.0, 1.0])  # printed faces towards the camera
        bundle[marker][:2, 3] = x, y
    root = write_dataset(tmp_path / "images", "img", MODEL, 2.0, {"top": np.eye(4)}, {"seat": bundle},
                         {"v": ({}, [])})
    truth = {}
    (root / "v" / "images_top").mkdir()
    for k, stamp in enumerate((0.0, 0.5, 1.0)):
        seat = se3_exp([0.2 + 0.05 * k, -0.15, 0.2, 0.02 * k, 0.01, 0.9])
        truth[stamp] = seat
        frame = render_markers({m: seat @ t for m, t in bundle.items()}, camera, (480, 640), 0.07)
        cv2.imwrite(str(root / "v" / "images_top" / f"{stamp}.png"), frame)
    (root / "v" / "imu.csv").write_text("timestamp,gyro_x,gyro_y\n0.0,0.1,0.2\n0.5,0.3,0.4\n")
    manifest = json.loads((root / "dataset.json").read_text())
    (root / "dataset.json").write_text(json.dumps({**manifest, "marker_length_m": 0.07, "marker_dictionary": "DICT_4X4_50"}))
    with pytest.raises(DatasetFormatError, match="field 'intrinsics': is required with marker_length_m, marker_dictionary"):
        load_dataset(root)
    intrinsics = {"top": {"matrix": [800.0, 800.0, 320.0, 240.0], "distortion": [0, 0, 0, 0, 0]}}
    (root / "dataset.json").write_text(json.dumps({**manifest, "marker_length_m": 0.07,
                                                   "marker_dictionary": "DICT_4X4_50", "intrinsics": intrinsics}))
    dataset = load_dataset(root)
    video = dataset.videos[0]
    assert sorted(set(video.markers["top"].marker.tolist())) == [3, 4, 5]
    np.testing.assert_array_equal(video.imu["gyro_y"], [0.2, 0.4])
    times, observations = dataset.part_observations(video)
    np.testing.assert_allclose(times, [0.0, 0.5, 1.0])
    for t, stamp in enumerate(times):
        estimate = observations.poses[t, chair.part_index["seat"]]
        assert np.linalg.norm(estimate[:3, 3] - truth[stamp][:3, 3]) < 0.01
        assert np.degrees(np.linalg.norm(se3_log(invert(truth[stamp]) @ estimate)[:3])) < 2.0
    (root / "dataset.json").write_text(json.dumps({**manifest, "marker_length_m": 0.07, "marker_dictionary": "DICT_4X4_50",
                                                   "intrinsics": {"side": intrinsics["top"]}}))
    with pytest.raises(DatasetFormatError, match="field 'intrinsics.side': unknown camera; cameras: top"):
        load_dataset(root)
