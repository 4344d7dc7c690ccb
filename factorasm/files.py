"""Writing results safely: CSV text, atomic writes, and the library versions a result depends on.

Every output folder (runs, fitted pipelines, twins' records) writes through :func:`atomic_write`,
so a crashed run leaves either the old file or the new one, never half of one.
"""

from __future__ import annotations

import csv
import io
import os
import platform
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def csv_text(rows: Sequence[Sequence[object]]) -> str:
    """Rows as CSV text (``\\n`` line ends)."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows(rows)
    return buffer.getvalue()


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(handle, "w") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def library_versions() -> dict[str, str]:
    """The versions of the libraries whose numbers a run or a fitted pipeline depends on."""
    import gtsam
    import scipy
    import torch

    from factorasm import __version__

    return {"factorasm": __version__, "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "torch": torch.__version__,
            "gtsam": _gtsam_version(gtsam)}


def _gtsam_version(gtsam: object) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gtsam")
    except PackageNotFoundError:
        return str(getattr(gtsam, "__version__", "unknown"))
