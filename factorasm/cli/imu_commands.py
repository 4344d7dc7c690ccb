"""The IMU connection classifier's commands: ``train-imu`` and ``imu-assembly``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from factorasm.cli import options
from factorasm.errors import FactorasmError

DEFAULT_MODEL = "duplo_blocks"


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare ``train-imu`` and ``imu-assembly`` on the subcommand table ``commands``."""
    train = commands.add_parser(
        "train-imu", help="cross-validate the IMU connection classifier (the paper's TCN) on a blocks dataset",
        description="k folds over every video; in each, 25%% of the training videos (drawn by --seed) choose the "
                    "epoch and calibrate the odds. Writes each fold's classifier, every video's out-of-fold "
                    "connection odds, and the paper's connection table (summary.csv) beside the training-free "
                    "detector's. The recipe (inputs, rate, network, training) is the model file's "
                    "[factors.imu_connection.classifier] table; the options below override it.")
    options.data_argument(train, "a blocks dataset folder (IMU tables and labels)")
    options.out_option(train, "results folder", required=True)
    options.folder_rule_options(train, resume=True)
    options.model_option(train, default=DEFAULT_MODEL)
    train.add_argument("--folds", type=int, default=5, help="number of folds (default %(default)s, the paper's)")
    train.add_argument("--fold-seed", type=int, default=0, metavar="N",
                       help="deal the folds' videos from a permutation drawn by N (default %(default)s)")
    train.add_argument("--seed", type=int, default=0, help="seed of the validation draws, weights, dropout and "
                                                           "pair draws (default %(default)s)")
    train.add_argument("--inputs", choices=["magnitudes", "relative"], default=None,
                       help="the pair inputs (default: the model file's, else magnitudes, the paper's)")
    train.add_argument("--rate-hz", type=float, default=None, help="classifier samples per second (default: the "
                                                                    "model file's, else 10)")
    train.add_argument("--epochs", type=int, default=None, help="training epochs (default: the model file's, else 15)")
    train.add_argument("--device", default="cpu", help="torch device (default %(default)s; 'cuda' where present)")
    train.add_argument("--executor", choices=["local", "dask"], default="local", help="where folds run")
    options.workers_option(train, default=1, what="folds trained at once, each on cores/workers torch threads; "
                                                   "1: one after another in this process")
    train.add_argument("--scheduler", default=None, help="dask scheduler address (default: a LocalCluster)")
    train.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    train.set_defaults(run=_train_imu)

    rows = commands.add_parser(
        "imu-assembly", help="the IMU-only row of the paper's blocks ablation from a train-imu run",
        description="Keyframed videos, leave one video out, ground-truth segments, no sequence model: each "
                    "segment's state is the vocabulary state the imu_connection factor scores highest; edit score "
                    "of the assembly states, mean +/- std over videos.")
    options.data_argument(rows, "the blocks dataset folder train-imu ran on")
    rows.add_argument("--run", type=Path, required=True, dest="run_folder", help="a train-imu --out folder")
    options.json_option(rows)
    rows.set_defaults(run=_imu_assembly)


def _train_imu(args: argparse.Namespace) -> int:
    from factorasm.assembly import load_model
    from factorasm.executors import make_executor
    from factorasm.experiments.imu_connections import recipe_plan, train_imu
    from factorasm.experiments.run_folders import claim_folder

    overrides = {"inputs": args.inputs, "rate_hz": args.rate_hz, "epochs": args.epochs}
    plan = recipe_plan(load_model(args.model), args.data, overrides, folds=args.folds, seed=args.seed,
                       fold_seed=args.fold_seed, device=args.device)
    claim_folder(args.out, overwrite=args.overwrite, resume=args.resume, inputs=[args.data])
    with make_executor(args.executor, args.workers, args.scheduler) as executor:
        rows = train_imu(plan, args.out, executor, resume=args.resume, plots=not args.no_plots,
                         progress=options.progress)
    width = max(len(r["name"]) for r in rows)
    print(f"{'':{width}}  Accuracy       Precision      Recall         F1")
    for r in rows:
        print(f"{r['name']:{width}}  " + "  ".join(f"{r[m]:<13}" for m in ("accuracy", "precision", "recall", "f1")))
    print(f"results in {args.out}")
    return 0


def _imu_assembly(args: argparse.Namespace) -> int:
    from factorasm.experiments.imu_assembly import imu_only_rows

    if not (args.run_folder / "config.json").is_file():
        raise FactorasmError(f"--run {args.run_folder}: not a train-imu run folder (no config.json)")
    rows = imu_only_rows(args.data, args.run_folder)
    if args.json:
        print(json.dumps(rows))
    else:
        width = max(len(r["name"]) for r in rows)
        print(f"IMU only, ground-truth segments, no sequence model, {len(rows[0]['videos'])} keyframed videos "
              f"(leave one out): assembly edit score")
        for r in rows:
            print(f"{r['name']:{width}}  {r['edit']}")
    return 0
