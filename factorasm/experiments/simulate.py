"""``factorasm simulate`` as a function: write a synthetic twin into a claimed folder.

:func:`simulate_twin` claims the folder first (:func:`~factorasm.experiments.run_folders.claim_folder`):
a fresh folder, or ``overwrite`` (only a folder that holds factorasm output, e.g. a dataset's
``dataset.json``), or, for the DUPLO blocks twin only, ``resume``: finish a twin of the same seed
and knobs whose generation stopped (the blocks simulator writes each video as it finishes and
refuses a folder holding another seed's or knobs' twin); ``resume`` into a folder that holds no
blocks twin (a chair twin, one's own recordings) is refused before anything is written. The chair twin is written at once, so
it has no ``resume``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

from factorasm.errors import FactorasmError
from factorasm.experiments.run_folders import OutputFolderError, claim_folder
from factorasm.text import counted
from factorasm.twins import simulate_ikea_chair
from factorasm.twins.blocks.config import BlocksTwinConfig
from factorasm.twins.blocks.twin import simulate_duplo_blocks
from factorasm.twins.chair.config import TwinConfig

BLOCKS_RECORD = Path("truth") / "config.json"
"""What an unfinished blocks twin holds (its seed and knobs, written before its first video)."""
TWINS = ("ikea-chair", "duplo-blocks")
"""The twins :func:`simulate_twin` writes, by the names the command line uses."""


@dataclass(frozen=True)
class SimulatedTwin:
    """A written twin: which one, its folder, its seed and how many videos it holds."""

    twin: str
    root: Path
    seed: int
    videos: int

    def line(self) -> str:
        return f"wrote {counted(self.videos, 'video')} of the {self.twin} twin to {self.root} (seed {self.seed})"


def twin_config(twin: str, knobs: Mapping[str, str] | None = None,
                small: bool = False) -> TwinConfig | BlocksTwinConfig:
    """The config of ``twin`` with ``knobs`` (names and values as text) set; ``small`` (blocks
    only): a 4-video twin whose share of keyframed videos ``--knob videos=N`` keeps."""
    knobs = dict(knobs or {})
    try:
        if twin == "ikea-chair":
            return TwinConfig.with_knobs(knobs)
        base = asdict(BlocksTwinConfig.small() if small else BlocksTwinConfig())
        if "videos" in knobs and "keyframed_videos" not in knobs:  # keep the share of keyframed videos
            base["keyframed_videos"] = round(float(knobs["videos"]) * base["keyframed_videos"] / base["videos"])
        return BlocksTwinConfig.with_knobs({**{k: str(v) for k, v in base.items()}, **knobs})
    except ValueError as error:
        raise FactorasmError(str(error)) from None


def simulate_twin(twin: str, out: str | Path, seed: int = 0, knobs: Mapping[str, str] | None = None,
                  small: bool = False, workers: int | None = None, overwrite: bool = False, resume: bool = False,
                  bar: bool = True) -> SimulatedTwin:
    """Write the twin ``twin`` (one of :data:`TWINS`) of ``seed`` with ``knobs`` to ``out``,
    claimed as the module docstring says. Blocks only: ``small`` (:func:`twin_config`),
    ``workers`` videos generated at once (default one per core), ``resume``, and ``bar`` a tqdm
    progress bar over the videos."""
    if twin not in TWINS:
        raise FactorasmError(f"no twin {twin!r}; twins: {', '.join(TWINS)}")
    if twin == "ikea-chair" and (small or workers is not None or resume):
        raise FactorasmError("--small, --workers and --resume are options of the duplo-blocks twin")
    if workers is not None and workers < 1:
        raise FactorasmError(f"--workers must be >= 1, got {workers}")
    config = twin_config(twin, knobs, small)
    claim_folder(out, overwrite, resume if twin == "duplo-blocks" else None)
    if resume and any(Path(out).iterdir()) and not (Path(out) / BLOCKS_RECORD).is_file():
        raise OutputFolderError(f"{out} holds no blocks twin to finish (no {BLOCKS_RECORD}); --resume finishes only "
                                f"the duplo-blocks twin whose generation stopped: pass --overwrite to replace the "
                                f"folder's factorasm output, or choose another --out")
    if isinstance(config, TwinConfig):
        root = simulate_ikea_chair(out, seed, config)
        return SimulatedTwin(twin, root, seed, 2 * config.participants)
    root = simulate_duplo_blocks(out, seed, config, workers=workers or _cores(), progress=_bar if bar else _silent)
    return SimulatedTwin(twin, root, seed, int(config.videos))


def _cores() -> int:
    return os.cpu_count() or 1


def _bar(videos: Iterator, total: int) -> Iterator:
    from tqdm import tqdm

    return tqdm(videos, total=total, unit="video", desc="duplo-blocks")


def _silent(videos: Iterator, total: int) -> Iterator:
    return videos
