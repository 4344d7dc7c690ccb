"""The one rule for every command that writes a folder: fresh, ``overwrite`` or ``resume``.

A command that writes a folder (``simulate``, ``crossval``, ``decode``, ``fit``, ``apply``,
``segment``, ``calibrate``) claims it with :func:`claim_folder` before any work starts:

- **fresh** (the default): the folder must not exist or be empty; anything else is refused,
  and the message names ``--overwrite`` (and ``--resume`` where the command can finish a run);
- **overwrite**: the folder is replaced, but only when it holds factorasm output: one of
  :data:`OUTPUT_MARKERS`, each a file name *and* the content factorasm writes there (a run's
  ``config.json`` records factorasm's version, a dataset's ``dataset.json`` says its format, a
  table starts with factorasm's header), so a folder of other files that happen to share a
  name (a ``config.json`` of one's own) is never removed. Writers that rename a finished folder
  into place (pipelines, segmenters) claim with ``replace_later``: the old folder stays until the
  new one is complete, so a fit that fails loses nothing;
- **resume** (where the command supports it): the folder must hold factorasm output, and the
  command finishes the run there (each runner checks that its configuration is the same one).

Whatever the flags, an output folder may not be, lie inside, or contain a folder the command
reads (``inputs``: its dataset, its pipeline): ``--out`` pointed at the data is refused before
anything is written.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from factorasm.errors import FactorasmError
from factorasm.files import atomic_write

DEFAULT_RUNS = Path("runs")
"""The folder, relative to the current one, under which commands put their default output
folders: ``runs/COMMAND/NAME``."""


def _json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def _recorded_by_factorasm(path: Path) -> bool:
    """A JSON object whose ``versions`` record factorasm's (runs, applied folders) or whose keys
    are a calibration's (``simulator``, ``knobs``)."""
    document = _json(path)
    if not isinstance(document, dict):
        return False
    versions = document.get("versions")
    return (isinstance(versions, dict) and "factorasm" in versions) or {"simulator", "knobs"} <= set(document)


def _format(prefix: str) -> Callable[[Path], bool]:
    def check(path: Path) -> bool:
        document = _json(path)
        return isinstance(document, dict) and str(document.get("format", "")).startswith(prefix)
    return check


def _calibration_choice(path: Path) -> bool:
    document = _json(path)
    return isinstance(document, dict) and {"knobs", "loss", "paper"} <= set(document)


def _header(start: str) -> Callable[[Path], bool]:
    def check(path: Path) -> bool:
        try:
            with path.open() as handle:
                return handle.readline().startswith(start)
        except (OSError, UnicodeDecodeError):
            return False
    return check


@dataclass(frozen=True)
class Marker:
    """A file (a glob relative to the folder) whose content ``holds`` says factorasm wrote it."""

    pattern: str
    holds: Callable[[Path], bool]

    def found_in(self, folder: Path) -> bool:
        return any(self.holds(path) for path in folder.glob(self.pattern) if path.is_file())


OUTPUT_MARKERS = (
    Marker("config.json", _recorded_by_factorasm),                    # a run, a segment run, a calibration
    Marker("seed_*/config.json", _recorded_by_factorasm),             # crossval over seeds
    Marker("ablation/*/config.json", _recorded_by_factorasm),         # an ablation's cells
    Marker("seed_*/ablation/*/config.json", _recorded_by_factorasm),  # an ablation over seeds
    Marker("apply.json", _recorded_by_factorasm),
    Marker("dataset.json", _format("factorasm-dataset")),
    Marker("pipeline.json", _format("factorasm-pipeline")),
    Marker("chosen.json", _calibration_choice),
    Marker("summary.csv", _header("name,Accuracy,")),
    Marker("states.csv", _header("state,name,")),
    Marker("seeds.csv", _header("cell,seeds,")),
    Marker("ablation.csv", _header("factor,decoding,vocabulary,")),
)
"""What a factorasm output folder holds at least one of: a run's configuration (also the
per-seed and per-cell runs of ``crossval --seeds`` / ``--ablation``, even interrupted ones),
an applied folder's record, a dataset (a twin), a pipeline, a calibration's choice, or one of
the tables the runners write."""

MARKER_NAMES = ", ".join(marker.pattern for marker in OUTPUT_MARKERS)


class OutputFolderError(FactorasmError):
    """A folder a command would write is not fresh and may not be replaced or resumed."""


def holds_output(path: str | Path) -> bool:
    """Whether the folder ``path`` holds factorasm output (one of :data:`OUTPUT_MARKERS`)."""
    return any(marker.found_in(Path(path)) for marker in OUTPUT_MARKERS)


def claim_folder(path: str | Path, overwrite: bool = False, resume: bool | None = None, option: str = "--out",
                 absent: bool = False, inputs: Sequence[str | Path] = (), replace_later: bool = False) -> Path:
    """Claim the output folder ``path`` by the rule of the module docstring and return it.

    ``resume`` is ``None`` for a command that cannot finish an earlier run (its messages do
    not offer ``--resume``), else whether to resume. ``option`` is the flag that names the
    folder, for the messages. ``absent``: the writer creates the folder in one rename (a
    pipeline), so an empty folder is removed too. ``inputs``: folders the command reads, which
    the output may not overlap. ``replace_later``: with ``overwrite``, check but do not remove
    the folder (its writer replaces it once the new one is complete). Raises
    :class:`OutputFolderError`.
    """
    path = Path(path)
    if overwrite and resume:
        raise OutputFolderError(f"--overwrite replaces {path} and --resume finishes the run there: pass one of them")
    _refuse_overlap(path, inputs, option)
    if not path.exists():
        return path
    if not path.is_dir():
        raise OutputFolderError(f"{option} {path} is a file, not a folder; choose another {option}")
    if not any(path.iterdir()):
        if absent:
            path.rmdir()
        return path
    if overwrite or resume:
        if not holds_output(path):
            action = "--overwrite replaces only factorasm's output" if overwrite else "there is no run to resume"
            raise OutputFolderError(f"{path} holds no factorasm results (none of {MARKER_NAMES}, as factorasm "
                                    f"writes them); {action}: choose another {option}")
        if overwrite and not replace_later:
            shutil.rmtree(path)
        return path
    offer = "--overwrite to replace it" + (", --resume to finish the run there" if resume is not None else "")
    raise OutputFolderError(f"{path} already exists and is not empty; pass {offer}, or choose another {option}")


def _refuse_overlap(path: Path, inputs: Sequence[str | Path], option: str) -> None:
    """Refuse an output folder that is, lies inside or contains one of the folders read."""
    out = path.resolve()
    for folder in inputs:
        read = Path(folder).resolve()
        if out == read or read in out.parents or out in read.parents:
            raise OutputFolderError(f"{option} {path} overlaps {folder}, which this command reads: writing there "
                                    f"could replace its input; choose another {option}")


def record_run_config(out: Path, config: dict[str, object], resume: bool, error: type[FactorasmError],
                      what: str = "a run") -> None:
    """Create ``out`` with ``out/config.json`` for this ``config`` (and ``out/folds/``), or, on
    ``resume``, check that the run already there had the same one (all but ``versions``).
    Refusals raise ``error`` naming the keys that differ."""
    path = out / "config.json"
    config = json.loads(json.dumps(config, default=str))  # as it reads back
    if path.exists():
        earlier = json.loads(path.read_text())
        if not resume:
            raise error(f"{out} already holds {what}; pass --resume to finish it, --overwrite to replace it, "
                        f"or choose another --out")
        changed = sorted(k for k in {*config, *earlier} if k != "versions" and earlier.get(k) != config.get(k))
        if changed:
            raise error(f"{out} holds {what} with another configuration (differs in: {', '.join(changed)}); "
                        f"pass --overwrite to replace it, or choose another --out")
    (out / "folds").mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(config, indent=1, default=str))
