"""Model files: one TOML file per dataset that defines parts, contact points, symmetries and
mating rules. The schema is documented in the README ("Model files"); every problem raises
:class:`~factorasm.errors.ModelFileError` naming the file and the dotted key.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from factorasm.assembly.model import AssemblyModel
from factorasm.assembly.parts import (
    ContactPoint,
    MatingRule,
    PartType,
    SymmetryElement,
    symmetry_from_permutation,
    symmetry_from_transform,
)
from factorasm.errors import ModelFileError
from factorasm.geometry import frame_from_axes, make_pose, rotation_about

_NAME = re.compile(r"^[A-Za-z0-9_.]+$")
_TOP_KEYS = {"name", "description", "parts", "part_types", "mating", "factors", "part_colors"}
_TYPE_KEYS = {"contacts", "contact_grids", "symmetries", "mesh"}
_CONTACT_KEYS = {"kind", "position", "normal", "x_axis"}
_GRID_KEYS = {"prefix", "kind", "counts", "pitch", "center", "normal", "x_axis"}
_SYMMETRY_KEYS = {"name", "axis", "angle_deg", "point", "permutation"}
_MATING_KEYS = {"kinds", "twists_deg", "engage_all"}


class _Reader:
    """Typed access to a TOML table that reports the dotted key of every problem."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, problem: str) -> ModelFileError:
        return ModelFileError(self.path, key, problem)

    def table(self, value: Any, key: str, allowed: set[str] | None = None) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"must be a table, got {type(value).__name__}")
        if allowed is not None:
            for name in value:
                if name not in allowed:
                    raise self.fail(
                        f"{key}.{name}" if key else name,
                        f"unknown key; valid keys: {', '.join(sorted(allowed))}",
                    )
        return value

    def required(self, table: Mapping[str, Any], name: str, key: str) -> Any:
        if name not in table:
            raise self.fail(f"{key}.{name}" if key else name, "is required")
        return table[name]

    def name(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not _NAME.match(value):
            raise self.fail(key, f"must be a name of letters, digits, '_' or '.', got {value!r}")
        return value

    def vector(self, value: Any, key: str) -> np.ndarray:
        if (
            not isinstance(value, list)
            or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(v) for v in value)
        ):
            raise self.fail(key, f"must be a list of 3 finite numbers, got {value!r}")
        return np.asarray(value, dtype=np.float64)

    def number(self, value: Any, key: str, positive: bool = False) -> float:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise self.fail(key, f"must be a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.fail(key, f"must be positive, got {value!r}")
        return float(value)


BUILTIN_MODELS = Path(__file__).resolve().parents[1] / "models"
"""The models shipped with the package (the checkout's ``models/``), addressable by name."""


def builtin_model_names() -> list[str]:
    """Names of the shipped models (``ikea_chair``, ``duplo``, ...)."""
    return sorted(p.stem for p in BUILTIN_MODELS.glob("*.toml"))


def resolve_model_path(spec: str | Path) -> Path:
    """A model file: ``spec`` itself where that file exists, else the shipped model of that
    name (``ikea_chair`` or ``ikea_chair.toml``); a :class:`ModelFileError` naming the
    shipped models otherwise."""
    path = Path(spec)
    if path.is_file():
        return path
    shipped = BUILTIN_MODELS / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    if path.parent == Path(".") and shipped.is_file():
        return shipped
    raise ModelFileError(path, "(file)", f"no such file, and no shipped model of that name (shipped: "
                                         f"{', '.join(builtin_model_names())})")


def load_model(path: str | Path) -> AssemblyModel:
    """Read and validate a model file (TOML); see the README for the schema. ``path`` may
    name a shipped model (:func:`resolve_model_path`)."""
    path = Path(path)
    if not path.is_file():
        path = resolve_model_path(path)
    try:
        with path.open("rb") as handle:
            raw = tomllib.load(handle)
    except FileNotFoundError:
        raise ModelFileError(path, "(file)", "no such file") from None
    except tomllib.TOMLDecodeError as error:
        raise ModelFileError(path, "(syntax)", str(error)) from None
    return model_from_dict(raw, path)


def model_from_dict(raw: Mapping[str, Any], path: str | Path = "<model>") -> AssemblyModel:
    """Build a model from an already-parsed model-file table (errors name ``path`` and the key)."""
    reader = _Reader(Path(path))
    reader.table(raw, "", _TOP_KEYS)
    name = reader.name(reader.required(raw, "name", ""), "name")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise reader.fail("description", "must be a string")
    raw_types = reader.table(reader.required(raw, "part_types", ""), "part_types")
    part_types = {
        reader.name(type_name, f"part_types.{type_name}"): _part_type(
            reader, type_name, value, f"part_types.{type_name}"
        )
        for type_name, value in raw_types.items()
    }
    raw_parts = reader.table(reader.required(raw, "parts", ""), "parts")
    parts: dict[str, str] = {}
    for part, type_name in raw_parts.items():
        key = f"parts.{part}"
        reader.name(part, key)
        if type_name not in part_types:
            raise reader.fail(key, f"unknown part type {type_name!r}; types: {', '.join(sorted(part_types))}")
        parts[part] = type_name
    if not parts:
        raise reader.fail("parts", "must name at least one part")
    kinds = {c.kind for t in part_types.values() for c in t.contacts}
    rules = [
        _mating_rule(reader, value, f"mating[{i}]", kinds)
        for i, value in enumerate(_list_of_tables(reader, raw.get("mating", []), "mating"))
    ]
    factor_specs = _factor_specs(reader, raw.get("factors", {}))
    colors = _part_colors(reader, raw.get("part_colors", {}), parts)
    try:
        return AssemblyModel(name, part_types, parts, rules, description, factor_specs, str(path), colors)
    except ValueError as error:
        raise reader.fail("mating", str(error)) from None


def _part_colors(reader: _Reader, value: Any, parts: Mapping[str, str]) -> dict[str, tuple[float, float, float]]:
    """``[part_colors]``: part name = ``"#RRGGBB"`` (sRGB), the colour renderers give the part
    (an appearance attribute: it does not enter the model's fingerprint)."""
    colors = {}
    for part, text in reader.table(value, "part_colors").items():
        key = f"part_colors.{part}"
        if part not in parts:
            raise reader.fail(key, f"not a part; parts: {', '.join(parts)}")
        if not (isinstance(text, str) and len(text) == 7 and text[0] == "#"
                and all(c in "0123456789abcdefABCDEF" for c in text[1:])):
            raise reader.fail(key, f"must be a colour \"#RRGGBB\" (hex sRGB), got {text!r}")
        colors[part] = tuple(int(text[k:k + 2], 16) / 255.0 for k in (1, 3, 5))
    return colors


def _factor_specs(reader: _Reader, value: Any) -> dict[str, dict[str, Any]]:
    """``[factors.NAME]`` tables of parameters: numbers, strings, booleans, arrays of them, or
    tables of those (a factor's nested settings, e.g. ``[factors.imu_connection.classifier]``);
    the factor layer checks names and values."""
    specs = {}
    for name, parameters in reader.table(value, "factors").items():
        key = f"factors.{reader.name(name, f'factors.{name}')}"
        _check_settings(reader, reader.table(parameters, key), key)
        specs[name] = dict(parameters)
    return specs


def _check_settings(reader: _Reader, table: Mapping[str, Any], key: str) -> None:
    for parameter, setting in table.items():
        if isinstance(setting, dict):
            _check_settings(reader, setting, f"{key}.{parameter}")
        elif not (isinstance(setting, (bool, int, float, str)) or
                  (isinstance(setting, list) and all(isinstance(v, (bool, int, float, str)) for v in setting))):
            raise reader.fail(f"{key}.{parameter}", f"must be a number, string, boolean, an array of them or a "
                                                    f"table, got {setting!r}")


def _list_of_tables(reader: _Reader, value: Any, key: str) -> list[Mapping[str, Any]]:
    if not isinstance(value, list):
        raise reader.fail(key, "must be an array of tables ([[...]])")
    return [reader.table(v, f"{key}[{i}]") for i, v in enumerate(value)]


def _part_type(reader: _Reader, type_name: str, raw: Any, key: str) -> PartType:
    table = reader.table(raw, key, _TYPE_KEYS)
    contacts: list[ContactPoint] = []
    for contact_name, value in reader.table(table.get("contacts", {}), f"{key}.contacts").items():
        contacts.append(_contact(reader, contact_name, value, f"{key}.contacts.{contact_name}"))
    for i, grid in enumerate(_list_of_tables(reader, table.get("contact_grids", []), f"{key}.contact_grids")):
        contacts.extend(_contact_grid(reader, grid, f"{key}.contact_grids[{i}]"))
    names = [c.name for c in contacts]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise reader.fail(f"{key}.contacts", f"duplicate contact names: {', '.join(duplicates)}")
    mesh = table.get("mesh")
    if mesh is not None:
        if not isinstance(mesh, str):
            raise reader.fail(f"{key}.mesh", "must be a path string")
        mesh_path = (reader.path.parent / mesh).resolve()
        if not mesh_path.is_file():
            raise reader.fail(f"{key}.mesh", f"no such file: {mesh_path}")
        mesh = str(mesh_path)
    symmetries = [
        _symmetry(reader, value, f"{key}.symmetries[{i}]", tuple(contacts))
        for i, value in enumerate(_list_of_tables(reader, table.get("symmetries", []), f"{key}.symmetries"))
    ]
    return PartType(type_name, contacts, symmetries, mesh)


def _check_perpendicular(reader: _Reader, normal: np.ndarray, x_axis: np.ndarray, key: str) -> None:
    """Refuse an x axis that is not perpendicular to the normal (no silent re-orthogonalising)."""
    norms = np.linalg.norm(normal) * np.linalg.norm(x_axis)
    if norms > 0 and abs(normal @ x_axis) > 1e-9 * norms:
        raise reader.fail(f"{key}.x_axis", f"must be perpendicular to normal {normal.tolist()}, got {x_axis.tolist()}")


def _contact(reader: _Reader, contact_name: str, raw: Any, key: str) -> ContactPoint:
    table = reader.table(raw, key, _CONTACT_KEYS)
    reader.name(contact_name, key)
    kind = reader.name(reader.required(table, "kind", key), f"{key}.kind")
    geometric = [k for k in ("position", "normal", "x_axis") if k in table]
    if not geometric:
        return ContactPoint(contact_name, kind, None)
    if len(geometric) != 3:
        missing = sorted({"position", "normal", "x_axis"} - set(geometric))
        raise reader.fail(key, f"geometry needs position, normal and x_axis; missing {', '.join(missing)}")
    position = reader.vector(table["position"], f"{key}.position")
    normal = reader.vector(table["normal"], f"{key}.normal")
    x_axis = reader.vector(table["x_axis"], f"{key}.x_axis")
    _check_perpendicular(reader, normal, x_axis, key)
    try:
        pose = frame_from_axes(position, normal, x_axis)
    except ValueError as error:
        raise reader.fail(key, str(error)) from None
    return ContactPoint(contact_name, kind, pose)


def _contact_grid(reader: _Reader, raw: Mapping[str, Any], key: str) -> list[ContactPoint]:
    """A rectangular grid of contacts named ``{prefix}_{k}``, k = 1.. by part-frame (y, x)."""
    reader.table(raw, key, _GRID_KEYS)
    prefix = reader.name(reader.required(raw, "prefix", key), f"{key}.prefix")
    kind = reader.name(reader.required(raw, "kind", key), f"{key}.kind")
    counts = reader.required(raw, "counts", key)
    if not (isinstance(counts, list) and len(counts) == 2 and all(isinstance(c, int) and not isinstance(c, bool) and c > 0 for c in counts)):
        raise reader.fail(f"{key}.counts", f"must be two positive integers [nx, ny], got {counts!r}")
    pitch = reader.number(reader.required(raw, "pitch", key), f"{key}.pitch", positive=True)
    center = reader.vector(reader.required(raw, "center", key), f"{key}.center")
    normal = reader.vector(reader.required(raw, "normal", key), f"{key}.normal")
    x_axis = reader.vector(reader.required(raw, "x_axis", key), f"{key}.x_axis")
    _check_perpendicular(reader, normal, x_axis, key)
    try:
        frame = frame_from_axes(center, normal, x_axis)
    except ValueError as error:
        raise reader.fail(key, str(error)) from None
    nx_, ny_ = counts
    poses = []
    for j in range(ny_):
        for i in range(nx_):
            offset = np.array([(i - (nx_ - 1) / 2) * pitch, (j - (ny_ - 1) / 2) * pitch, 0.0])
            pose = frame.copy()
            pose[:3, 3] = frame[:3, :3] @ offset + center
            poses.append(pose)
    # Number in the part frame (y, then x, then z increasing), so that grids on opposite faces
    # (studs above, anti-studs below) give the same number to the same place.
    poses.sort(key=lambda pose: tuple(np.round(pose[[1, 0, 2], 3], 9)))
    return [ContactPoint(f"{prefix}_{k + 1}", kind, pose) for k, pose in enumerate(poses)]


def _symmetry(
    reader: _Reader, raw: Mapping[str, Any], key: str, contacts: tuple[ContactPoint, ...]
) -> SymmetryElement:
    reader.table(raw, key, _SYMMETRY_KEYS)
    name = reader.name(reader.required(raw, "name", key), f"{key}.name")
    has_rotation = "axis" in raw or "angle_deg" in raw
    if has_rotation == ("permutation" in raw):
        raise reader.fail(key, "give either a rotation (axis, angle_deg[, point]) or a permutation")
    try:
        if "permutation" in raw:
            mapping = reader.table(raw["permutation"], f"{key}.permutation")
            if not all(isinstance(v, str) for v in mapping.values()):
                raise reader.fail(f"{key}.permutation", "values must be contact names")
            return symmetry_from_permutation(name, mapping, contacts)
        axis = reader.vector(reader.required(raw, "axis", key), f"{key}.axis")
        if np.linalg.norm(axis) == 0.0:
            raise reader.fail(f"{key}.axis", "must be non-zero")
        angle = math.radians(reader.number(reader.required(raw, "angle_deg", key), f"{key}.angle_deg"))
        point = reader.vector(raw.get("point", [0.0, 0.0, 0.0]), f"{key}.point")
        rotation = rotation_about(axis, angle)
        transform = make_pose(rotation, point - rotation @ point)
        return symmetry_from_transform(name, transform, contacts)
    except ValueError as error:
        if isinstance(error, ModelFileError):
            raise
        raise reader.fail(key, str(error)) from None


def _mating_rule(reader: _Reader, raw: Mapping[str, Any], key: str, kinds: set[str]) -> MatingRule:
    reader.table(raw, key, _MATING_KEYS)
    pair = reader.required(raw, "kinds", key)
    if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(k, str) for k in pair)):
        raise reader.fail(f"{key}.kinds", f"must be two contact kinds, got {pair!r}")
    for kind in pair:
        if kind not in kinds:
            raise reader.fail(f"{key}.kinds", f"no contact has kind {kind!r}; kinds: {', '.join(sorted(kinds))}")
    twists = raw.get("twists_deg", [0])
    if not (
        isinstance(twists, list) and twists
        and all(isinstance(t, int) and not isinstance(t, bool) and 0 <= t < 360 for t in twists)
        and len(set(twists)) == len(twists)
    ):
        raise reader.fail(f"{key}.twists_deg", f"must be distinct integers in [0, 360), got {twists!r}")
    engage_all = raw.get("engage_all", False)
    if not isinstance(engage_all, bool):
        raise reader.fail(f"{key}.engage_all", f"must be true or false, got {engage_all!r}")
    return MatingRule((pair[0], pair[1]), tuple(sorted(twists)), engage_all)
