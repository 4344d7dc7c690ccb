"""Commands with a fitted pipeline: ``fit``, ``apply``, ``decode``."""

from __future__ import annotations

import argparse
from pathlib import Path

from factorasm.cli import options


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare ``decode``, ``fit`` and ``apply`` on the subcommand table ``commands``."""
    decode = commands.add_parser("decode",
                                 help="fit on a dataset's other videos and decode one video (labelled or not)")
    options.model_argument(decode)
    options.data_option(decode, "dataset folder (default: the synthetic twin of --seed, as for crossval)")
    options.seed_option(decode)
    options.cache_option(decode)
    decode.add_argument("--video", required=True, help="the video to decode, e.g. p01_efficient")
    _fit_options(decode)
    options.out_option(decode, "folder for states.csv and VIDEO/frames.csv, labels.csv (the layout of apply)")
    options.folder_rule_options(decode)
    decode.set_defaults(run=_decode)

    fit = commands.add_parser("fit", help="fit a pipeline on a dataset's labelled videos and save it")
    options.model_argument(fit)
    options.data_option(fit, "dataset folder (videos without labels.csv are left out)", required=True)
    options.out_option(fit, "pipeline folder to write", required=True)
    options.folder_rule_options(fit)
    _fit_options(fit)
    fit.set_defaults(run=_fit)

    apply = commands.add_parser("apply", help="decode a dataset's videos, labelled or not, with a fitted pipeline")
    apply.add_argument("pipeline", type=Path, help="a folder written by `factorasm fit`")
    options.data_option(apply, "dataset folder", required=True)
    apply.add_argument("--video", action="append", default=[], help="only this video (repeatable; default: all)")
    options.out_option(apply, "results folder (default runs/apply/PIPELINE-DATA, after the pipeline's and the "
                              "dataset's folder names): states.csv, VIDEO/frames.csv, VIDEO/labels.csv, metrics.csv "
                              "for labelled videos")
    options.folder_rule_options(apply)
    apply.add_argument("--open-end", action="store_true",
                       help="recordings may stop in any state (lifts the end states counted at fit)")
    options.plugin_option(apply)
    apply.set_defaults(run=_apply)


def _fit_options(parser: argparse.ArgumentParser) -> None:
    """What ``fit`` and ``decode`` fit, and with how many workers."""
    options.factor_option(parser)
    options.fold_options(parser)
    options.workers_option(parser)
    options.plugin_option(parser)


def _decode(args: argparse.Namespace) -> int:
    from factorasm.executors import make_executor
    from factorasm.experiments.fit import decode_held_out

    settings = options.fold_settings(args)
    with make_executor("local", args.workers) as executor:
        decoded = decode_held_out(args.model, args.video, args.data, args.seed, args.cache, args.factor, settings,
                                  executor, args.out, args.overwrite, options.progress)
    print("\n".join(decoded.lines()))
    return 0


def _fit(args: argparse.Namespace) -> int:
    from factorasm.executors import make_executor
    from factorasm.experiments.fit import fit_and_save, fit_summary

    settings = options.fold_settings(args)
    with make_executor("local", args.workers) as executor:
        pipeline = fit_and_save(args.model, args.data, args.out, args.factor, settings, executor, args.overwrite,
                                options.progress)
    print(fit_summary(pipeline, args.out))
    return 0


def _apply(args: argparse.Namespace) -> int:
    from factorasm.experiments.apply import apply_saved_pipeline

    applied = apply_saved_pipeline(args.pipeline, args.data, args.out, args.video or None, args.open_end,
                                   args.overwrite, options.progress)
    print("\n".join(applied.lines()))
    return 0
