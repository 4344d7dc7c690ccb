"""A small reader for LDraw part files (``.dat``), written from the LDraw file format description.

LDraw is a line-oriented text format. Each line starts with a line type:

- ``0 ...`` a comment or meta command (``0 BFC ...`` controls polygon winding, see below);
- ``1 colour x y z a b c d e f g h i file`` a reference to another file (a sub-part or a
  primitive), placed by the affine map ``p -> A p + t`` with ``t = (x, y, z)`` and
  ``A = [[a, b, c], [d, e, f], [g, h, i]]``; the file name is the rest of the line (it may
  contain spaces and backslashes, e.g. ``s\\3437s01.dat``) and is matched case-insensitively;
- ``2 colour x1 y1 z1 x2 y2 z2`` a line and ``5 colour`` + 12 numbers an optional line (edges
  for drawing; checked for form and otherwise ignored here);
- ``3 colour`` + 9 numbers a triangle, ``4 colour`` + 12 numbers a quadrilateral (returned as
  the two triangles ``(v1, v2, v3)`` and ``(v1, v3, v4)``).

Units and axes: 1 LDraw unit (LDU) is 0.4 mm and LDraw's y axis points *down*. This module
returns metres in a z-up frame, obtained by the proper rotation ``Rx(-90 deg)``
(:data:`LDRAW_TO_ZUP`): ``(x, y, z)_LDraw -> (x, z, -y)``, so LDraw's "up" (-y) becomes +z and
handedness (hence polygon winding) is kept; no axis is mirrored.

Winding: in files that declare ``0 BFC CERTIFY`` the triangles are returned counter-clockwise
seen from outside (right-hand rule normal pointing out), honouring ``0 BFC CW``/``CCW``,
``0 BFC INVERTNEXT`` and references whose matrix mirrors (negative determinant). Polygons of
uncertified files are returned in the order written.

Studs: every reference to a stud primitive is recorded as an :class:`LDrawPlacement`. In the
LDraw library a stud primitive is a file named ``stud<N>.dat`` (``stud.dat``, ``stud2.dat``,
..., ``stud10.dat``, optionally with a letter suffix such as ``stud2a.dat``); stud *groups* are
called ``stug*.dat`` and are resolved further down to their studs. For the DUPLO bricks 3437
(2x2) and 3011 (2x4) the library uses:

- ``stud7.dat`` "Stud Duplo Open": the studs on top, placed four at a time through the group
  ``stug7-2x2.dat`` (scaled by 2.75 along the stud axis, so 11 LDU = 4.4 mm high), with the
  stud's base at the top face of the body;
- ``stud8.dat`` "Stud Duplo Tube": the round tubes underneath (one for 2x2; three, through
  ``stug8-1x3.dat``, for 2x4), placed upside down (matrix ``diag(1, -10, 1)`` in LDraw, i.e.
  their axis points down into the brick). They are anti-stud features, not studs to mate on;
  tell them apart by :attr:`LDrawPlacement.file` or by the direction of the stud axis
  (``pose[:3, 2]``: +z for the top studs, -z for the tubes).

The file-name rule can be changed with the ``stud_pattern`` argument of :func:`load_ldraw`.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.errors import FactorasmError

LDU_METRES = 0.0004
"""Length of one LDraw unit in metres (0.4 mm)."""

LDRAW_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""(3, 3) rotation ``Rx(-90 deg)`` from LDraw axes (y down) to z-up axes: ``(x, y, z) -> (x, z, -y)``."""

STUD_PATTERN = re.compile(r"^stud\d*[a-z]?\.dat$", re.IGNORECASE)
"""Base names of the LDraw stud primitives (``stud.dat``, ``stud7.dat``, ``stud2a.dat``, ...)."""

LIBRARY_FOLDERS = ("parts", "p", "parts/s", "models", ".")
"""Folders searched, in this order, under each library root for a referenced file."""

_COUNTS = {2: 6, 3: 9, 4: 12, 5: 12}  # numbers after the colour, per line type
_MAX_DEPTH = 64


class LDrawError(FactorasmError, ValueError):
    """Base class of the LDraw reader's errors."""


class LDrawFormatError(LDrawError):
    """A malformed line; the message names the file and the 1-based line number."""

    def __init__(self, path: object, line: int, problem: str) -> None:
        self.path, self.line, self.problem = path, line, problem
        self._arguments = (path, line, problem)
        super().__init__(f"{path}, line {line}: {problem}")


class LDrawMissingFileError(LDrawError):
    """A file that cannot be found: the top-level file or a sub-file reference.

    ``name`` is the missing file as written; ``path`` and ``line`` name the referencing line
    (``None`` for the top-level file); ``searched`` lists the folders looked in.
    """

    def __init__(
        self, name: str, path: object | None = None, line: int | None = None,
        searched: Sequence[Path] = (),
    ) -> None:
        self.name, self.path, self.line, self.searched = name, path, line, tuple(searched)
        self._arguments = (name, path, line, self.searched)
        where = f"{path}, line {line}: " if path is not None else ""
        folders = ", ".join(str(s) for s in self.searched) or "(none)"
        super().__init__(f"{where}cannot find LDraw file '{name}'; searched: {folders}")


@dataclass(frozen=True)
class LDrawPlacement:
    """One reference to a stud primitive, in metres and z-up axes.

    Attributes
    ----------
    file : str
        The referenced file's base name in lower case, e.g. ``"stud7.dat"``.
    matrix : (4, 4) float64 array
        The full affine placement (it may scale or mirror): maps the primitive's own z-up metric
        coordinates to the coordinates of the loaded part.
    pose : (4, 4) float64 array
        A rigid pose (proper rotation, det +1) at the primitive's origin: z axis along the
        image of the primitive's own z axis (LDraw's -y, the stud axis), x axis along the
        image of its x axis made orthogonal, y completing a right-handed frame.
    source : str
        ``"<file>:<line>"`` of the reference line.
    """

    file: str
    matrix: NDArray[np.float64] = field(compare=False)
    pose: NDArray[np.float64] = field(compare=False)
    source: str = ""


@dataclass(frozen=True)
class LDrawGeometry:
    """The flattened geometry of an LDraw file.

    Attributes
    ----------
    path : Path
        The loaded file.
    triangles : (N, 3, 3) float64 array
        ``triangles[k, v]`` is vertex ``v`` of triangle ``k`` in metres, z-up (quads split in two).
    studs : tuple of LDrawPlacement
        Every reference to a stud primitive, in file order (depth first).
    """

    path: Path
    triangles: NDArray[np.float64] = field(compare=False)
    studs: tuple[LDrawPlacement, ...] = ()

    @property
    def bounds(self) -> NDArray[np.float64]:
        """(2, 3) array: the minimum and maximum corner of the triangles' bounding box (metres)."""
        if len(self.triangles) == 0:
            raise ValueError(f"{self.path}: no triangles, so no bounding box")
        points = self.triangles.reshape(-1, 3)
        return np.stack([points.min(axis=0), points.max(axis=0)])


@dataclass(frozen=True)
class _Reference:
    line: int
    matrix: NDArray[np.float64]  # (4, 4) affine in LDU, LDraw axes
    name: str
    invert: bool  # preceded by 0 BFC INVERTNEXT


@dataclass
class _ParsedFile:
    path: Path
    # Polygons (k, 3) in LDU, LDraw axes, wound counter-clockwise in the file's own frame
    # when ``certified`` (otherwise as written).
    polygons: list[NDArray[np.float64]] = field(default_factory=list)
    references: list[_Reference] = field(default_factory=list)
    certified: bool = False
    # Order of items: ("poly", index) or ("ref", index), so output keeps file order.
    order: list[tuple[str, int]] = field(default_factory=list)


class _Resolver:
    """Finds referenced files case-insensitively under the library roots."""

    def __init__(self, roots: Sequence[Path]) -> None:
        self.folders: list[Path] = []
        for root in roots:
            for sub in LIBRARY_FOLDERS:
                folder = (root / sub).resolve()
                if folder.is_dir() and folder not in self.folders:
                    self.folders.append(folder)
        self._listing: dict[Path, dict[str, str]] = {}

    def _entries(self, folder: Path) -> dict[str, str]:
        if folder not in self._listing:
            try:
                self._listing[folder] = {name.lower(): name for name in os.listdir(folder)}
            except OSError:
                self._listing[folder] = {}
        return self._listing[folder]

    def _find_in(self, folder: Path, parts: Sequence[str]) -> Path | None:
        current = folder
        for part in parts:
            actual = self._entries(current).get(part.lower())
            if actual is None:
                return None
            current = current / actual
        return current if current.is_file() else None

    def find(self, name: str, referrer: Path) -> Path:
        """The file a reference names; ``referrer``'s own folder is searched first."""
        parts = [p for p in re.split(r"[\\/]+", name.strip()) if p not in ("", ".")]
        candidates = [referrer.parent.resolve(), *self.folders]
        for folder in dict.fromkeys(candidates):
            found = self._find_in(folder, parts)
            if found is not None:
                return found
        raise LDrawMissingFileError(name, referrer, None, list(dict.fromkeys(candidates)))


def _number(token: str, path: Path, line: int, what: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise LDrawFormatError(path, line, f"{what}: expected a number, got {token!r}") from None
    if not math.isfinite(value):
        raise LDrawFormatError(path, line, f"{what}: expected a finite number, got {token!r}")
    return value


def _check_colour(token: str, path: Path, line: int) -> None:
    if re.fullmatch(r"\d+|0x[0-9a-fA-F]+|#[0-9a-fA-F]+", token) is None:
        raise LDrawFormatError(path, line, f"colour: expected a colour number, got {token!r}")


def _parse(path: Path) -> _ParsedFile:
    """Read one file without resolving its references (LDU, LDraw axes)."""
    parsed = _ParsedFile(path)
    winding_ccw = True
    invert_next = False
    with path.open("r", encoding="utf-8-sig", errors="replace") as handle:
        for number, raw in enumerate(handle, start=1):
            text = raw.strip()
            if not text:
                continue
            head = text.split(None, 1)[0]
            rest = text[len(head):].strip()
            if head == "0":
                words = rest.upper().split()
                if words[:1] == ["BFC"]:
                    options = words[1:]
                    if "CERTIFY" in options:
                        parsed.certified = True
                    if "NOCERTIFY" in options:
                        parsed.certified = False
                    if "CW" in options:
                        winding_ccw = False
                    if "CCW" in options:
                        winding_ccw = True
                    if "INVERTNEXT" in options:
                        invert_next = True
                continue
            if head not in {"1", "2", "3", "4", "5"}:
                raise LDrawFormatError(path, number, f"unknown line type {head!r} (expected 0-5)")
            kind = int(head)
            if kind == 1:
                tokens = rest.split(None, 13)
                if len(tokens) < 14 or not tokens[13].strip():
                    raise LDrawFormatError(
                        path, number,
                        "type 1 line needs: colour x y z a b c d e f g h i file "
                        f"(got {len(tokens)} fields after the line type)",
                    )
                _check_colour(tokens[0], path, number)
                values = [_number(t, path, number, f"field {i + 2}") for i, t in enumerate(tokens[1:13])]
                matrix = np.eye(4)
                matrix[:3, 3] = values[0:3]
                matrix[:3, :3] = np.reshape(values[3:12], (3, 3))
                parsed.references.append(_Reference(number, matrix, tokens[13].strip(), invert_next))
                parsed.order.append(("ref", len(parsed.references) - 1))
                invert_next = False
                continue
            tokens = rest.split()
            expected = _COUNTS[kind]
            if len(tokens) != expected + 1:
                raise LDrawFormatError(
                    path, number,
                    f"type {kind} line needs a colour and {expected} numbers, got {len(tokens)} fields",
                )
            _check_colour(tokens[0], path, number)
            values = [_number(t, path, number, f"field {i + 2}") for i, t in enumerate(tokens[1:])]
            invert_next = False  # INVERTNEXT applies only to an immediately following reference
            if kind in (2, 5):
                continue
            vertices = np.reshape(values, (kind, 3))
            if not winding_ccw:
                vertices = vertices[::-1]
            parsed.polygons.append(vertices)
            parsed.order.append(("poly", len(parsed.polygons) - 1))
    return parsed


def _stud_pose(matrix: NDArray[np.float64], source: str) -> NDArray[np.float64]:
    """Rigid pose from an affine z-up placement (see :class:`LDrawPlacement`)."""
    linear = matrix[:3, :3]
    z = linear[:, 2]
    x = linear[:, 0]
    if np.linalg.norm(z) < 1e-12:
        z = np.cross(linear[:, 0], linear[:, 1])
    z_norm = np.linalg.norm(z)
    if z_norm < 1e-12:
        raise LDrawError(f"{source}: singular placement matrix for a stud primitive")
    z = z / z_norm
    x = x - (x @ z) * z
    if np.linalg.norm(x) < 1e-12:  # x collapsed or along z: any axis perpendicular to z
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = helper - (helper @ z) * z
    x = x / np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = matrix[:3, 3]
    return pose


def _default_roots(path: Path) -> list[Path]:
    """Library roots above ``path``: folders that contain ``parts`` or ``p``."""
    return [
        folder for folder in path.resolve().parents
        if (folder / "parts").is_dir() or (folder / "p").is_dir()
    ]


def load_ldraw(
    path: str | os.PathLike[str],
    search_dirs: Iterable[str | os.PathLike[str]] | None = None,
    *,
    stud_pattern: re.Pattern[str] | str = STUD_PATTERN,
    expand_studs: bool = True,
) -> LDrawGeometry:
    """Load an LDraw file, resolving every sub-file reference recursively.

    Parameters
    ----------
    path : path-like
        The ``.dat``/``.ldr`` file to load.
    search_dirs : iterable of path-like, optional
        LDraw library roots. Under each root the folders :data:`LIBRARY_FOLDERS` (``parts``,
        ``p``, ``parts/s``, ``models`` and the root itself) are searched, after the folder of
        the referencing file. Names are matched case-insensitively, with ``\\`` or ``/`` as
        folder separators (``s\\3437s01.dat`` is found as ``parts/s/3437s01.dat``). Default:
        every folder above ``path`` that contains ``parts`` or ``p``.
    stud_pattern : compiled regex or str
        Base names (lower-cased) of the files recorded as stud placements; default
        :data:`STUD_PATTERN`.
    expand_studs : bool
        If false, stud primitives are recorded but their triangles are left out (the geometry
        without studs, e.g. to measure a brick's body).

    Returns
    -------
    LDrawGeometry
        ``triangles`` of shape (N, 3, 3) in metres, z-up, and the stud placements.

    Raises
    ------
    LDrawFormatError
        A malformed line (the message names the file and line).
    LDrawMissingFileError
        ``path`` or a referenced file cannot be found (the message names the missing file and
        the referencing file and line).
    LDrawError
        A reference cycle or nesting deeper than 64 levels.
    """
    top = Path(path)
    if not top.is_file():
        raise LDrawMissingFileError(str(top))
    top = top.resolve()
    roots = [Path(d) for d in search_dirs] if search_dirs is not None else _default_roots(top)
    pattern = re.compile(stud_pattern, re.IGNORECASE) if isinstance(stud_pattern, str) else stud_pattern
    walker = _Walker(_Resolver(roots), pattern, expand_studs)
    walker.walk(top, np.eye(4), False, (top,))
    if walker.triangles:
        flat = np.stack(walker.triangles).reshape(-1, 3) @ LDRAW_TO_ZUP.T * LDU_METRES
        out = flat.reshape(-1, 3, 3)
    else:
        out = np.zeros((0, 3, 3))
    return LDrawGeometry(top, out.astype(np.float64), tuple(walker.studs))


_TO_ZUP = np.eye(4)
_TO_ZUP[:3, :3] = LDRAW_TO_ZUP
"""(4, 4) :data:`LDRAW_TO_ZUP`: a point ``p`` in LDU and LDraw axes is ``s C p`` in metres, z up, so an
LDraw affine map ``(A, t)`` becomes ``(C A C^T, s C t)``."""


class _Walker:
    """Visits a file and, depth first in file order, every file it references, collecting the
    triangles (LDU, LDraw axes, each (3, 3)) and the stud placements (metres, z up)."""

    def __init__(self, resolver: _Resolver, pattern: re.Pattern[str], expand_studs: bool) -> None:
        self.resolver, self.pattern, self.expand_studs = resolver, pattern, expand_studs
        self.cache: dict[Path, _ParsedFile] = {}
        self.triangles: list[NDArray[np.float64]] = []
        self.studs: list[LDrawPlacement] = []

    def walk(self, file: Path, matrix: NDArray[np.float64], inverted: bool, stack: tuple[Path, ...]) -> None:
        """Add ``file``'s polygons placed by ``matrix`` (4, 4, LDU, LDraw axes; ``inverted``: its
        winding is mirrored) and those of its references; ``stack`` holds the files above it."""
        if file not in self.cache:
            self.cache[file] = _parse(file)
        parsed = self.cache[file]
        for what, index in parsed.order:
            if what == "poly":
                vertices = parsed.polygons[index] @ matrix[:3, :3].T + matrix[:3, 3]
                if parsed.certified and inverted:
                    vertices = vertices[::-1]
                self.triangles.append(vertices[[0, 1, 2]])
                if len(vertices) == 4:
                    self.triangles.append(vertices[[0, 2, 3]])
            else:
                self._reference(file, parsed.references[index], matrix, inverted, stack)

    def _reference(self, file: Path, ref: _Reference, matrix: NDArray[np.float64], inverted: bool,
                   stack: tuple[Path, ...]) -> None:
        """Follow one reference of ``file``: record a stud placement, and walk the child file."""
        try:
            child = self.resolver.find(ref.name, file)
        except LDrawMissingFileError as error:
            raise LDrawMissingFileError(ref.name, file, ref.line, error.searched) from None
        if child in stack:
            raise LDrawError(f"{file}, line {ref.line}: reference cycle through '{ref.name}'")
        if len(stack) >= _MAX_DEPTH:
            raise LDrawError(f"{file}, line {ref.line}: references nested deeper than {_MAX_DEPTH}")
        child_matrix = matrix @ ref.matrix
        child_inverted = inverted ^ ref.invert ^ bool(np.linalg.det(ref.matrix[:3, :3]) < 0)
        if self.pattern.match(child.name.lower()) is not None:
            source = f"{file.name}:{ref.line}"
            metric = _TO_ZUP @ child_matrix @ _TO_ZUP.T
            metric[:3, 3] *= LDU_METRES
            self.studs.append(LDrawPlacement(child.name.lower(), metric, _stud_pose(metric, source), source))
            if not self.expand_studs:
                return
        self.walk(child, child_matrix, child_inverted, (*stack, child))


__all__ = [
    "LDRAW_TO_ZUP",
    "LDU_METRES",
    "STUD_PATTERN",
    "LDrawError",
    "LDrawFormatError",
    "LDrawGeometry",
    "LDrawMissingFileError",
    "LDrawPlacement",
    "load_ldraw",
]
