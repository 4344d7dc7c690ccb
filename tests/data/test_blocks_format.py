"""The dataset format's RGB-D, IMU and keyframe streams (the paper's block-building recordings):
round trip, lazy decoding, and every validation error naming the file and the field or line."""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from factorasm.assembly.labels import parse_paper_label
from factorasm.data.format.dataset import load_dataset, write_dataset, write_manifest, write_video
from factorasm.data.format.manifest import ImuSettings, RGBDSettings
from factorasm.data.format.streams import ImuTable, Keyframe, RGBDFrame, VideoStreams, state_segments
from factorasm.errors import DatasetFormatError
from factorasm.geometry.lie import se3_exp
from tests.conftest import ROOT

MODEL = ROOT / "models" / "duplo_blocks.toml"
WIDTH, HEIGHT = 16, 12
IMU_PARTS = ("red_2x2", "blue_2x4", "green_2x2")
BUILD = ("connect(red_2x2, blue_2x4, stud_1-anti_stud_1)", "connect(green_2x2, red_2x2, anti_stud_1-stud_3)")
TIMES = [k * 0.5 + 1 / 7 for k in range(10)]  # not short decimals: the text must carry every bit
SETTINGS = RGBDSettings("overhead", WIDTH, HEIGHT, np.array([[20.0, 0.0, 8.0], [0.0, 20.0, 6.0], [0.0, 0.0, 1.0]]),
                        np.array([0.01, -0.002, 0.0, 0.0, 0.0]), 0.001, 30.0, np.eye(4))


def labels():
    """Two actions, over [1.0, 1.5] and [3.0, 3.5] s: state segments [0, 1], [1.5, 3], [3.5, last frame]."""
    return [parse_paper_label(text, start=1.0 + 2 * i, end=1.5 + 2 * i) for i, text in enumerate(BUILD)]


def recording(rng, parts):
    frames = []
    for k, stamp in enumerate(TIMES):
        depth = rng.integers(0, 4000, (HEIGHT, WIDTH), dtype=np.uint16)
        depth[0, 0] = 0  # no reading
        frames.append(RGBDFrame(3 * k, stamp, rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8), depth))
    imus = {}
    for part in parts:
        stamp = np.sort(rng.uniform(0.0, 5.0, 20))
        imus[part] = ImuTable(stamp, rng.normal(size=(20, 3)) + [0.0, 0.0, 9.81], rng.normal(size=(20, 3)))
    keyframes = (Keyframe(0, TIMES[1]), Keyframe(1, TIMES[3]), Keyframe(2, TIMES[9]))  # the last one on a bound
    return frames, imus, keyframes


@pytest.fixture()
def blocks(tmp_path):
    """Two videos of an overhead RGB-D camera and block IMUs, no markers; in the second the IMU of
    green_2x2 is dead (no file). RGB-D frames are handed to the writer as generators."""
    rng = np.random.default_rng(0)
    cameras = {"overhead": se3_exp(rng.normal(size=6))}
    expected = {"build_a": recording(rng, IMU_PARTS), "build_b": recording(rng, IMU_PARTS[:2])}
    streams = {name: VideoStreams(iter(frames), imus, keyframes) for name, (frames, imus, keyframes) in expected.items()}
    root = write_dataset(tmp_path / "blocks", "blocks_test", MODEL, 30.0, cameras, {},
                         {name: ({}, labels()) for name in expected}, rgbd=SETTINGS,
                         imu=ImuSettings(50.0, IMU_PARTS), streams=streams)
    return root, cameras, expected


def test_written_tables_end_their_lines_with_a_newline_only(blocks, tmp_path):
    """Every stream table the format writes ends its lines with ``\\n`` (``csv.writer`` would write
    ``\\r\\n``): marker tables, frames.csv, the IMU tables and keyframes.csv."""
    from factorasm.data.format.streams import MarkerTable, write_markers

    root, _, _ = blocks
    poses = np.tile(np.eye(4), (2, 1, 1))
    write_markers(tmp_path, {"top": MarkerTable.from_poses(np.array([0.5, 1.0]), np.array([1, 2]), poses)})
    written = [*root.glob("*/frames.csv"), *root.glob("*/imu_*.csv"), *root.glob("*/keyframes.csv"),
               tmp_path / "markers_top.csv"]
    assert len(written) == 2 + 5 + 2 + 1
    for path in written:
        text = path.read_bytes()
        assert b"\r" not in text and text.endswith(b"\n") and text.count(b"\n") == len(text.splitlines()) > 1, path


def assert_same_recording(video, frames, imus, keyframes):
    assert len(video.rgbd) == len(frames)
    np.testing.assert_array_equal(video.rgbd.frames, [f.frame for f in frames])
    np.testing.assert_array_equal(video.rgbd.timestamps, [f.timestamp for f in frames])
    assert video.rgbd.frames.dtype == np.int64 and video.rgbd.timestamps.dtype == np.float64
    for i, frame in enumerate(frames):
        rgb, depth = video.rgbd.rgb(i), video.rgbd.depth(i)
        assert rgb.dtype == np.uint8 and depth.dtype == np.uint16
        np.testing.assert_array_equal(rgb, frame.rgb)
        np.testing.assert_array_equal(depth, frame.depth)
        np.testing.assert_array_equal(video.rgbd.depth_m(i), frame.depth * 0.001)
        assert video.rgbd.depth_m(i)[0, 0] == 0.0  # no reading stays 0
    assert list(video.imus) == sorted(imus)
    for part, table in imus.items():
        for name in ("timestamp", "accel", "gyro"):
            np.testing.assert_array_equal(getattr(video.imus[part], name), getattr(table, name))
    assert video.keyframes == keyframes


def test_round_trip_gives_identical_frames_imus_labels_and_keyframes(blocks):
    root, cameras, expected = blocks
    dataset = load_dataset(root)
    assert dataset.bundles == {} and dataset.imu == ImuSettings(50.0, IMU_PARTS)
    assert (dataset.rgbd.camera, dataset.rgbd.width, dataset.rgbd.height) == ("overhead", WIDTH, HEIGHT)
    np.testing.assert_array_equal(dataset.rgbd.K, SETTINGS.K)
    np.testing.assert_array_equal(dataset.rgbd.distortion, SETTINGS.distortion)
    assert (dataset.rgbd.depth_unit_m, dataset.rgbd.rate_hz) == (0.001, 30.0)
    np.testing.assert_allclose(dataset.rgbd.T_world_camera, cameras["overhead"], atol=1e-12)
    for video in dataset.videos:
        assert video.markers == {} and [dataclasses.replace(r, line=0) for r in video.labels] == labels()
        assert_same_recording(video, *expected[video.name])
    assert state_segments(dataset.videos[0].labels, TIMES[-1]) == [(0.0, 1.0), (1.5, 3.0), (3.5, TIMES[-1])]


def test_a_loaded_dataset_is_written_again_one_video_at_a_time(blocks, tmp_path):
    root, _, expected = blocks
    dataset = load_dataset(root)
    copy = write_manifest(tmp_path / "copy", dataset.name, dataset.model_path, dataset.frame_rate_hz, dataset.cameras,
                          {}, [v.name for v in dataset.videos], dataset.rgbd, dataset.imu)
    for video in dataset.videos:  # the frames are decoded one at a time on the way
        write_video(copy, video.name, {}, video.labels, VideoStreams(video.rgbd, video.imus, video.keyframes))
    for video in load_dataset(copy).videos:
        assert_same_recording(video, *expected[video.name])


def remove(folder: Path, *names: str) -> None:
    for name in names:
        if (folder / name).is_dir():
            shutil.rmtree(folder / name)
        else:
            (folder / name).unlink()


def test_a_video_may_lack_any_stream(blocks):
    root, _, _ = blocks
    remove(root / "build_b", "keyframes.csv", "frames.csv", "rgb", "depth", "imu_red_2x2.csv", "imu_blue_2x4.csv", "labels.csv")
    video = load_dataset(root).videos[1]
    assert video.rgbd is None and video.imus == {} and video.keyframes == () and not video.labelled


def test_an_image_that_does_not_decode_as_its_header_says_fails_when_decoded(blocks):
    root, _, _ = blocks
    path = root / "build_a" / "depth" / "000003.png"
    path.write_bytes(path.read_bytes()[:40])  # the header survives
    video = load_dataset(root).videos[0]
    video.rgbd.rgb(1)
    with pytest.raises(DatasetFormatError, match=r"depth/000003.png, field '\(file\)': not a PNG that OpenCV can read"):
        video.rgbd.depth(1)


def rewrite(path: Path, transform: Callable[[str], str]) -> None:
    path.write_text(transform(path.read_text()))


def png(path: Path, image: np.ndarray) -> None:
    assert cv2.imwrite(str(path), image)


def edit_manifest(**changes) -> Callable[[Path], None]:
    def edit(root: Path) -> None:
        manifest = json.loads((root / "dataset.json").read_text())
        for key, value in changes.items():
            section, _, field = key.partition("__")
            if field:
                manifest[section][field] = value
            elif value is None:
                del manifest[section]
            else:
                manifest[section] = value
        (root / "dataset.json").write_text(json.dumps(manifest))
    return edit


def keyframes(text: str) -> Callable[[Path], None]:
    return lambda root: (root / "build_a" / "keyframes.csv").write_text("segment,timestamp\n" + text)


def swap_lines(lines: list[str]) -> str:
    return "\n".join([lines[0], lines[2], lines[1], *lines[3:]])


def set_field(path: Path, line: int, column: int, text: str) -> None:
    lines = path.read_text().splitlines()
    fields = lines[line - 1].split(",")
    fields[column] = text
    lines[line - 1] = ",".join(fields)
    path.write_text("\n".join(lines))


def _blank_then_swap(lines: list[str]) -> list[str]:
    """Two blank lines after the header, then rows 2 and 3 swapped (the second row, line 5 of
    the file, goes back in time)."""
    return [lines[0], "", "", lines[2], lines[1], *lines[3:]]


A = "build_a"
BAD_INPUTS = {
    "depth of 8 bits": (lambda r: png(r / A / "depth/000003.png", np.zeros((HEIGHT, WIDTH), np.uint8)),
                        r"depth/000003.png, field 'bit depth': is 8; depth/ images must be 16-bit greyscale \(colour type 0\)"),
    "depth of the wrong size": (lambda r: png(r / A / "depth/000003.png", np.zeros((HEIGHT + 1, WIDTH), np.uint16)),
                                r"depth/000003.png, field 'size': is 16x13 pixels; the manifest's rgbd width x height is 16x12"),
    "greyscale rgb": (lambda r: png(r / A / "rgb/000003.png", np.zeros((HEIGHT, WIDTH), np.uint8)),
                      r"rgb/000003.png, field 'colour type': is 0 \(greyscale\); rgb/ images must be 8-bit RGB \(colour type 2\)"),
    "rgba rgb": (lambda r: png(r / A / "rgb/000003.png", np.zeros((HEIGHT, WIDTH, 4), np.uint8)),
                 r"rgb/000003.png, field 'colour type': is 6 \(RGB with alpha\)"),
    "not a png": (lambda r: (r / A / "rgb/000003.png").write_text("hello"), r"rgb/000003.png, field '\(file\)': not a PNG file"),
    "listed frame without its PNG": (lambda r: (r / A / "rgb/000006.png").unlink(),
                                     r"rgb/000006.png, field '\(file\)': no such file; frames.csv lists frame 6"),
    "unlisted PNG": (lambda r: shutil.copy(r / A / "depth/000003.png", r / A / "depth/000004.png"),
                     r"depth/000004.png, field '\(file\)': an unlisted frame: frames.csv does not list it"),
    "PNGs without frames.csv": (lambda r: (r / A / "frames.csv").unlink(),
                                r"rgb/000000.png, field '\(file\)': an unlisted frame: there is no frames.csv"),
    "frame ids not increasing": (lambda r: set_field(r / A / "frames.csv", 3, 0, "0"),
                                 r"frames.csv, line 3, field 'frame': must strictly increase; 0 then 0"),
    "frame times repeated": (lambda r: set_field(r / A / "frames.csv", 3, 1, (r / A / "frames.csv").read_text()
                                                 .splitlines()[1].split(",")[1]),
                             r"frames.csv, line 3, field 'timestamp': must strictly increase"),
    "a column twice": (lambda r: rewrite(r / A / "imu_red_2x2.csv", lambda t: t.replace("gz", "gy", 1)),
                       r"imu_red_2x2.csv, line 1, field 'header': column 'gy' appears more than once"),
    "lines counted past blank ones": (lambda r: rewrite(r / A / "imu_red_2x2.csv",
                                                        lambda t: "\n".join(_blank_then_swap(t.splitlines()))),
                                      r"imu_red_2x2.csv, line 5, field 'timestamp': time goes back"),
    "frame id not an integer": (lambda r: set_field(r / A / "frames.csv", 3, 0, "3.5"),
                                r"frames.csv, line 3, field 'frame': must be an integer >= 0, got 3.5"),
    "frames without rgbd in the manifest": (edit_manifest(rgbd=None),
                                            r"frames.csv, field '\(file\)': RGB-D frames, but the manifest has no \"rgbd\" key"),
    "IMU rows out of time order": (lambda r: rewrite(r / A / "imu_red_2x2.csv", lambda t: swap_lines(t.splitlines())),
                                   r"imu_red_2x2.csv, line 3, field 'timestamp': time goes back"),
    "IMU value not finite": (lambda r: set_field(r / A / "imu_red_2x2.csv", 2, 1, "nan"),
                             r"imu_red_2x2.csv, line 2, field 'ax': must be finite, got 'nan"),
    "IMU of an unknown block": (lambda r: shutil.copy(r / A / "imu_red_2x2.csv", r / A / "imu_purple_2x2.csv"),
                                r"imu_purple_2x2.csv, field '\(file\)': no part 'purple_2x2' in .*; parts: red_2x2, red_2x4, blue_2x2"),
    "IMU of a part the manifest does not list": (lambda r: shutil.copy(r / A / "imu_red_2x2.csv", r / A / "imu_yellow_2x4.csv"),
                                                 r"imu_yellow_2x4.csv, .*: part 'yellow_2x4' carries no IMU .*; imu.parts: red_2x2, blue_2x4"),
    "IMU table without imu in the manifest": (edit_manifest(imu=None),
                                              r"imu_blue_2x4.csv, field '\(file\)': an IMU table, but the manifest has no \"imu\" key"),
    "keyframe outside its segment": (keyframes(f"0,{TIMES[4]!r}\n"),
                                     rf"keyframes.csv, line 2, field 'timestamp': {TIMES[4]} is outside segment 0, \[0.0, 1.0\] s"),
    "keyframe at no stored frame": (keyframes("1,2.0\n"),
                                    r"keyframes.csv, line 2, field 'timestamp': 2.0 is the time of no frame in frames.csv"),
    "keyframe segment out of range": (keyframes(f"3,{TIMES[9]!r}\n"),
                                      r"keyframes.csv, line 2, field 'segment': must be an integer in 0..2, got 3.0"),
    "two keyframes for a segment": (keyframes(f"1,{TIMES[3]!r}\n1,{TIMES[4]!r}\n"),
                                    r"keyframes.csv, line 3, field 'segment': segment 1 already has a keyframe \(line 2\)"),
    "keyframes in an unlabelled video": (lambda r: (r / A / "labels.csv").unlink(),
                                         r"keyframes.csv, field '\(file\)': keyframes in an unlabelled video"),
    "keyframes without frames": (lambda r: remove(r / A, "rgb", "depth", "frames.csv"),
                                 r"keyframes.csv, field '\(file\)': keyframes need the video's frames.csv"),
    "rgbd camera not in cameras": (edit_manifest(rgbd__camera="side"),
                                   r"dataset.json, field 'rgbd.camera': unknown camera 'side'; cameras: overhead"),
    "rgbd width zero": (edit_manifest(rgbd__width=0), r"dataset.json, field 'rgbd.width': must be a positive integer, got 0"),
    "rgbd width fractional": (edit_manifest(rgbd__width=16.5), r"field 'rgbd.width': must be a positive integer, got 16.5"),
    "rgbd height text": (edit_manifest(rgbd__height="12"), r"field 'rgbd.height': must be a positive integer, got '12'"),
    "rgbd depth unit negative": (edit_manifest(rgbd__depth_unit_m=-1), r"field 'rgbd.depth_unit_m': must be a number > 0"),
    "rgbd matrix short": (edit_manifest(rgbd__matrix=[1, 2, 3]), r"field 'rgbd.matrix': must be 4 finite numbers"),
    "rgbd unknown key": (edit_manifest(rgbd__fps=30), r"field 'rgbd.fps': unknown key; valid keys: camera, width, height"),
    "rgbd missing key": (edit_manifest(rgbd={"camera": "overhead"}), r"field 'rgbd.width': is required"),
    "imu part unknown": (edit_manifest(imu__parts=["red_2x2", "purple_2x2"]),
                         r"field 'imu.parts': unknown part 'purple_2x2'; the model 'duplo_blocks' has red_2x2"),
    "imu parts repeated": (edit_manifest(imu__parts=["red_2x2", "red_2x2"]),
                           r"field 'imu.parts': must be a list of distinct part names"),
    "imu rate missing": (edit_manifest(imu={"parts": []}), r"field 'imu.rate_hz': is required"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_each_bad_input_names_the_file_and_the_field(blocks, case):
    root, _, _ = blocks
    corrupt, pattern = BAD_INPUTS[case]
    corrupt(root)
    with pytest.raises(DatasetFormatError, match=pattern):
        load_dataset(root)


RGB, DEPTH = np.zeros((HEIGHT, WIDTH, 3), np.uint8), np.zeros((HEIGHT, WIDTH), np.uint16)


@pytest.mark.parametrize(("frame", "pattern"), [
    (RGBDFrame(0, 0.0, RGB, DEPTH.astype(np.uint8)), r"depth/000000.png, field 'depth': must be \(12, 16\) uint16"),
    (RGBDFrame(0, 0.0, RGB[:, :8], DEPTH), r"depth/000000.png, field 'depth': must be \(12, 8\)"),
    (RGBDFrame(0, 0.0, RGB[..., 0], DEPTH), r"rgb/000000.png, field 'rgb': must be \(12, 16, 3\) uint8"),
])
def test_the_writer_refuses_images_of_the_wrong_kind(tmp_path, frame, pattern):
    with pytest.raises(DatasetFormatError, match=pattern):
        write_video(tmp_path, "v", {}, None, VideoStreams(rgbd=[frame]))


@pytest.mark.parametrize("text", [
    "timestamp,ax,ay\n0.5,1.25,-3\n0.75,2e-3,4.0\n",  # plain: numpy's one-pass parser
    "timestamp, ax ,ay\r\n0.5, 1.25 ,-3\r\n0.75,2e-3,4.0\r\n",  # CRLF and spaces
    "timestamp,ax,ay\n0.5,1.25,-3\n\n0.75,2e-3,4.0\n",  # a blank line: the checked reader
    "timestamp,ax,ay\n0.1,0.30000000000000004,1e-310\n",  # the last digits and subnormals
])
def test_the_fast_and_the_checked_table_readers_agree(tmp_path: Path, text: str) -> None:
    from factorasm.data.format.tables import _read_table_checked, read_table

    path = tmp_path / "t.csv"
    path.write_bytes(text.encode())
    fast, checked = read_table(path, ("timestamp",)), _read_table_checked(path, ("timestamp",))
    assert list(fast) == list(checked)
    for name in fast:
        np.testing.assert_array_equal(fast[name], checked[name])
    np.testing.assert_array_equal(fast.lines, checked.lines)
