"""Worker processes that cannot go wrong silently: a main-guard check before spawning, and
workers that end with their parent.

Spawned workers (the only start method that is safe with gtsam, torch and OpenCV state)
import the parent's main script again. A script without ``if __name__ == "__main__":`` then
starts workers from every worker, and the pool breaks with an error that names none of this.
:func:`check_main_guard` refuses first, naming the fix. :func:`exit_with_parent`, a pool's
worker initializer, ends a worker when its parent dies, so a killed run leaves no orphans.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import re
import sys
import threading
from pathlib import Path

from factorasm.errors import FactorasmError


def check_main_guard() -> None:
    """Refuse to spawn workers from a spawned child still importing its parent's main script
    (multiprocessing's own bootstrapping test: the script has no ``if __name__ ==
    "__main__":`` guard), or from a main script whose source has no such guard, with a
    :class:`FactorasmError` that says how to fix it. Interactive sessions, notebooks and
    ``python -m`` (no main file to re-run) pass."""
    main = sys.modules.get("__main__")
    advice = ("worker processes are spawned and import the main script again; put the script's code under "
              "`if __name__ == \"__main__\":` (or use workers=1)")
    if getattr(multiprocessing.current_process(), "_inheriting", False):  # a spawned child importing the script
        raise FactorasmError(f"workers were started while a worker process was still importing the main script: {advice}")
    path = getattr(main, "__file__", None)
    if path is None or getattr(main, "__spec__", None) is not None:  # interactive, or `python -m module`
        return
    try:
        source = Path(path).read_text()
    except OSError:
        return
    if not re.search(r"""^if\s+__name__\s*==\s*['"]__main__['"]\s*:""", source, re.MULTILINE):
        raise FactorasmError(f"{path} starts worker processes without a main guard: {advice}")


def exit_with_parent() -> None:
    """Worker initializer: a daemon thread that ends this process when its parent dies."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="factorasm-parent-watch").start()
