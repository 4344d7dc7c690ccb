"""``factorasm crossval`` as a function: cross-validation on a dataset, or on synthetic twins
drawn from one seed or several, into a default or given output folder.

:func:`crossval` claims the output folder (:func:`~factorasm.experiments.run_folders.claim_folder`:
fresh, ``overwrite`` or ``resume``), then runs :func:`~factorasm.experiments.crossval.run_crossval`
(or, with ``ablation``, :func:`~factorasm.experiments.crossval.run_ablation`) once per dataset:

- ``data`` given: that dataset, into ``out``;
- ``seeds`` an integer: the chair twin of that seed (generated once into the cache,
  :func:`~factorasm.twins.cached_twin`), into ``out``;
- ``seeds`` a sequence: one twin per seed, each run into ``out/seed_N``, and ``out/seeds.csv``
  (:func:`~factorasm.evaluation.seeds.write_seed_table`) with the spread over videos and over seeds.

Figures on the twin's calibration seeds (:data:`~factorasm.experiments.calibration.CALIBRATION_SEEDS`)
are not held out; ``progress`` says so when a run uses one.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from factorasm.assembly import load_model
from factorasm.assembly.modelfile import resolve_model_path
from factorasm.errors import FactorasmError
from factorasm.evaluation.report import report
from factorasm.evaluation.seeds import write_seed_table
from factorasm.executors import Executor
from factorasm.experiments.blocks_runs import BLOCKS_CALIBRATION_SEEDS, blocks_crossval, is_blocks_model
from factorasm.experiments.calibration import CALIBRATION_SEEDS
from factorasm.experiments.crossval import CrossvalPlan, chosen_factor, run_ablation, run_crossval
from factorasm.experiments.run_folders import DEFAULT_RUNS, claim_folder
from factorasm.experiments.simulate import twin_config
from factorasm.pipelines.protocol import FoldSettings
from factorasm.twins import cached_twin

Progress = Callable[[str], None]


def default_out(data: str | Path | None, seeds: int | Sequence[int], cell: str) -> Path:
    """``runs/crossval/DATA/CELL``: DATA the dataset folder's name, or ``twin_seedN`` (seeds
    joined by ``-``); one folder per configuration, so another factor or dataset never collides."""
    where = Path(data).resolve().name if data is not None else "twin_seed" + "-".join(map(str, _seed_list(seeds)))
    return DEFAULT_RUNS / "crossval" / where / cell


def cell_name(factor: str, settings: FoldSettings, ablation: bool = False) -> str:
    """``FACTOR-VOCABULARY-DECODING`` (``segmental`` or ``framewise``), or ``ablation``."""
    if ablation:
        return "ablation"
    return f"{factor}-{settings.vocabulary}-{'segmental' if settings.sequence_model else 'framewise'}"


@dataclass(frozen=True)
class CrossvalRuns:
    """What :func:`crossval` ran: the output folder, the seeds over which it ran (``None``: one
    run written to ``out`` itself), the run folder of each cell (a factor, or an ablation cell's
    name) and seed, and the ``seeds.csv`` rows (header first) when it ran over seeds."""

    out: Path
    seeds: tuple[int, ...] | None
    cells: dict[str, dict[int, Path]] = field(default_factory=dict)
    seed_rows: list[list[str]] | None = None

    def text(self) -> str:
        """The results as the command prints them: the run's tables
        (:func:`~factorasm.evaluation.report.report`), or the seed table."""
        if self.seed_rows is None:
            return report(self.out)
        return "\n".join([f"over seeds {', '.join(map(str, self.seeds or ()))}: mean+/-std over videos "
                          f"(+/-std over seeds)", *(",".join(row) for row in self.seed_rows)])


def crossval(model: str | Path, data: str | Path | None = None, out: str | Path | None = None, *,
             factor: str | None = None, folds: str = "loo", fold_seed: int | None = None,
             settings: FoldSettings | None = None,
             seeds: int | Sequence[int] = 0, knobs: Mapping[str, str] | None = None, ablation: bool = False,
             open_vocabulary: bool = False, cache: str | Path | None = None, plots: bool = True,
             overwrite: bool = False, resume: bool = False, executor: Executor | None = None,
             segments: str | None = None, imu_run: str | Path | None = None, image_run: str | Path | None = None,
             progress: Progress = lambda message: None) -> CrossvalRuns:
    """Cross-validate ``factor`` of the model file ``model`` (a path or a shipped model's name;
    default its first factor) as the module docstring says, the folds on ``executor`` (entered
    by the caller; default this process). ``folds``: ``"loo"`` or a number k of round-robin
    folds (``fold_seed``: dealt from a seeded permutation instead); ``knobs`` set the twin's difficulty (twins only); ``ablation`` runs every factor of
    the model file with and without the sequence model (``open_vocabulary``: over both
    vocabularies). A model file that declares a factor of the blocks streams runs the blocks
    experiment instead (:func:`_blocks`: ``segments``, ``imu_run`` and ``image_run`` are its).
    Returns what ran; its :meth:`CrossvalRuns.text` is what the command prints."""
    model = resolve_model_path(model).resolve()
    executor = executor or Executor()
    if is_blocks_model(load_model(model)):
        chair_only = {"--factor": factor is not None, "--ablation": ablation, "--open": open_vocabulary,
                      "--knob": bool(knobs), "--seeds": not isinstance(seeds, int),
                      "fold settings (--w-obs-grid, --durations, ...)": settings not in (None, FoldSettings())}
        given = [name for name, used in chair_only.items() if used]
        if given:
            raise FactorasmError(f"{given[0]} applies to the chair's cross-validation; the blocks experiment "
                                 f"({model.name}) fuses every factor its model file declares and writes its ablation "
                                 f"itself")
        return _blocks(model, data, out, folds, fold_seed, seeds, segments or "known", imu_run, image_run, cache,
                       plots, overwrite, resume, executor, progress)
    if segments not in (None, "joint"):
        raise FactorasmError(f"--segments {segments}: the chair's cross-validation segments the streams jointly "
                             f"(--segments joint); known segments are the blocks experiment's protocol")
    if imu_run is not None or image_run is not None:
        raise FactorasmError("--imu-run and --image-run give a blocks run its evidence; this model declares no "
                             "blocks factor")
    settings = settings or FoldSettings()
    factor = chosen_factor(model, factor)
    over_seeds = not isinstance(seeds, int)
    if data is not None and over_seeds:
        raise FactorasmError("--seeds draws synthetic twins; it cannot apply to --data")
    if data is not None and knobs:
        raise FactorasmError("--knob sets the synthetic twin's difficulty; it cannot apply to --data")
    config = twin_config("ikea-chair", knobs) if data is None else None
    out = Path(out) if out is not None else default_out(data, seeds, cell_name(factor, settings, ablation))
    claim_folder(out, overwrite, resume, inputs=[data] if data is not None else ())
    held = sorted(set(_seed_list(seeds)) & set(CALIBRATION_SEEDS))
    if data is None and held:
        progress(f"note: seeds {held} are the twin's calibration seeds; figures on them are not held out")
    runs = CrossvalRuns(out, tuple(seeds) if over_seeds else None)
    start = time.perf_counter()
    for seed in _seed_list(seeds):
        dataset = cached_twin(seed, config, cache, progress) if data is None else data
        plan = CrossvalPlan(model, Path(dataset).resolve(), factor, folds, settings, plots, fold_seed)
        _run_one(plan, out / f"seed_{seed}" if over_seeds else out, seed, runs.cells, executor, ablation,
                 open_vocabulary, resume, progress)
    progress(f"finished in {time.perf_counter() - start:.1f} s; results in {out}")
    if over_seeds:
        return CrossvalRuns(out, runs.seeds, runs.cells, write_seed_table(out, runs.cells))
    return runs


def _blocks(model: Path, data: str | Path | None, out: str | Path | None, folds: str, fold_seed: int | None,
            seed: int, segments: str, imu_run: str | Path | None, image_run: str | Path | None,
            cache: str | Path | None, plots: bool, overwrite: bool, resume: bool, executor: Executor,
            progress: Progress) -> CrossvalRuns:
    """The blocks experiment (:func:`~factorasm.experiments.blocks_runs.blocks_crossval`)."""
    out = Path(out) if out is not None else default_out(data, seed, f"{load_model(model).name}-{segments}")
    if data is None and seed in BLOCKS_CALIBRATION_SEEDS:
        progress(f"note: seed {seed} is the blocks twin's calibration seed; figures on it are not held out")
    start = time.perf_counter()
    blocks_crossval(model, None if data is None else Path(data), out, folds=folds, fold_seed=fold_seed, seed=seed,
                    segments=segments, imu_run=None if imu_run is None else Path(imu_run),
                    image_run=None if image_run is None else Path(image_run),
                    cache=None if cache is None else Path(cache), plots=plots, overwrite=overwrite, resume=resume,
                    executor=executor, progress=progress)
    progress(f"finished in {time.perf_counter() - start:.1f} s; results in {out}")
    return CrossvalRuns(out, None)


def _run_one(plan: CrossvalPlan, out: Path, seed: int, cells: dict[str, dict[int, Path]], executor: Executor,
             ablation: bool, open_vocabulary: bool, resume: bool, progress: Progress) -> None:
    """One dataset's run (or ablation) into ``out``; records its run folders in ``cells``."""
    if not ablation:
        run_crossval(plan, out, executor, resume, progress)
        cells.setdefault(plan.factor_name, {})[seed] = out
        return
    factors = list(load_model(plan.model).factor_specs)
    run_ablation(plan, out, executor, factors, ("closed", "open") if open_vocabulary else ("closed",), resume, progress)
    for cell in sorted((out / "ablation").iterdir()):
        cells.setdefault(cell.name, {})[seed] = cell


def _seed_list(seeds: int | Sequence[int]) -> list[int]:
    return [seeds] if isinstance(seeds, int) else list(seeds)
