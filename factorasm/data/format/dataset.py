"""The on-disk dataset format: a manifest, one folder per video, marker-pose tables, labels,
and optional RGB-D frames, per-part IMU tables and keyframes (:mod:`factorasm.data.format.streams`).

::

    DATASET/
      dataset.json            the manifest (below)
      VIDEO/                  one folder per video, named in the manifest
        markers_CAMERA.csv    one per camera: timestamp,marker,x,y,z,qx,qy,qz,qw
        labels.csv            optional: start,end,action,object,target,contacts (the paper's
                              format); a video without it is unlabelled (``Video.labelled``)
        imu.csv               optional: timestamp and numeric columns of any name
        images_CAMERA/        optional, where there is no markers_CAMERA.csv: frames named
                              by their timestamp (12.5.png); markers are detected at load time
        frames.csv            optional, needs "rgbd": frame,timestamp of the stored RGB-D frames
        rgb/FRAME.png         one per frames.csv row: 8-bit RGB, width x height
        depth/FRAME.png       one per frames.csv row: 16-bit greyscale depth counts, width x height
        imu_PART.csv          optional, needs "imu": timestamp,ax,ay,az,gx,gy,gz of PART's IMU
        keyframes.csv         optional, needs labels.csv and frames.csv: segment,timestamp

``dataset.json``::

    {"format": "factorasm-dataset/1", "name": "...", "model": "path/to/model.toml",
     "frame_rate_hz": 2.0,
     "cameras": {"CAMERA": [x, y, z, qx, qy, qz, qw], ...},       T_world_camera (*)
     "markers": {"PART": {"ID": [x, y, z, qx, qy, qz, qw], ...}},  T_part_marker per marker ({}: none)
     "videos": ["VIDEO", ...],
     "intrinsics": {"CAMERA": {"matrix": [fx, fy, cx, cy], "distortion": [k1, k2, p1, p2, k3]}},
     "marker_length_m": 0.08, "marker_dictionary": "DICT_4X4_50",  these three: for images
     "rgbd": {"camera": "CAMERA", "width": 320, "height": 240,     optional: the RGB-D camera
              "matrix": [fx, fy, cx, cy], "distortion": [k1, k2, p1, p2, k3],
              "depth_unit_m": 0.001, "rate_hz": 30.0},
     "imu": {"rate_hz": 50.0, "parts": ["PART", ...]}}             optional: the parts with an IMU

(*) For a moving rig of cameras (the paper's head-mounted pair) give ``T_rig_camera``: part
poses then come out in the rig's frame, which is all the factors need (they compare relative
poses, under a uniform prior on where a free body is).

**RGB-D** (``rgbd``, :class:`~factorasm.data.format.streams.RGBDSettings`): ``camera`` is a key of
``cameras`` (its pose is the RGB-D camera's ``T_world_camera``); ``width`` and ``height`` are
positive integers (pixels); ``matrix`` and ``distortion`` are as in ``intrinsics`` (no
``distortion``: zeros); ``depth_unit_m`` (> 0) is one depth count in metres, and a count of 0 is
no reading; ``rate_hz`` (> 0) is the sensor's rate (the stored frames may be a subset). A video
without ``frames.csv`` has no RGB-D (``Video.rgbd`` is ``None``). In ``frames.csv``, ``frame``
is an integer id >= 0, strictly increasing, and ``timestamp`` the receive time, non-decreasing.
Each row's ``rgb/FRAME.png`` (8-bit RGB: PNG colour type 2) and ``depth/FRAME.png`` (16-bit
greyscale: colour type 0), FRAME the id zero-padded to 6 digits (``rgb/000012.png``), must
exist, ``width`` x ``height``; a PNG in ``rgb/`` or ``depth/`` that ``frames.csv`` does not list
is an error. Loading reads each PNG's IHDR header only; images are decoded on demand
(:class:`~factorasm.data.format.streams.RGBDFrames`).

**IMUs** (``imu``, :class:`~factorasm.data.format.streams.ImuSettings`): ``rate_hz`` (> 0) and
``parts``, distinct parts of the model. ``imu_PART.csv`` holds one IMU's rows in non-decreasing
receive time: ``ax, ay, az`` the accelerometer's specific force in the part's body frame
(m/s^2), ``gx, gy, gz`` the gyroscope's angular rate in the body frame (rad/s), all finite.
PART must be one of ``imu.parts``; a listed part without a file (a dead sensor) is allowed and
is then not a key of ``Video.imus``.

**Keyframes** (:class:`~factorasm.data.format.streams.Keyframe`): a labelled video's assembly-state
segments lie between its actions (the rows of one ``start, end`` are one action) in time order:
segment ``k`` runs from the end of action ``k - 1`` (0 s for ``k = 0``) to the start of action
``k``, the last (``k`` = the number of actions) to the last stored frame
(:func:`~factorasm.data.format.streams.state_segments`). A ``keyframes.csv`` row, in non-decreasing
time, names a segment (an integer in 0..number of actions; one row at most for each) and a
frame that shows it: a ``timestamp`` of ``frames.csv`` (compared exactly: write both as the
``repr`` of one float) within the segment's bounds, inclusive.

Units are metres and seconds; quaternions are (x, y, z, w), as ALVAR and scipy write them,
and must have unit norm within 1e-3 (they are then normalised). A marker row is the pose
``T_camera_marker`` of one detection; rows are in non-decreasing time. The model path is
relative to the manifest unless absolute; ``load_dataset(root, model=...)`` overrides it (a
copied dataset whose manifest names a model that is not there). Every problem raises
:class:`~factorasm.errors.DatasetFormatError` (or :class:`~factorasm.errors.LabelFormatError`
for ``labels.csv``) naming the file, the line and the field.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from factorasm.assembly import AssemblyModel, load_model
from factorasm.assembly.labels import LabelRow, read_labels, write_labels
from factorasm.assembly.modelfile import BUILTIN_MODELS, builtin_model_names, resolve_model_path
from factorasm.data.sensing.markers import DICTIONARIES, detect_bundle_poses
from factorasm.data.format.observations import PoseObservations
from factorasm.data.format.streams import (
    QUATERNION_TOLERANCE,
    ImuSettings,
    ImuTable,
    Keyframe,
    MarkerTable,
    RGBDFrames,
    RGBDSettings,
    VideoStreams,
    imu_settings,
    poses_from_values,
    read_imus,
    read_keyframes,
    read_markers,
    read_rgbd,
    read_table,
    rgbd_settings,
    write_markers,
    write_streams,
)
from factorasm.errors import DatasetFormatError, LabelFormatError
from factorasm.geometry.ambiguity import planar_pose_alternative, resolve_flips
from factorasm.geometry.fusion import fuse_pose_estimates
from factorasm.geometry.lie import inverse

FORMAT = "factorasm-dataset/1"
MANIFEST_KEYS = ("format", "name", "model", "frame_rate_hz", "cameras", "markers", "videos")
OPTIONAL_KEYS = ("intrinsics", "marker_length_m", "marker_dictionary")
STREAM_KEYS = ("rgbd", "imu")


@dataclass(frozen=True)
class Video:
    """One recording: its marker tables per camera, its label rows (none when ``labelled`` is
    false: the video has no ``labels.csv``), optional IMU columns (``imu.csv``), RGB-D frames,
    per-part IMU tables (a part whose IMU has no file is not a key) and keyframes."""

    name: str
    folder: Path
    markers: dict[str, MarkerTable]
    labels: list[LabelRow]
    imu: dict[str, NDArray[np.float64]] | None = None
    labelled: bool = True
    rgbd: RGBDFrames | None = None
    imus: dict[str, ImuTable] = field(default_factory=dict)
    keyframes: tuple[Keyframe, ...] = ()


@dataclass(frozen=True)
class Detection:
    """What marker detection in image streams needs: per camera ``(K (3, 3), distortion (5,))``,
    the marker side (m) and the ArUco dictionary name."""

    intrinsics: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]
    marker_length_m: float
    dictionary: str


@dataclass(frozen=True)
class Dataset:
    """A loaded, validated dataset (see the module docstring for the files); ``rgbd`` and ``imu``
    are the manifest's stream settings (``None`` where it has none)."""

    root: Path
    name: str
    model: AssemblyModel
    model_path: Path
    frame_rate_hz: float
    cameras: dict[str, NDArray[np.float64]]
    bundles: dict[str, dict[int, NDArray[np.float64]]]
    videos: list[Video] = field(default_factory=list)
    detection: Detection | None = None
    rgbd: RGBDSettings | None = None
    imu: ImuSettings | None = None

    def part_observations(self, video: Video, outlier_m: float | None = 0.05, outlier_deg: float | None = 15.0,
                          resolve_marker_flips: bool = True) -> tuple[NDArray[np.float64], PoseObservations]:
        """The frame times (T,) of a video (every distinct detection time) and the fused part
        poses there: each detection of a part's marker, in any camera, is one estimate
        ``T_world_camera T_camera_marker inv(T_part_marker)`` (:mod:`factorasm.geometry.fusion`).
        With ``resolve_marker_flips``, each estimate first takes whichever of the marker's two
        planar solutions agrees with the part's other markers, or else keeps the part's track
        smoothest over the frames before and after (:mod:`factorasm.geometry.ambiguity`). Estimates more than ``outlier_m`` or
        ``outlier_deg`` from the frame's medoid estimate of that part are then dropped
        (``None``: keep all)."""
        owner = {marker: part for part, markers in self.bundles.items() for marker in markers}
        parts = list(self.model.part_names)
        times = np.unique(np.concatenate([t.timestamp for t in video.markers.values()] or [np.zeros(0)]))
        per_part: list[list[tuple[int, NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]]] = [[] for _ in parts]
        for camera, table in video.markers.items():
            frame = np.searchsorted(times, table.timestamp)
            for marker in np.unique(table.marker):
                rows = table.marker == marker
                part = owner[int(marker)]
                to_part = inverse(self.bundles[part][int(marker)])
                estimate = self.cameras[camera] @ table.poses[rows] @ to_part
                alternative = self.cameras[camera] @ planar_pose_alternative(table.poses[rows]) @ to_part
                per_part[parts.index(part)].append((int(marker), frame[rows], estimate, alternative))
        poses = np.tile(np.eye(4), (len(times), len(parts), 1, 1))
        observed = np.zeros((len(times), len(parts)), dtype=bool)
        for k, estimates in enumerate(per_part):
            if not estimates:
                continue
            slots = np.zeros(len(times), dtype=np.intp)
            width = max(np.bincount(f, minlength=len(times)).max() for _, f, _, _ in estimates) * len(estimates)
            stacked = np.tile(np.eye(4), (len(times), width, 1, 1))
            mirrored = stacked.copy()
            valid = np.zeros((len(times), width), dtype=bool)
            source = np.full((len(times), width), -1, dtype=np.int64)
            for marker, frames, estimate, alternative in estimates:
                for f, pose, other in zip(frames, estimate, alternative):
                    stacked[f, slots[f]], mirrored[f, slots[f]], valid[f, slots[f]] = pose, other, True
                    source[f, slots[f]] = marker
                    slots[f] += 1
            if resolve_marker_flips:
                flipped = resolve_flips(stacked, mirrored, valid, source)
                stacked[flipped] = mirrored[flipped]
            fused = fuse_pose_estimates(stacked, valid, outlier_m=outlier_m, outlier_deg=outlier_deg)
            poses[:, k], observed[:, k] = fused.poses, fused.observed
        return times, PoseObservations.create(parts, poses, observed)


# --------------------------------------------------------------------------------- loading
def load_dataset(root: str | Path, model: str | Path | AssemblyModel | None = None) -> Dataset:
    """Read and validate a dataset folder (see the module docstring). ``model`` (a model file,
    a shipped model's name, or a loaded model) replaces the manifest's."""
    dataset, videos = read_manifest(root, model)
    dataset.videos.extend(_load_video(dataset, dataset.root / video, video) for video in videos)
    return dataset


def read_manifest(root: str | Path, model: str | Path | AssemblyModel | None = None) -> tuple[Dataset, list[str]]:
    """The dataset of ``root/dataset.json`` with no video loaded yet, and the manifest's video
    names (for readers that need only some files of each video, e.g. statistics over labels)."""
    root = Path(root)
    manifest_path = root / "dataset.json"
    try:
        manifest = json.loads(manifest_path.read_text())
    except FileNotFoundError:
        raise DatasetFormatError(manifest_path, 0, "(file)", "no such file") from None
    except json.JSONDecodeError as error:
        raise DatasetFormatError(manifest_path, error.lineno, "(syntax)", error.msg) from None
    reader = _Manifest(manifest_path)
    reader.keys(manifest, MANIFEST_KEYS + OPTIONAL_KEYS + STREAM_KEYS, MANIFEST_KEYS)
    if manifest["format"] != FORMAT:
        raise reader.fail("format", f"unsupported format {manifest['format']!r}; this reader reads {FORMAT!r}")
    name = reader.string(manifest["name"], "name")
    named = reader.string(manifest["model"], "model")
    model, model_path = _dataset_model(reader, root, named, model)
    rate = reader.positive(manifest["frame_rate_hz"], "frame_rate_hz")
    cameras = {reader.string(c, "cameras"): reader.pose(p, f"cameras.{c}") for c, p in reader.table(manifest["cameras"], "cameras").items()}
    if not cameras:
        raise reader.fail("cameras", "must name at least one camera")
    bundles = _bundles(reader, manifest["markers"], model)
    videos = reader.names(manifest["videos"], "videos", "folder names")
    dataset = Dataset(root, name, model, model_path, rate, cameras, bundles, detection=_detection(reader, manifest, cameras),
                      rgbd=rgbd_settings(reader, manifest, cameras), imu=imu_settings(reader, manifest, model))
    return dataset, list(videos)


def _dataset_model(reader: _Manifest, root: Path, named: str,
                   given: str | Path | AssemblyModel | None) -> tuple[AssemblyModel, Path]:
    """The model and its file: ``given`` where there is one (it must describe the same
    assembly as the manifest's model, where that one is found), else the manifest's."""
    manifest_path = _manifest_model_path(root, named)
    if given is None:
        if manifest_path is None:
            raise reader.fail("model", f"names {named!r}: there is no file {(root / named).resolve()} and no shipped "
                                       f"model of that name (shipped: {', '.join(builtin_model_names())}); pass the "
                                       f"model file (load_dataset(root, model=...), or the MODEL argument of the command)")
        return load_model(manifest_path), manifest_path
    if isinstance(given, AssemblyModel):
        model, given_path = given, manifest_path or Path(given.source or named)
    else:
        given_path = resolve_model_path(given)
        model = load_model(given_path)
    if manifest_path is not None and load_model(manifest_path).fingerprint != model.fingerprint:
        raise reader.fail("model", f"names {manifest_path}, which describes another assembly than the model given "
                                   f"({given_path}): parts, contacts or rules differ")
    return model, given_path


def _manifest_model_path(root: Path, named: str) -> Path | None:
    """The manifest's model file: a path relative to the manifest (or absolute), else a
    shipped model of that name; ``None`` where neither exists."""
    path = Path(named)
    candidate = path if path.is_absolute() else (root / path).resolve()
    if candidate.is_file():
        return candidate
    shipped = BUILTIN_MODELS / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    return shipped if path.parent == Path(".") and shipped.is_file() else None


class _Manifest:
    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, problem: str) -> DatasetFormatError:
        return DatasetFormatError(self.path, 0, key, problem)

    def keys(self, value: Any, valid: Sequence[str], required: Sequence[str], prefix: str = "") -> Mapping[str, Any]:
        """``value`` as an object of ``valid`` keys, all ``required`` ones given; ``prefix`` is its
        key and a dot (``"rgbd."``), none for the manifest itself."""
        table = self.table(value, prefix.rstrip(".") or "(top)")
        for key in table:
            if key not in valid:
                raise self.fail(prefix + key, f"unknown key; valid keys: {', '.join(valid)}")
        for key in required:
            if key not in table:
                raise self.fail(prefix + key, "is required")
        return table

    def names(self, value: Any, key: str, what: str) -> list[str]:
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value) or len(set(value)) != len(value):
            raise self.fail(key, f"must be a list of distinct {what}, got {value!r}")
        return value

    def positive(self, value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise self.fail(key, f"must be a number > 0, got {value!r}")
        return float(value)

    def positive_int(self, value: Any, key: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise self.fail(key, f"must be a positive integer, got {value!r}")
        return value

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a non-empty string, got {value!r}")
        return value

    def table(self, value: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, f"must be an object, got {type(value).__name__}")
        return value

    def pose(self, value: Any, key: str) -> NDArray[np.float64]:
        if not (isinstance(value, list) and len(value) == 7 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
            raise self.fail(key, f"must be [x, y, z, qx, qy, qz, qw] (7 finite numbers), got {value!r}")
        pose = poses_from_values(np.asarray([value], dtype=np.float64))
        if pose is None:
            raise self.fail(key, f"quaternion norm is not 1 (within {QUATERNION_TOLERANCE})")
        return pose[0]

    def intrinsics(self, value: Any, key: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``K`` (3, 3) and the distortion (5,) of ``{"matrix": [fx, fy, cx, cy], "distortion":
        [k1, k2, p1, p2, k3]}`` (no ``distortion``: zeros)."""
        table = self.table(value, key)
        matrix, distortion = table.get("matrix"), table.get("distortion", [0.0] * 5)
        for name, numbers, size in (("matrix", matrix, 4), ("distortion", distortion, 5)):
            if not (isinstance(numbers, list) and len(numbers) == size and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in numbers)):
                raise self.fail(f"{key}.{name}", f"must be {size} finite numbers, got {numbers!r}")
        fx, fy, cx, cy = matrix
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), np.asarray(distortion, dtype=np.float64)


def _detection(reader: _Manifest, manifest: Mapping[str, Any], cameras: Mapping[str, Any]) -> Detection | None:
    """The optional image-detection settings: all of ``intrinsics`` (per camera
    ``{"matrix": [fx, fy, cx, cy], "distortion": [k1, k2, p1, p2, k3]}``), ``marker_length_m``
    and ``marker_dictionary``, or none of them."""
    given = [k for k in OPTIONAL_KEYS if k in manifest]
    if not given:
        return None
    if len(given) != len(OPTIONAL_KEYS):
        missing = sorted(set(OPTIONAL_KEYS) - set(given))
        raise reader.fail(missing[0], f"is required with {', '.join(given)} (image streams need all of {', '.join(OPTIONAL_KEYS)})")
    intrinsics = {}
    for camera, value in reader.table(manifest["intrinsics"], "intrinsics").items():
        key = f"intrinsics.{camera}"
        if camera not in cameras:
            raise reader.fail(key, f"unknown camera; cameras: {', '.join(cameras)}")
        intrinsics[camera] = reader.intrinsics(value, key)
    length = reader.positive(manifest["marker_length_m"], "marker_length_m")
    dictionary = reader.string(manifest["marker_dictionary"], "marker_dictionary")
    if dictionary not in DICTIONARIES:
        raise reader.fail("marker_dictionary", f"unknown dictionary {dictionary!r}; choose one of {', '.join(DICTIONARIES)}")
    return Detection(intrinsics, length, dictionary)


def _bundles(reader: _Manifest, value: Any, model: AssemblyModel) -> dict[str, dict[int, NDArray[np.float64]]]:
    bundles: dict[str, dict[int, NDArray[np.float64]]] = {}
    seen: dict[int, str] = {}
    for part, markers in reader.table(value, "markers").items():
        if part not in model.part_index:
            raise reader.fail(f"markers.{part}", f"unknown part; the model '{model.name}' has {', '.join(model.part_names)}")
        bundle = {}
        for marker, pose in reader.table(markers, f"markers.{part}").items():
            key = f"markers.{part}.{marker}"
            if not marker.isdigit():
                raise reader.fail(key, "marker ids must be non-negative integers")
            if int(marker) in seen:
                raise reader.fail(key, f"marker {marker} is already on part '{seen[int(marker)]}'")
            seen[int(marker)] = part
            bundle[int(marker)] = reader.pose(pose, key)
        bundles[part] = bundle
    return bundles


def _load_video(dataset: Dataset, folder: Path, name: str) -> Video:
    if not folder.is_dir():
        raise DatasetFormatError(dataset.root / "dataset.json", 0, "videos", f"no folder {folder}")
    markers = {}
    owners = {m for bundle in dataset.bundles.values() for m in bundle}
    for camera in dataset.cameras:
        path, images = folder / f"markers_{camera}.csv", folder / f"images_{camera}"
        if path.exists():
            markers[camera] = read_markers(path, owners)
        elif images.is_dir():
            markers[camera] = _markers_from_images(dataset, camera, images)
    unexpected = sorted(p.name for p in folder.glob("markers_*.csv") if p.stem[len("markers_"):] not in dataset.cameras)
    if unexpected:
        raise DatasetFormatError(folder / unexpected[0], 0, "(file)",
                                 f"no camera of that name in the manifest; cameras: {', '.join(dataset.cameras)}")
    labels_path = folder / "labels.csv"
    labelled = labels_path.exists()
    labels = read_labels(labels_path, dataset.model) if labelled else []
    _check_intervals(labels_path, labels)
    imu_path = folder / "imu.csv"
    imu = read_table(imu_path) if imu_path.exists() else None
    rgbd = read_rgbd(folder, dataset.rgbd)
    return Video(name, folder, markers, labels, imu, labelled, rgbd, read_imus(folder, dataset.imu, dataset.model),
                 read_keyframes(folder, labels if labelled else None, rgbd))


def _markers_from_images(dataset: Dataset, camera: str, folder: Path) -> MarkerTable:
    """Detect the markers in ``folder/<timestamp>.png`` (or .jpg): each part's pose is fitted
    to all its markers seen in a frame at once (:func:`~factorasm.data.sensing.markers.detect_bundle_poses`),
    and each of those markers gets the row ``T_camera_part T_part_marker``. Markers on no part
    are ignored (other markers in the scene)."""
    detection = dataset.detection
    if detection is None or camera not in detection.intrinsics:
        raise DatasetFormatError(dataset.root / "dataset.json", 0, f"intrinsics.{camera}",
                                 f"is required to detect markers in {folder}")
    matrix, distortion = detection.intrinsics[camera]
    frames = []
    for path in folder.iterdir():
        if path.suffix.lower() not in (".png", ".jpg", ".jpeg"):
            continue
        try:
            frames.append((float(path.stem), path))
        except ValueError:
            raise DatasetFormatError(path, 0, "(file name)", "image files must be named by their timestamp in seconds, e.g. 12.5.png") from None
    stamps, ids, poses = [], [], []
    for stamp, path in sorted(frames):
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise DatasetFormatError(path, 0, "(file)", "not an image OpenCV can read")
        found = detect_bundle_poses(image, matrix, distortion, detection.marker_length_m, dataset.bundles, detection.dictionary)
        for part, (pose, markers) in sorted(found.items()):
            for marker in markers:
                stamps.append(stamp)
                ids.append(marker)
                poses.append(pose @ dataset.bundles[part][marker])
    order = np.argsort(np.array(stamps), kind="stable")
    return MarkerTable.from_poses(np.array(stamps)[order], np.array(ids, dtype=np.int64)[order],
                                  np.array(poses).reshape(-1, 4, 4)[order])


def _check_intervals(path: Path, rows: Sequence[LabelRow]) -> None:
    """Actions may share an interval (one row per edge) but distinct ones must not overlap."""
    intervals = sorted({(r.start, r.end): r for r in rows}.values(), key=lambda r: (r.start, r.end))
    for previous, current in itertools.pairwise(intervals):
        if current.start < previous.end:
            raise LabelFormatError(path, current.line, "start",
                                   f"[{current.start}, {current.end}] overlaps the action of line {previous.line} "
                                   f"[{previous.start}, {previous.end}]")


# --------------------------------------------------------------------------------- writing
def write_dataset(root: str | Path, name: str, model_path: str | Path, frame_rate_hz: float,
                  cameras: Mapping[str, NDArray[np.float64]], bundles: Mapping[str, Mapping[int, NDArray[np.float64]]],
                  videos: Mapping[str, tuple[Mapping[str, MarkerTable], Sequence[LabelRow] | None]],
                  rgbd: RGBDSettings | None = None, imu: ImuSettings | None = None,
                  streams: Mapping[str, VideoStreams] | None = None) -> Path:
    """Write a dataset folder in the format above and return its root: :func:`write_manifest`,
    then :func:`write_video` for each of ``videos`` (a name to its marker tables per camera and
    its label rows), with its ``streams`` where it has some."""
    root = write_manifest(root, name, model_path, frame_rate_hz, cameras, bundles, list(videos), rgbd, imu)
    for video, (tables, labels) in videos.items():
        write_video(root, video, tables, labels, (streams or {}).get(video))
    return root


def write_manifest(root: str | Path, name: str, model_path: str | Path, frame_rate_hz: float,
                   cameras: Mapping[str, NDArray[np.float64]], bundles: Mapping[str, Mapping[int, NDArray[np.float64]]],
                   videos: Sequence[str], rgbd: RGBDSettings | None = None, imu: ImuSettings | None = None) -> Path:
    """Write ``root/dataset.json`` (creating ``root``) and return ``root``. ``rgbd.T_world_camera``
    is not written: the loader takes ``cameras[rgbd.camera]``."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    # A shipped model by its name (the dataset can move anywhere), else relative to the
    # manifest (the dataset and the model can move together).
    resolved = Path(model_path).resolve()
    shipped = (BUILTIN_MODELS / resolved.name).resolve()
    model_path = resolved.stem if shipped == resolved else os.path.relpath(resolved, root.resolve())
    manifest = {
        "format": FORMAT, "name": name, "model": model_path, "frame_rate_hz": frame_rate_hz,
        "cameras": {c: _row(p) for c, p in cameras.items()},
        "markers": {part: {str(m): _row(p) for m, p in markers.items()} for part, markers in bundles.items()},
        "videos": list(videos),
    }
    for key, settings in (("rgbd", rgbd), ("imu", imu)):
        if settings is not None:
            manifest[key] = settings.manifest_entry()
    (root / "dataset.json").write_text(json.dumps(manifest, indent=1))
    return root


def write_video(root: str | Path, name: str, markers: Mapping[str, MarkerTable], labels: Sequence[LabelRow] | None,
                streams: VideoStreams | None = None) -> Path:
    """Write the folder ``root/name`` of one video and return it: its marker tables per camera,
    its ``labels.csv`` (none where ``labels`` is ``None``: an unlabelled video) and its
    ``streams`` (RGB-D frames one at a time). Floats are written as Python's ``repr`` (the
    shortest string that reads back to the same float), so loading gives back the same arrays."""
    folder = Path(root) / name
    folder.mkdir(parents=True, exist_ok=True)
    write_markers(folder, markers)
    if labels is not None:
        write_labels(folder / "labels.csv", labels)
    if streams is not None:
        write_streams(folder, streams)
    return folder


def _row(pose: NDArray[np.float64]) -> list[float]:
    """``[x, y, z, qx, qy, qz, qw]`` of a (4, 4) pose."""
    return [*map(float, pose[:3, 3]), *map(float, Rotation.from_matrix(pose[:3, :3]).as_quat())]
