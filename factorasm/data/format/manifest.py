"""The dataset manifest ``dataset.json``: its validating reader and the settings it holds.

:class:`ManifestReader` checks one JSON value at a time and raises
:class:`~factorasm.errors.DatasetFormatError` naming ``dataset.json`` and the field (``rgbd.width``);
the functions below read the manifest's parts with it: the model (:func:`dataset_model`), the
marker bundles (:func:`read_bundles`), the image-detection settings
(:func:`detection_settings`) and the stream settings (:func:`rgbd_settings`,
:func:`imu_settings`). The keys and every rule are described in
:mod:`factorasm.data.format.dataset`, the format's reference; this module sits below both the
loader there and the stream readers of :mod:`factorasm.data.format.streams`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, load_model
from factorasm.assembly.modelfile import BUILTIN_MODELS, builtin_model_names, resolve_model_path
from factorasm.data.format.tables import QUATERNION_TOLERANCE, poses_from_values
from factorasm.data.sensing.markers import DICTIONARIES
from factorasm.errors import DatasetFormatError

FORMAT = "factorasm-dataset/1"
MANIFEST_KEYS = ("format", "name", "model", "frame_rate_hz", "cameras", "markers", "videos")
OPTIONAL_KEYS = ("intrinsics", "marker_length_m", "marker_dictionary")
STREAM_KEYS = ("rgbd", "imu")
RGBD_KEYS = ("camera", "width", "height", "matrix", "distortion", "depth_unit_m", "rate_hz")
IMU_KEYS = ("rate_hz", "parts")


class ManifestReader:
    """Checks the values of one manifest; every failure is a
    :class:`~factorasm.errors.DatasetFormatError` naming ``path`` and the field's key."""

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


# --------------------------------------------------------------------------------- the model
def dataset_model(reader: ManifestReader, root: Path, named: str,
                  given: str | Path | AssemblyModel | None) -> tuple[AssemblyModel, Path]:
    """The model and its file: the manifest's ``model`` (``named``), which must exist, or
    ``given`` where there is one (it must then describe the same assembly as the manifest's)."""
    manifest_path = manifest_model_path(root, named)
    if manifest_path is None:
        tried = Path(named) if Path(named).is_absolute() else (root / named).resolve()
        raise reader.fail("model", f"names {named!r}: there is no file {tried} and no shipped model of that name; "
                                   f"the field takes a model file's path (relative to dataset.json, or absolute) "
                                   f"or a shipped model's name ({', '.join(builtin_model_names())})")
    manifest_model = load_model(manifest_path)
    if given is None:
        return manifest_model, manifest_path
    if isinstance(given, AssemblyModel):  # a loaded model (a pipeline's): named by where it was read from
        model, given_path, given_name = given, manifest_path, (f"model {given.name!r} of {given.source}" if given.source else f"model {given.name!r} given in memory")
    else:
        given_path = resolve_model_path(given)
        model, given_name = load_model(given_path), given_path
    if manifest_model.fingerprint != model.fingerprint:
        raise reader.fail("model", f"names {manifest_path}, which describes another assembly than the model given "
                                   f"({given_name}): parts, contacts or rules differ")
    return model, given_path


def manifest_model_path(root: Path, named: str) -> Path | None:
    """The manifest's model file: a path relative to the manifest (or absolute), else a
    shipped model of that name; ``None`` where neither exists."""
    path = Path(named)
    candidate = path if path.is_absolute() else (root / path).resolve()
    if candidate.is_file():
        return candidate
    shipped = BUILTIN_MODELS / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    return shipped if path.parent == Path(".") and shipped.is_file() else None


# --------------------------------------------------------------------------------- markers
@dataclass(frozen=True)
class Detection:
    """What marker detection in image streams needs: per camera ``(K (3, 3), distortion (5,))``,
    the marker side (m) and the ArUco dictionary name."""

    intrinsics: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]
    marker_length_m: float
    dictionary: str


def detection_settings(reader: ManifestReader, manifest: Mapping[str, Any],
                       cameras: Mapping[str, Any]) -> Detection | None:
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


def read_bundles(reader: ManifestReader, value: Any, model: AssemblyModel) -> dict[str, dict[int, NDArray[np.float64]]]:
    """The manifest's ``markers``: per part of ``model``, ``T_part_marker`` (4, 4) by marker id;
    an id may sit on one part only."""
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


# --------------------------------------------------------------------------------- streams
@dataclass(frozen=True, eq=False)
class RGBDSettings:
    """The manifest's ``rgbd``: the RGB-D camera (a key of ``cameras``; ``T_world_camera`` is its
    pose there), the image size, ``K`` (3, 3) and ``distortion`` (5,) ``k1, k2, p1, p2, k3``, one
    depth count in metres (a count of 0 is no reading) and the sensor's rate (the stored frames
    may be a subset)."""

    camera: str
    width: int
    height: int
    K: NDArray[np.float64]
    distortion: NDArray[np.float64]
    depth_unit_m: float
    rate_hz: float
    T_world_camera: NDArray[np.float64]

    def manifest_entry(self) -> dict[str, Any]:
        """The manifest's ``rgbd`` object (``T_world_camera`` is written in ``cameras``)."""
        fx, fy, cx, cy = (float(self.K[i, j]) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
        return {"camera": self.camera, "width": self.width, "height": self.height, "matrix": [fx, fy, cx, cy],
                "distortion": [float(d) for d in self.distortion], "depth_unit_m": float(self.depth_unit_m),
                "rate_hz": float(self.rate_hz)}


@dataclass(frozen=True)
class ImuSettings:
    """The manifest's ``imu``: the sensors' rate and the parts that carry an IMU."""

    rate_hz: float
    parts: tuple[str, ...]

    def manifest_entry(self) -> dict[str, Any]:
        """The manifest's ``imu`` object."""
        return {"rate_hz": float(self.rate_hz), "parts": list(self.parts)}


def rgbd_settings(reader: ManifestReader, manifest: Mapping[str, Any],
                  cameras: Mapping[str, NDArray[np.float64]]) -> RGBDSettings | None:
    """The manifest's ``rgbd`` (``None`` where it has none); ``distortion`` defaults to zeros."""
    if "rgbd" not in manifest:
        return None
    table = reader.keys(manifest["rgbd"], RGBD_KEYS, [k for k in RGBD_KEYS if k != "distortion"], "rgbd.")
    camera = reader.string(table["camera"], "rgbd.camera")
    if camera not in cameras:
        raise reader.fail("rgbd.camera", f"unknown camera {camera!r}; cameras: {', '.join(cameras)}")
    matrix, distortion = reader.intrinsics(table, "rgbd")
    return RGBDSettings(camera, reader.positive_int(table["width"], "rgbd.width"),
                        reader.positive_int(table["height"], "rgbd.height"), matrix, distortion,
                        reader.positive(table["depth_unit_m"], "rgbd.depth_unit_m"),
                        reader.positive(table["rate_hz"], "rgbd.rate_hz"), cameras[camera])


def imu_settings(reader: ManifestReader, manifest: Mapping[str, Any], model: AssemblyModel) -> ImuSettings | None:
    """The manifest's ``imu`` (``None`` where it has none)."""
    if "imu" not in manifest:
        return None
    table = reader.keys(manifest["imu"], IMU_KEYS, IMU_KEYS, "imu.")
    parts = reader.names(table["parts"], "imu.parts", "part names")
    unknown = [p for p in parts if p not in model.part_index]
    if unknown:
        raise reader.fail("imu.parts", f"unknown part {unknown[0]!r}; the model '{model.name}' has "
                                       f"{', '.join(model.part_names)}")
    return ImuSettings(reader.positive(table["rate_hz"], "imu.rate_hz"), tuple(parts))
