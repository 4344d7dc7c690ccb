"""The one rule for every command that writes a folder: fresh, ``overwrite`` or ``resume``.

A command that writes a folder (``simulate``, ``crossval``, ``decode``, ``fit``, ``apply``,
``segment``, ``calibrate``) claims it with :func:`claim_folder` before any work starts:

- **fresh** (the default): the folder must not exist or be empty; anything else is refused,
  and the message names ``--overwrite`` (and ``--resume`` where the command can finish a run);
- **overwrite**: the folder is removed first, but only when it holds factorasm output (one of
  :data:`OUTPUT_MARKERS`: a run's ``config.json``, a dataset's ``dataset.json``, a pipeline's
  ``pipeline.json``, ...); a folder of anything else is never removed;
- **resume** (where the command supports it): the folder must hold factorasm output, and the
  command finishes the run there (each runner checks that its configuration is the same one).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from factorasm.errors import FactorasmError

DEFAULT_RUNS = Path("runs")
"""The folder, relative to the current one, under which commands put their default output
folders: ``runs/COMMAND/NAME``."""
OUTPUT_MARKERS = ("config.json", "summary.csv", "states.csv", "pipeline.json", "seeds.csv", "ablation.csv",
                  "apply.json", "dataset.json", "chosen.json", "seed_*/config.json")
"""Paths (glob patterns, relative to the folder) of which a factorasm output folder holds at
least one: a run's configuration or tables, decoded states, a pipeline, a dataset (a twin), a
calibration's choice, or the per-seed runs of ``crossval --seeds``."""


class OutputFolderError(FactorasmError):
    """A folder a command would write is not fresh and may not be replaced or resumed."""


def holds_output(path: str | Path) -> bool:
    """Whether the folder ``path`` holds factorasm output (one of :data:`OUTPUT_MARKERS`)."""
    path = Path(path)
    return any(next(path.glob(marker), None) is not None for marker in OUTPUT_MARKERS)


def claim_folder(path: str | Path, overwrite: bool = False, resume: bool | None = None, option: str = "--out",
                 absent: bool = False) -> Path:
    """Claim the output folder ``path`` by the rule of the module docstring and return it.

    ``resume`` is ``None`` for a command that cannot finish an earlier run (its messages do
    not offer ``--resume``), else whether to resume. ``option`` is the flag that names the
    folder, for the messages. ``absent``: the writer creates the folder in one rename (a
    pipeline), so an empty folder is removed too. Raises :class:`OutputFolderError`.
    """
    path = Path(path)
    if overwrite and resume:
        raise OutputFolderError(f"--overwrite replaces {path} and --resume finishes the run there: pass one of them")
    if not path.exists():
        return path
    if not path.is_dir():
        raise OutputFolderError(f"{option} {path} is a file, not a folder; choose another {option}")
    if not any(path.iterdir()):
        if absent:
            path.rmdir()
        return path
    markers = ", ".join(OUTPUT_MARKERS)
    if overwrite or resume:
        if not holds_output(path):
            action = "--overwrite replaces only factorasm's output" if overwrite else "there is no run to resume"
            raise OutputFolderError(f"{path} holds no factorasm results (none of {markers}); {action}: "
                                    f"choose another {option}")
        if overwrite:
            shutil.rmtree(path)
        return path
    offer = "--overwrite to replace it" + (", --resume to finish the run there" if resume is not None else "")
    raise OutputFolderError(f"{path} already exists and is not empty; pass {offer}, or choose another {option}")
