"""The on-disk dataset format: a manifest, one folder per video, marker-pose tables, labels,
and optional RGB-D frames, per-part IMU tables and keyframes. This module is the format's
reference and its loader and writer; the manifest's reader is :mod:`factorasm.data.format.manifest`,
the streams' readers and writers :mod:`factorasm.data.format.streams`, the numeric tables
:mod:`factorasm.data.format.tables`, and the part poses fused from the markers
:mod:`factorasm.data.sensing.part_poses`.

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

**RGB-D** (``rgbd``, :class:`~factorasm.data.format.manifest.RGBDSettings`): ``camera`` is a key of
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

**IMUs** (``imu``, :class:`~factorasm.data.format.manifest.ImuSettings`): ``rate_hz`` (> 0) and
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
``T_camera_marker`` of one detection; rows are in non-decreasing time. ``model`` is a
model file's path, relative to the manifest unless absolute, or a shipped model's name
(``ikea_chair``); the file must exist. ``load_dataset(root, model=...)`` replaces it by another
model describing the same assembly (the same parts, contacts and rules: e.g. a copy with other
``[factors]`` tables). Every problem raises
:class:`~factorasm.errors.DatasetFormatError` (or :class:`~factorasm.errors.LabelFormatError`
for ``labels.csv``) naming the file, the line and the field.
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from factorasm.assembly import AssemblyModel
from factorasm.assembly.labels import LabelRow, read_labels, write_labels
from factorasm.assembly.modelfile import BUILTIN_MODELS
from factorasm.data.format.manifest import (
    FORMAT,
    MANIFEST_KEYS,
    OPTIONAL_KEYS,
    STREAM_KEYS,
    Detection,
    ImuSettings,
    ManifestReader,
    RGBDSettings,
    dataset_model,
    detection_settings,
    imu_settings,
    read_bundles,
    rgbd_settings,
)
from factorasm.data.format.observations import PoseObservations
from factorasm.data.format.streams import (
    ImuTable,
    Keyframe,
    MarkerTable,
    RGBDFrames,
    VideoStreams,
    read_imus,
    read_keyframes,
    read_markers,
    read_rgbd,
    write_markers,
    write_streams,
)
from factorasm.data.format.tables import read_table
from factorasm.data.sensing.markers import detect_bundle_poses
from factorasm.data.sensing.part_poses import part_observations
from factorasm.errors import DatasetFormatError, LabelFormatError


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
        """The frame times (T,) of a video (every distinct detection time) and the fused poses of
        the model's parts there (:func:`factorasm.data.sensing.part_poses.part_observations`:
        each detection is one estimate ``T_world_camera T_camera_marker inv(T_part_marker)``;
        with ``resolve_marker_flips`` planar-marker flips are resolved first; estimates more than
        ``outlier_m`` or ``outlier_deg`` from the frame's medoid estimate are dropped, ``None``:
        keep all)."""
        return part_observations(self.model.part_names, self.cameras, self.bundles, video.markers,
                                 outlier_m, outlier_deg, resolve_marker_flips)


# --------------------------------------------------------------------------------- loading
def load_dataset(root: str | Path, model: str | Path | AssemblyModel | None = None) -> Dataset:
    """Read and validate a dataset folder (see the module docstring). ``model`` (a model file,
    a shipped model's name, or a loaded model) replaces the manifest's, whose file must exist
    all the same and describe the same assembly."""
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
    reader = ManifestReader(manifest_path)
    reader.keys(manifest, MANIFEST_KEYS + OPTIONAL_KEYS + STREAM_KEYS, MANIFEST_KEYS)
    if manifest["format"] != FORMAT:
        raise reader.fail("format", f"unsupported format {manifest['format']!r}; this reader reads {FORMAT!r}")
    name = reader.string(manifest["name"], "name")
    named = reader.string(manifest["model"], "model")
    model, model_path = dataset_model(reader, root, named, model)
    rate = reader.positive(manifest["frame_rate_hz"], "frame_rate_hz")
    cameras = {reader.string(c, "cameras"): reader.pose(p, f"cameras.{c}") for c, p in reader.table(manifest["cameras"], "cameras").items()}
    if not cameras:
        raise reader.fail("cameras", "must name at least one camera")
    bundles = read_bundles(reader, manifest["markers"], model)
    videos = reader.names(manifest["videos"], "videos", "folder names")
    dataset = Dataset(root, name, model, model_path, rate, cameras, bundles,
                      detection=detection_settings(reader, manifest, cameras),
                      rgbd=rgbd_settings(reader, manifest, cameras), imu=imu_settings(reader, manifest, model))
    return dataset, list(videos)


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
