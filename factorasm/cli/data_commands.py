"""Commands on datasets: ``simulate``, ``check``, ``audit``, ``stats``, ``plot``, ``assembly101``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from factorasm.cli import options


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare the dataset commands on the subcommand table ``commands``."""
    _add_simulate(commands)

    check = commands.add_parser("check", help="validate a dataset folder and print a summary of it")
    options.data_argument(check)
    options.model_option(check, default=None)
    check.set_defaults(run=_check)

    audit = commands.add_parser("audit", help="measure what a dataset's geometry (marker poses) and IMU clicks give "
                                              "away about its labels")
    options.data_argument(audit)
    audit.add_argument("--tol-m", type=float, default=0.03, help="joint tolerance in metres (default %(default)s)")
    audit.add_argument("--tol-deg", type=float, default=10.0, help="joint tolerance in degrees (default %(default)s)")
    options.json_option(audit)
    audit.set_defaults(run=_audit)

    stats = commands.add_parser("stats", help="a blocks dataset's figures beside the paper's (videos, unique "
                                              "assemblies, occlusion during actions)")
    options.data_argument(stats)
    options.json_option(stats)
    stats.set_defaults(run=_stats)

    plot = commands.add_parser("plot", help="plot one video of a dataset: part positions and true segments "
                                            "(a blocks video: keyframes, depth, IMUs)")
    options.data_argument(plot)
    plot.add_argument("--video", required=True, help="video name, e.g. p01_efficient")
    options.out_option(plot, "PNG file to write", required=True)
    plot.set_defaults(run=_plot)

    a101 = commands.add_parser("assembly101", help="replay Assembly101 attach/detach logs, print counts")
    a101.add_argument("directory", type=Path, help="folder of Assembly101 sequence CSV files")
    a101.set_defaults(run=_assembly101)


def _add_simulate(commands: argparse._SubParsersAction) -> None:
    simulate = commands.add_parser("simulate", help="write a synthetic dataset in the dataset format")
    twins = options.Library("factorasm.experiments.simulate", "TWINS")
    simulate.add_argument("dataset", choices=twins, metavar="TWIN", help="which twin: %(choices)s")
    options.out_option(simulate, "folder to write: missing or empty, unless --overwrite (or, duplo-blocks, "
                                 "--resume)", required=True)
    options.folder_rule_options(simulate, resume=True)
    options.seed_option(simulate, "random seed")
    options.knob_option(simulate, "a knob of the twin's config (TwinConfig for ikea-chair, BlocksTwinConfig for "
                                  "duplo-blocks), e.g. dropout=0.3")
    simulate.add_argument("--small", action="store_true",
                          help="duplo-blocks: a 4-video twin for tests (2 keyframed); --knob videos=N keeps the share")
    options.workers_option(simulate, default=None, what="duplo-blocks: videos generated at once in processes")
    simulate.set_defaults(run=_simulate)


def _simulate(args: argparse.Namespace) -> int:
    from factorasm.experiments.simulate import simulate_twin

    twin = simulate_twin(args.dataset, args.out, args.seed, options.knobs(args.knob), args.small, args.workers,
                         args.overwrite, args.resume)
    print(twin.line())
    return 0


def _check(args: argparse.Namespace) -> int:
    from factorasm.experiments.dataset_reports import dataset_summary

    print("\n".join(dataset_summary(args.data, args.model).lines()))
    return 0


def _audit(args: argparse.Namespace) -> int:
    from factorasm.experiments.dataset_reports import audit_folder

    result = audit_folder(args.data, args.tol_m, args.tol_deg)
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0


def _stats(args: argparse.Namespace) -> int:
    from factorasm.twins.blocks.statistics import blocks_statistics, format_statistics

    figures = blocks_statistics(args.data)
    print(json.dumps(figures) if args.json else format_statistics(figures))
    return 0


def _plot(args: argparse.Namespace) -> int:
    from factorasm.experiments.dataset_reports import plot_dataset_video

    print(f"wrote {plot_dataset_video(args.data, args.video, args.out)}")
    return 0


def _assembly101(args: argparse.Namespace) -> int:
    from factorasm.data.readers.assembly101 import coverage_report

    print(json.dumps(coverage_report(args.directory), indent=1))
    return 0
