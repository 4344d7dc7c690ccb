"""Cross-validation commands: ``crossval``, ``report``, ``calibrate``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from factorasm.cli import options
from factorasm.errors import FactorasmError
from factorasm.experiments.run_folders import DEFAULT_RUNS

CALIBRATION = "factorasm.experiments.calibration"


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare ``calibrate``, ``crossval`` and ``report`` on the subcommand table ``commands``."""
    _add_calibrate(commands)
    _add_crossval(commands)
    report = commands.add_parser("report", help="print a crossval run's tables as text and Markdown")
    report.add_argument("out", type=Path, help="a crossval --out folder")
    report.set_defaults(run=_report)


def _add_crossval(commands: argparse._SubParsersAction) -> None:
    crossval = commands.add_parser("crossval",
                                   help="cross-validate a model's factor on a dataset (the paper's protocol)")
    options.model_argument(crossval)
    options.data_option(crossval, "dataset folder (default: the synthetic twin, generated once into the cache)")
    options.out_option(crossval, "results folder (default runs/crossval/DATA/FACTOR-VOCABULARY-DECODING, DATA the "
                                 "--data folder's name or twin_seedN; runs/crossval/DATA/ablation with --ablation)")
    options.folder_rule_options(crossval, resume=True)
    options.factor_option(crossval)
    options.folds_option(crossval)
    crossval.add_argument("--fold-seed", type=int, default=None, metavar="N",
                          help="deal the k folds' videos from a permutation drawn by N instead of round-robin "
                               "(with --folds k)")
    options.fold_options(crossval)
    crossval.add_argument("--ablation", action="store_true",
                          help="run every factor of the model file with and without the sequence model")
    crossval.add_argument("--open", action="store_true", help="with --ablation: the open vocabulary too (slow)")
    crossval.add_argument("--executor", choices=["local", "dask"], default="local", help="where folds run")
    options.workers_option(crossval)
    crossval.add_argument("--scheduler", default=None, help="dask scheduler address (default: a LocalCluster)")
    crossval.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    crossval.add_argument("--segments", choices=["known", "joint"], default=None,
                          help="known: ground-truth segments and keyframes (the paper's blocks protocol, the default "
                               "for a blocks model); joint: joint segmentation of the full streams (the chair's; on "
                               "blocks, the IMU and every stored frame but the keyframes on a 1 s grid)")
    crossval.add_argument("--imu-run", type=Path, default=None, metavar="DIR",
                          help="blocks: a train-imu run of --data holding every video's out-of-fold connection odds "
                               "(default: OUT/inputs/imu, trained if missing)")
    crossval.add_argument("--image-run", type=Path, default=None, metavar="DIR",
                          help="blocks: an image-assembly run of --data holding every keyframe's image scores "
                               "(--segments joint: its stream scores, image-assembly --stream) (default: "
                               "OUT/inputs/image, scored if missing)")
    options.seed_option(crossval)
    crossval.add_argument("--seeds", type=options.seeds, default=(),
                          help="several twin seeds, comma-separated (e.g. 0,1,2,3,4): one run each in OUT/seed_N, "
                               "and OUT/seeds.csv with the spread over videos and over seeds")
    options.knob_option(crossval, "a difficulty knob of the synthetic twin")
    options.cache_option(crossval)
    options.plugin_option(crossval)
    crossval.set_defaults(run=_crossval)


def _add_calibrate(commands: argparse._SubParsersAction) -> None:
    calibrate = commands.add_parser("calibrate",
                                    help="fit the twin's knobs to the paper's figures on calibration seeds")
    calibrate.add_argument("dataset", choices=["ikea-chair"], help="which twin")
    options.model_option(calibrate, default="ikea_chair")
    options.out_option(calibrate, "results folder (default %(default)s)", default=DEFAULT_RUNS / "calibration")
    options.folder_rule_options(calibrate, resume=True)
    calibrate.add_argument("--seeds", type=options.seeds, default=options.Library(CALIBRATION, "CALIBRATION_SEEDS"),
                           help="calibration seeds, comma-separated, disjoint from the reported ones (default "
                                "%(default)s)")
    grid = calibrate.add_argument("--grid", action="append", default=None, metavar="NAME=V1,V2",
                                  help="values of one knob to try (repeatable; replaces the default grid, "
                                       "%(library_default)s)")
    grid.library_default = options.Library(CALIBRATION, "DEFAULT_GRID")  # shown by the help, read when shown
    options.knob_option(calibrate, "a knob held fixed for the whole grid")
    calibrate.add_argument("--factor", default=options.Library(CALIBRATION, "PAPER_FACTOR"),
                           help="the factor calibrated against (default %(default)s, the paper's)")
    options.workers_option(calibrate)
    options.cache_option(calibrate)
    options.plugin_option(calibrate)
    calibrate.set_defaults(run=_calibrate)


def _crossval(args: argparse.Namespace) -> int:
    from factorasm.executors import make_executor
    from factorasm.experiments.crossval_runs import crossval

    settings, knobs = options.fold_settings(args), options.knobs(args.knob)
    with make_executor(args.executor, args.workers, args.scheduler) as executor:
        runs = crossval(args.model, args.data, args.out, factor=args.factor, folds=str(args.folds),
                        fold_seed=args.fold_seed, settings=settings, seeds=args.seeds or args.seed, knobs=knobs, ablation=args.ablation,
                        open_vocabulary=args.open, cache=args.cache, plots=not args.no_plots,
                        overwrite=args.overwrite, resume=args.resume, executor=executor, segments=args.segments,
                        imu_run=args.imu_run, image_run=args.image_run, progress=options.progress)
    print(runs.text())
    return 0


def _report(args: argparse.Namespace) -> int:
    from factorasm.evaluation.report import report

    print(report(args.out))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from factorasm.executors import make_executor
    from factorasm.experiments.calibration import DEFAULT_GRID, calibrate
    from factorasm.experiments.simulate import twin_config

    texts = options.knobs(args.grid or [], "--grid", "NAME=V1,V2,...")
    grid = {name: _grid_values(name, values) for name, values in texts.items()}
    base = twin_config("ikea-chair", options.knobs(args.knob))
    with make_executor("local", args.workers) as executor:
        chosen = calibrate(args.model, args.out, executor, grid or DEFAULT_GRID, args.seeds, args.factor, base,
                           args.cache, options.progress, overwrite=args.overwrite, resume=args.resume)
    print(json.dumps(chosen, indent=1))
    return 0


def _grid_values(name: str, values: str) -> tuple[float, ...]:
    """``--grid NAME=V1,V2,...``'s values."""
    try:
        parsed = tuple(float(v) for v in values.split(",") if v.strip())
    except ValueError:
        raise FactorasmError(f"--grid takes NAME=V1,V2,..., got '{name}={values}'") from None
    if not parsed:
        raise FactorasmError(f"--grid {name}= lists no values; give NAME=V1,V2,...")
    return parsed
