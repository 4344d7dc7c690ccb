"""The twins generated once per configuration into a cache folder, and reused."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from factorasm.twins.chair.twin import CHAIR_MODEL, simulate_ikea_chair
from factorasm.twins.chair.config import TwinConfig
from factorasm.twins.common.knobs import config_dict

TWINS = Path(__file__).parent
PACKAGE = TWINS.parent


def python_files(*folders: Path) -> tuple[Path, ...]:
    """Every ``.py`` file below ``folders`` (recursively), in a fixed order: a digest over a folder
    covers a module added to it without anyone listing it."""
    return tuple(sorted({path for folder in folders for path in folder.rglob("*.py")}))


CHAIR_FOLDERS = ("chair", "common")
"""The folders of ``twins/`` the chair twin's output depends on: its own and ``twins/common/``."""
BLOCKS_FOLDERS = ("blocks", "common")
"""The folders of ``twins/`` of the blocks twin's simulator and renderer: its own and ``twins/common/``."""
SHARED_FOLDERS = ("assembly", "geometry", "data/format")
"""What both twins' files also depend on (folders of the package): the assembly algebra, the
geometry and the format's writer."""


def twin_sources(folders: Sequence[str]) -> tuple[Path, ...]:
    """The ``.py`` files below ``twins/FOLDER`` for each of ``folders`` (:func:`python_files`),
    listed when called."""
    return python_files(*(TWINS / folder for folder in folders))


def shared_sources() -> tuple[Path, ...]:
    """The ``.py`` files of :data:`SHARED_FOLDERS`, listed when called."""
    return python_files(*(PACKAGE / folder for folder in SHARED_FOLDERS))


def cached_twin(seed: int = 0, config: TwinConfig | None = None, cache: str | Path | None = None,
                progress: Callable[[str], None] = lambda message: None) -> Path:
    """The IKEA-chair twin for ``seed`` and ``config`` (default :class:`TwinConfig`), generated
    once into the cache folder and reused (:func:`cached`)."""
    config = config or TwinConfig()
    return cached("ikea_chair_twin", seed, config_dict(config), CHAIR_MODEL, twin_sources(CHAIR_FOLDERS),
                  lambda staging: simulate_ikea_chair(staging, seed, config), cache, progress)


def cached_blocks_twin(seed: int = 0, config: Any = None, cache: str | Path | None = None, workers: int = 1,
                       progress: Callable[[str], None] = lambda message: None) -> Path:
    """The DUPLO blocks twin for ``seed`` and ``config`` (default
    :class:`~factorasm.twins.blocks.config.BlocksTwinConfig`), generated once with
    ``workers`` processes (the files do not depend on them) and reused (:func:`cached`)."""
    from factorasm.twins.blocks.config import BlocksTwinConfig
    from factorasm.twins.blocks.twin import BLOCKS_MODEL, simulate_duplo_blocks

    config = config or BlocksTwinConfig()
    return cached("duplo_blocks_twin", seed, config_dict(config), BLOCKS_MODEL, twin_sources(BLOCKS_FOLDERS),
                  lambda staging: simulate_duplo_blocks(staging, seed, config, workers=workers), cache, progress)


def cached(name: str, seed: int, knobs: dict[str, float], model: Path, sources: Sequence[Path],
           generate: Callable[[Path], object], cache: str | Path | None,
           progress: Callable[[str], None]) -> Path:
    """A twin generated once into the cache folder (``cache``, else ``$FACTORASM_CACHE``, else
    ``~/.cache/factorasm``) and reused. The folder name carries a digest of the knobs, the
    library version, the model file's bytes, the simulator's own ``sources`` and the modules both
    twins depend on (:func:`shared_sources`), so another
    configuration, release, clone or edit never reads a stale twin. Written to a temporary
    folder and renamed into place: an interrupted generation leaves nothing half-written."""
    from factorasm import __version__

    key = json.dumps({"knobs": knobs, "version": __version__, "model": hashlib.sha256(model.read_bytes()).hexdigest(),
                      "simulator": sources_digest([*sources, *shared_sources()])}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    root = Path(cache or os.environ.get("FACTORASM_CACHE") or Path.home() / ".cache" / "factorasm")
    target = root / f"{name}-seed{seed}-{digest}"
    if not (target / "dataset.json").exists():
        progress(f"generating the synthetic twin into {target}")
        root.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=root, prefix=".twin-"))
        generate(staging)
        try:
            os.replace(staging, target)
        except OSError:  # another run finished it first
            shutil.rmtree(staging, ignore_errors=True)
    return target


def simulator_digest() -> str:
    """A digest of the chair twin's source files: editing its simulator invalidates the cache
    (and the recorded calibration, whose ``config.json`` names the digest it was run with)."""
    return sources_digest(twin_sources(CHAIR_FOLDERS))


def sources_digest(sources: Sequence[Path]) -> str:
    """The first 12 hex digits of the SHA-256 of the files' paths (relative to the package) and
    bytes, in order: moving, adding or editing a module changes it."""
    digest = hashlib.sha256()
    for path in sources:
        digest.update(path.resolve().relative_to(PACKAGE.resolve()).as_posix().encode() + b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]
