"""The dataset format's per-video sensor streams: marker tables, and for the paper's
block-building recordings (an overhead RGB-D camera, an IMU in every block) RGB-D frames,
per-part IMU tables and keyframes: their validating readers and their writers. Their settings
(the manifest's ``rgbd`` and ``imu``) are read in :mod:`factorasm.data.format.manifest`, the
numeric tables they are made of in :mod:`factorasm.data.format.tables`. The files and every rule
are described in :mod:`factorasm.data.format.dataset`, the format's reference.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from factorasm.assembly import AssemblyModel
from factorasm.assembly.labels import LabelRow
from factorasm.data.format.manifest import ImuSettings, RGBDSettings
from factorasm.data.format.tables import (
    QUATERNION_TOLERANCE,
    poses_from_values,
    read_table,
    whole_numbers,
    write_rows,
)
from factorasm.errors import DatasetFormatError

FRAME_COLUMNS = ("frame", "timestamp")
IMU_COLUMNS = ("timestamp", "ax", "ay", "az", "gx", "gy", "gz")
KEYFRAME_COLUMNS = ("segment", "timestamp")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
COLOUR_TYPES = {0: "greyscale", 2: "RGB", 3: "palette", 4: "greyscale with alpha", 6: "RGB with alpha"}


@dataclass(frozen=True)
class _PngKind:
    """What the PNGs of one image folder must be."""

    folder: str
    bit_depth: int
    colour_type: int
    channels: int
    dtype: type[np.generic]

    def describe(self) -> str:
        return f"{self.bit_depth}-bit {COLOUR_TYPES[self.colour_type]} (colour type {self.colour_type})"

    def shape(self, size: tuple[int, ...]) -> tuple[int, ...]:
        """The decoded array's shape for an image of ``size`` (height, width)."""
        return (*size, self.channels) if self.channels > 1 else size


RGB_PNG = _PngKind("rgb", 8, 2, 3, np.uint8)
DEPTH_PNG = _PngKind("depth", 16, 0, 1, np.uint16)


# --------------------------------------------------------------------------------- markers
MARKER_COLUMNS = ("timestamp", "marker", "x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass(frozen=True)
class MarkerTable:
    """One camera's detections in file order (non-decreasing time): ``timestamp`` (K,),
    ``marker`` (K,) ids, ``values`` (K, 7) ``x, y, z, qx, qy, qz, qw`` of ``T_camera_marker`` as
    written (so a table written and read back is identical)."""

    timestamp: NDArray[np.float64]
    marker: NDArray[np.int64]
    values: NDArray[np.float64]

    @property
    def poses(self) -> NDArray[np.float64]:
        """(K, 4, 4) ``T_camera_marker`` (quaternions normalised)."""
        poses = poses_from_values(self.values)
        if poses is None:
            raise DatasetFormatError("<marker table>", 0, "qx", f"a quaternion norm is not 1 (within {QUATERNION_TOLERANCE})")
        return poses

    @classmethod
    def from_poses(cls, timestamp: NDArray[np.float64], marker: NDArray[np.int64], poses: NDArray[np.float64]) -> MarkerTable:
        """From (K, 4, 4) poses."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        values = np.concatenate([poses[:, :3, 3], Rotation.from_matrix(poses[:, :3, :3]).as_quat()], axis=1)
        return cls(np.asarray(timestamp, dtype=np.float64), np.asarray(marker, dtype=np.int64), values)


def read_markers(path: Path, owners: set[int]) -> MarkerTable:
    """A ``markers_CAMERA.csv`` table whose markers are all ``owners`` (the ids on parts)."""
    columns = read_table(path, MARKER_COLUMNS)
    marker = whole_numbers(path, columns, "marker")
    line_of = columns.lines
    unknown = ~np.isin(marker, list(owners))
    if unknown.any():
        raise DatasetFormatError(path, int(line_of[unknown][0]), "marker",
                                 f"marker {int(marker[unknown][0])} is on no part; known ids: {sorted(owners)}")
    values = np.stack([columns[c] for c in MARKER_COLUMNS[2:]], axis=1)
    norm = np.linalg.norm(values[:, 3:], axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_TOLERANCE)
    if bad.size:
        raise DatasetFormatError(path, int(line_of[bad[0]]), "qx",
                                 f"quaternion norm {norm[bad[0]]:.6g} is not 1 (within {QUATERNION_TOLERANCE})")
    return MarkerTable(columns["timestamp"], marker, values)


def write_markers(folder: Path, tables: Mapping[str, MarkerTable]) -> None:
    """One ``markers_CAMERA.csv`` per table."""
    for camera, table in tables.items():
        rows = zip(table.timestamp.tolist(), table.marker.tolist(), table.values.tolist())
        write_rows(folder / f"markers_{camera}.csv", MARKER_COLUMNS, ([t, m, *values] for t, m, values in rows))


# --------------------------------------------------------------------------------- RGB-D
@dataclass(frozen=True, eq=False)
class RGBDFrame:
    """One stored RGB-D frame: its id, receive time (s), ``rgb`` (H, W, 3) uint8 in RGB order and
    ``depth`` (H, W) uint16 counts."""

    frame: int
    timestamp: float
    rgb: NDArray[np.uint8]
    depth: NDArray[np.uint16]


@dataclass(frozen=True, eq=False)
class RGBDFrames:
    """A video's stored RGB-D frames (``frames.csv``), decoded on demand: ``frames`` (K,) ids and
    ``timestamps`` (K,) seconds; ``i`` below is a row, ``0 <= i < len(self)``. Iterating decodes
    the frames one at a time (:class:`RGBDFrame`)."""

    folder: Path
    frames: NDArray[np.int64]
    timestamps: NDArray[np.float64]
    width: int
    height: int
    depth_unit_m: float

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[RGBDFrame]:
        for i in range(len(self)):
            yield RGBDFrame(int(self.frames[i]), float(self.timestamps[i]), self.rgb(i), self.depth(i))

    def _path(self, kind: _PngKind, i: int) -> Path:
        return self.folder / kind.folder / frame_file(int(self.frames[i]))

    def rgb(self, i: int) -> NDArray[np.uint8]:
        """(H, W, 3) uint8, RGB order."""
        return cv2.cvtColor(self._decode(RGB_PNG, i), cv2.COLOR_BGR2RGB)

    def depth(self, i: int) -> NDArray[np.uint16]:
        """(H, W) uint16 depth counts; 0 is no reading."""
        return self._decode(DEPTH_PNG, i)

    def depth_m(self, i: int) -> NDArray[np.float64]:
        """(H, W) float64 depth in metres (counts times ``depth_unit_m``); 0.0 where there is no
        reading (not NaN: test ``depth_m(i) > 0`` for the valid pixels)."""
        return self.depth(i) * np.float64(self.depth_unit_m)

    def _decode(self, kind: _PngKind, i: int) -> NDArray[Any]:
        path = self._path(kind, i)
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise DatasetFormatError(path, 0, "(file)", "not a PNG that OpenCV can read")
        shape = kind.shape((self.height, self.width))
        if image.shape != shape or image.dtype != kind.dtype:
            raise DatasetFormatError(path, 0, "(pixels)", f"decodes to {image.shape} {image.dtype}; its header "
                                                          f"promised {shape} {np.dtype(kind.dtype)}")
        return image


def frame_file(frame: int) -> str:
    """``000012.png``: a frame's file name in ``rgb/`` and ``depth/``."""
    return f"{frame:06d}.png"


def read_rgbd(folder: Path, settings: RGBDSettings | None) -> RGBDFrames | None:
    """A video's ``frames.csv`` with every listed PNG checked by its header (``None`` where the
    video has no ``frames.csv``)."""
    path = folder / "frames.csv"
    if not path.exists():
        _check_listed(folder, set(), "there is no frames.csv")
        return None
    if settings is None:
        raise DatasetFormatError(path, 0, "(file)", 'RGB-D frames, but the manifest has no "rgbd" key')
    columns = read_table(path, FRAME_COLUMNS)
    frames = whole_numbers(path, columns, "frame")
    for name, values in (("frame", frames), ("timestamp", columns["timestamp"])):  # keyframes name frames by time
        repeated = np.flatnonzero(np.diff(values) <= 0)
        if repeated.size:
            k = int(repeated[0]) + 1
            raise DatasetFormatError(path, int(columns.lines[k]), name,
                                     f"must strictly increase; {values[k - 1]} then {values[k]}")
    stored = RGBDFrames(folder, frames, columns["timestamp"], settings.width, settings.height, settings.depth_unit_m)
    _check_listed(folder, {frame_file(f) for f in frames.tolist()}, "frames.csv does not list it")
    for kind in (RGB_PNG, DEPTH_PNG):
        for i in range(len(stored)):
            _check_header(stored._path(kind, i), kind, settings)
    return stored


def _check_listed(folder: Path, listed: set[str], why: str) -> None:
    for kind in (RGB_PNG, DEPTH_PNG):
        for png in sorted((folder / kind.folder).glob("*.png")):
            if png.name not in listed:
                raise DatasetFormatError(png, 0, "(file)", f"an unlisted frame: {why}")


def _check_header(path: Path, kind: _PngKind, settings: RGBDSettings) -> None:
    """The PNG's signature and IHDR chunk: size, bit depth and colour type (nothing decoded)."""
    try:
        with path.open("rb") as handle:
            head = handle.read(26)
    except FileNotFoundError:
        raise DatasetFormatError(path, 0, "(file)", f"no such file; frames.csv lists frame {int(path.stem)}") from None
    if len(head) < 26 or head[:8] != PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise DatasetFormatError(path, 0, "(file)", "not a PNG file (no PNG signature and IHDR chunk)")
    width, height = struct.unpack(">II", head[16:24])
    bit_depth, colour_type = head[24], head[25]
    if bit_depth != kind.bit_depth:
        raise DatasetFormatError(path, 0, "bit depth", f"is {bit_depth}; {kind.folder}/ images must be {kind.describe()}")
    if colour_type != kind.colour_type:
        raise DatasetFormatError(path, 0, "colour type", f"is {colour_type} ({COLOUR_TYPES.get(colour_type, 'invalid')}); "
                                                         f"{kind.folder}/ images must be {kind.describe()}")
    if (width, height) != (settings.width, settings.height):
        raise DatasetFormatError(path, 0, "size", f"is {width}x{height} pixels; the manifest's rgbd width x height "
                                                  f"is {settings.width}x{settings.height}")


def write_rgbd(folder: Path, frames: Iterable[RGBDFrame]) -> None:
    """``frames.csv``, ``rgb/`` and ``depth/``, one frame at a time (``frames`` may be a generator,
    or a loaded :class:`RGBDFrames`)."""
    for kind in (RGB_PNG, DEPTH_PNG):
        (folder / kind.folder).mkdir(parents=True, exist_ok=True)

    def rows() -> Iterator[tuple[int, float]]:
        for frame in frames:
            name, size = frame_file(frame.frame), tuple(np.shape(frame.rgb)[:2])
            _write_png(folder / RGB_PNG.folder / name, np.asarray(frame.rgb), RGB_PNG, size)
            _write_png(folder / DEPTH_PNG.folder / name, np.asarray(frame.depth), DEPTH_PNG, size)
            yield int(frame.frame), float(frame.timestamp)

    write_rows(folder / "frames.csv", FRAME_COLUMNS, rows())


def _write_png(path: Path, image: NDArray[Any], kind: _PngKind, size: tuple[int, ...]) -> None:
    """Write one image after checking it is ``kind`` at ``size`` (height, width: the frame's RGB's)."""
    shape = kind.shape(size)
    if image.shape != shape or image.dtype != kind.dtype:
        raise DatasetFormatError(path, 0, kind.folder, f"must be {shape} {np.dtype(kind.dtype)} (a frame's RGB and "
                                                       f"depth are one size), got {image.shape} {image.dtype}")
    if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if kind.channels == 3 else image):
        raise DatasetFormatError(path, 0, "(file)", "OpenCV could not write it")


# --------------------------------------------------------------------------------- IMUs
@dataclass(frozen=True, eq=False)
class ImuTable:
    """One part's IMU, in file order (non-decreasing receive time): ``timestamp`` (K,) s,
    ``accel`` (K, 3) specific force in the part's body frame (m/s^2), ``gyro`` (K, 3) angular
    rate in the body frame (rad/s)."""

    timestamp: NDArray[np.float64]
    accel: NDArray[np.float64]
    gyro: NDArray[np.float64]


def read_imus(folder: Path, settings: ImuSettings | None, model: AssemblyModel) -> dict[str, ImuTable]:
    """A video's ``imu_PART.csv`` tables by part; a part of ``imu.parts`` without one (a dead
    sensor) is not a key."""
    imus = {}
    for path in sorted(folder.glob("imu_*.csv")):
        part = path.stem[len("imu_"):]
        if settings is None:
            raise DatasetFormatError(path, 0, "(file)", 'an IMU table, but the manifest has no "imu" key')
        if part not in model.part_index:
            raise DatasetFormatError(path, 0, "(file)", f"no part '{part}' in the model '{model.name}'; "
                                                        f"parts: {', '.join(model.part_names)}")
        if part not in settings.parts:
            raise DatasetFormatError(path, 0, "(file)", f"part '{part}' carries no IMU in the manifest; "
                                                        f"imu.parts: {', '.join(settings.parts)}")
        columns = read_table(path, IMU_COLUMNS)
        imus[part] = ImuTable(columns["timestamp"], np.stack([columns[c] for c in IMU_COLUMNS[1:4]], axis=1),
                              np.stack([columns[c] for c in IMU_COLUMNS[4:]], axis=1))
    return imus


def write_imus(folder: Path, imus: Mapping[str, ImuTable]) -> None:
    """One ``imu_PART.csv`` per table."""
    for part, table in imus.items():
        rows = np.column_stack([table.timestamp, table.accel, table.gyro]).tolist()
        write_rows(folder / f"imu_{part}.csv", IMU_COLUMNS, rows)


# --------------------------------------------------------------------------------- keyframes
@dataclass(frozen=True)
class Keyframe:
    """The stored frame at ``timestamp`` shows assembly-state segment ``segment``."""

    segment: int
    timestamp: float


def state_segments(labels: Sequence[LabelRow], last: float = math.inf) -> list[tuple[float, float]]:
    """The ``(start, end)`` seconds of a labelled video's assembly-state segments: with its
    actions (rows of one interval) in time order, segment ``k`` runs from the end of action
    ``k - 1`` (0 for ``k = 0``) to the start of action ``k`` (``last`` for the final one)."""
    intervals = sorted({(r.start, r.end) for r in labels})
    return list(zip([0.0] + [end for _, end in intervals], [start for start, _ in intervals] + [last]))


def read_keyframes(folder: Path, labels: Sequence[LabelRow] | None, rgbd: RGBDFrames | None) -> tuple[Keyframe, ...]:
    """A video's ``keyframes.csv`` (none where it has no such file); ``labels`` is ``None`` for an
    unlabelled video. The last segment ends at the last stored frame."""
    path = folder / "keyframes.csv"
    if not path.exists():
        return ()
    if labels is None:
        raise DatasetFormatError(path, 0, "(file)", "keyframes in an unlabelled video (there is no labels.csv)")
    if rgbd is None:
        raise DatasetFormatError(path, 0, "(file)", "keyframes need the video's frames.csv")
    columns = read_table(path, KEYFRAME_COLUMNS)
    bounds = state_segments(labels, float(rgbd.timestamps[-1]) if len(rgbd) else math.inf)
    segments = whole_numbers(path, columns, "segment", 0, len(bounds) - 1)
    stored = set(rgbd.timestamps.tolist())
    lines: dict[int, int] = {}
    for line, segment, timestamp in zip(columns.lines.tolist(), segments.tolist(), columns["timestamp"].tolist()):
        if segment in lines:
            raise DatasetFormatError(path, line, "segment", f"segment {segment} already has a keyframe (line {lines[segment]})")
        start, end = bounds[segment]
        if not start <= timestamp <= end:
            raise DatasetFormatError(path, line, "timestamp", f"{timestamp} is outside segment {segment}, "
                                                              f"[{start}, {end}] s")
        if timestamp not in stored:
            raise DatasetFormatError(path, line, "timestamp", f"{timestamp} is the time of no frame in frames.csv")
        lines[segment] = line
    return tuple(Keyframe(s, t) for s, t in zip(segments.tolist(), columns["timestamp"].tolist()))


def write_keyframes(folder: Path, keyframes: Sequence[Keyframe]) -> None:
    """``keyframes.csv`` (nothing where there are none)."""
    if keyframes:
        write_rows(folder / "keyframes.csv", KEYFRAME_COLUMNS, ((k.segment, float(k.timestamp)) for k in keyframes))


# --------------------------------------------------------------------------------- one video
@dataclass(frozen=True)
class VideoStreams:
    """What :func:`write_streams` writes into a video folder: RGB-D frames (any iterable, e.g. a
    generator, so that a writer holds one frame at a time), IMU tables by part, keyframes."""

    rgbd: Iterable[RGBDFrame] | None = None
    imus: Mapping[str, ImuTable] = field(default_factory=dict)
    keyframes: Sequence[Keyframe] = ()


def write_streams(folder: Path, streams: VideoStreams) -> None:
    """Write a video's RGB-D frames, IMU tables and keyframes into its folder."""
    if streams.rgbd is not None:
        write_rgbd(folder, streams.rgbd)
    write_imus(folder, streams.imus)
    write_keyframes(folder, streams.keyframes)
