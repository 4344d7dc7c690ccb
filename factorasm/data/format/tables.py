"""Numeric CSV tables, the building block of every stream file of the dataset format.

A table has a header of column names and rows of numbers; :func:`read_table` validates it (every
row complete and finite, timestamps non-decreasing) and :func:`write_rows` writes one with ``\\n``
line ends and every number as its ``repr`` (the shortest text that reads back to the same float).
Poses travel as ``x, y, z, qx, qy, qz, qw`` rows (:func:`poses_from_values`). The rules of each
file are in :mod:`factorasm.data.format.dataset`, the format's reference.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from factorasm.csvtables import read_records
from factorasm.errors import DatasetFormatError

QUATERNION_TOLERANCE = 1e-3
"""How far from 1 a quaternion's norm may be (it is then normalised)."""


class Table(dict):
    """Numeric columns by name (``{column: (K,) float64}``), and ``lines`` (K,), the file line of
    each row (blank lines skipped), for error messages."""

    lines: NDArray[np.int64]


def read_table(path: Path, required: Sequence[str] = ("timestamp",)) -> Table:
    """Numeric CSV columns by name; every row complete and finite, timestamps non-decreasing.

    A well-formed table (no blank line, every value a finite number) is parsed by numpy in one
    pass; anything else goes through the row-by-row reader, whose error names the line and the
    field, so both give the same arrays and the same errors."""
    return _read_table_fast(path, required) or _read_table_checked(path, required)


_BLANK_LINE = re.compile(rb"\n[ \t\r]*\n|^[ \t\r]*\n")


def _read_table_fast(path: Path, required: Sequence[str]) -> Table | None:
    """The table by ``np.loadtxt``, or ``None`` where the file needs the checked reader."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    first, _, body = data.partition(b"\n")
    header = [h.strip() for h in next(csv.reader([first.decode("utf-8", "replace")]), [])]
    if not header or any(c not in header for c in required) or len(set(header)) != len(header) \
            or "timestamp" not in header or not body.strip() or _BLANK_LINE.search(body) or b'"' in body:
        return None
    try:
        values = np.loadtxt(io.BytesIO(body), delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError:
        return None
    if values.shape[1] != len(header) or not np.isfinite(values).all():
        return None
    values = values.reshape(-1, len(header))
    if (np.diff(values[:, header.index("timestamp")]) < 0).any():
        return None
    table = Table((name, values[:, i].copy()) for i, name in enumerate(header))
    table.lines = np.arange(2, len(values) + 2, dtype=np.int64)
    return table


def _read_table_checked(path: Path, required: Sequence[str]) -> Table:
    header, records = read_records(path, required, DatasetFormatError)
    rows = []
    for line, fields in records:
        values = []
        for name, text in fields.items():
            try:
                value = float(text)
            except ValueError:
                raise DatasetFormatError(path, line, name, f"not a number: {text!r}") from None
            if not math.isfinite(value):
                raise DatasetFormatError(path, line, name, f"must be finite, got {text!r}")
            values.append(value)
        rows.append(values)
    values = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    table = Table((name, values[:, i]) for i, name in enumerate(header))
    table.lines = np.array([line for line, _ in records], dtype=np.int64)
    timestamp = table["timestamp"]
    backwards = np.flatnonzero(np.diff(timestamp) < 0)
    if backwards.size:
        k = int(backwards[0]) + 1
        raise DatasetFormatError(path, int(table.lines[k]), "timestamp",
                                 f"time goes back from {timestamp[k - 1]} to {timestamp[k]}: rows must be in time order")
    return table


def whole_numbers(path: Path, table: Table, name: str, low: int = 0, high: float = math.inf) -> NDArray[np.int64]:
    """The column ``name`` of ``table`` as integers in ``[low, high]``."""
    values = table[name]
    bad = np.flatnonzero((values != np.round(values)) | (values < low) | (values > high))
    if bad.size:
        allowed = f">= {low}" if math.isinf(high) else f"in {low}..{int(high)}"
        raise DatasetFormatError(path, int(table.lines[bad[0]]), name,
                                 f"must be an integer {allowed}, got {float(values[bad[0]])!r}")
    return values.astype(np.int64)


def write_rows(path: Path, header: Sequence[str], rows: Iterable[Iterable[int | float]]) -> None:
    """A CSV table of numbers written as ``repr`` (floats read back identical), ``\\n`` line ends."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(header)
        writer.writerows([repr(v) for v in row] for row in rows)


def poses_from_values(values: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """(K, 4, 4) from (K, 7) ``x, y, z, qx, qy, qz, qw``; None if a quaternion is not unit."""
    norm = np.linalg.norm(values[:, 3:], axis=1)
    if (np.abs(norm - 1.0) > QUATERNION_TOLERANCE).any():
        return None
    poses = np.tile(np.eye(4), (len(values), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(values[:, 3:] / norm[:, None]).as_matrix()
    poses[:, :3, 3] = values[:, :3]
    return poses

