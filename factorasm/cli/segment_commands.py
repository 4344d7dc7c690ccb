"""``factorasm segment``: cross-validate, fit and save (``--save``), or apply (``--pipeline``) a
segmenter of framewise classifier scores."""

from __future__ import annotations

import argparse
from pathlib import Path

from factorasm.cli import options

SEGMENTER = "factorasm.pipelines.segmenter"


class _Renamed(argparse.Action):
    """An option that was renamed: using it is an error that names its new name."""

    def __init__(self, option_strings: list[str], dest: str, renamed: str, why: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=1, help=argparse.SUPPRESS, **kwargs)
        self.renamed, self.why = renamed, why

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: object,
                 option_string: str | None = None) -> None:
        parser.error(f"{option_string} is now {self.renamed} ({self.why}); did you mean {self.renamed}?")


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare ``segment`` on the subcommand table ``commands``."""
    segment = commands.add_parser(
        "segment", help="segment framewise classifier scores with the semi-Markov layer (cross-validated, "
                        "beside raw argmax and an HMM), or fit/apply a segmenter")
    options.data_argument(segment, "a folder of scores (mapping.txt, scores/, groundTruth/; see the README) or an "
                                   "IKEA ASM export (gt_segments.csv.gz)")
    segment.add_argument("--format", choices=["scores", "ikea-asm"], default=None,
                         help="the folder's layout (default: ikea-asm where gt_segments.csv.gz exists)")
    segment.add_argument("--classifier", default=None, help="ikea-asm: which classifier's outputs")
    segment.add_argument("--scores", choices=["log", "probabilities"], default=None,
                         help="scores layout: what the score files hold (required there)")
    segment.add_argument("--background", default=None,
                         help="class left out of edit and F1 (default: NA for ikea-asm, none otherwise)")
    _settings_options(segment)
    options.folds_option(segment)
    segment.add_argument("--fold-seed", type=int, default=0, metavar="N",
                         help="k folds: the seed that deals the sorted video names into folds (default %(default)s); "
                              "the folds never depend on the order the videos are listed in")
    methods = options.Library("factorasm.experiments.segmentation", "DEFAULT_METHODS")
    segment.add_argument("--methods", type=options.names, default=methods,
                         help="comma-separated, of the ladder argmax, hmm, hmm-blocks (the HMM on the segmenter's "
                              "blocks and bias), semi-markov-uniform, semi-markov, and true-boundaries (a diagnostic "
                              "that reads the test labels' boundaries; default %(default)s)")
    segment.add_argument("--select", action="append", default=[], metavar="NAME=V1,V2,...",
                         help="choose this setting per fold by nested cross-validation on the fold's training "
                              "videos (repeatable; every combination is tried): downsample, durations, learn_bias "
                              "(true,false), transition_smoothing, duration_smoothing")
    segment.add_argument("--select-folds", type=int, default=3, metavar="K",
                         help="inner folds of --select (default %(default)s)")
    options.workers_option(segment)
    options.out_option(segment, "results folder (default runs/segment/DATA-CLASSIFIER)")
    options.folder_rule_options(segment, resume=True)
    segment.add_argument("--no-plots", action="store_true", help="skip the timeline and reliability PNGs")
    segment.add_argument("--no-marginals", action="store_true",
                         help="do not write marginals/METHOD/VIDEO.npy (the per-frame posteriors; float32, "
                              "4 bytes per frame and class and method)")
    segment.add_argument("--save", type=Path, default=None,
                         help="fit on every labelled video and save the segmenter to this folder (no cross-validation)")
    segment.add_argument("--pipeline", type=Path, default=None,
                         help="decode every video (labelled or not) with a segmenter saved by --save")
    segment.set_defaults(run=_segment)


def _settings_options(segment: argparse.ArgumentParser) -> None:
    """What a segmenter fits (:class:`~factorasm.pipelines.segmenter.SegmenterSettings`, whose
    defaults the options show)."""
    def setting(name: str) -> options.Library:
        return options.Library(SEGMENTER, "SegmenterSettings", name)

    segment.add_argument("--downsample", type=int, default=setting("downsample"),
                         help="frames per block decoded as one (default %(default)s)")
    segment.add_argument("--durations", default=setting("durations"),
                         help="duration family (histogram, poisson, negative_binomial, lognormal), uniform (no "
                              "duration term), or auto: the family of the best held-out likelihood "
                              "(default %(default)s)")
    segment.add_argument("--w-frame-grid", type=options.weights, default=options.Library(SEGMENTER, "W_FRAME_GRID"),
                         metavar="W1,W2,...",
                         help="per-frame observation weights w_frame tried on the training videos "
                              "(default %(default)s)")
    segment.add_argument("--w-obs-grid", action=_Renamed, renamed="--w-frame-grid",
                         why="segment's weights are per frame; crossval's --w-obs-grid weighs segments")
    segment.add_argument("--no-bias", action="store_true", help="do not learn the per-class bias")
    segment.add_argument("--learn-w-obs", action="store_true",
                         help="learn the observation weight by the CLL too, instead of the grid (see the README: "
                              "on correlated framewise scores it under-segments)")
    segment.add_argument("--learn-videos", type=int, default=setting("learn_videos"),
                         help="training videos the CLL learning uses, a seeded choice (default %(default)s)")
    options.seed_option(segment, "seed of that choice")


def _segment(args: argparse.Namespace) -> int:
    """Cross-validate (default), fit and save (--save), or apply (--pipeline) a segmenter."""
    from factorasm.errors import FactorasmError
    from factorasm.experiments.segment_runs import read_scored_dataset

    if args.save is not None and args.pipeline is not None:
        raise FactorasmError("--save fits a segmenter and --pipeline applies one: choose one")
    if args.resume and (args.save is not None or args.pipeline is not None):
        raise FactorasmError("--resume finishes a cross-validation run; --save and --pipeline start afresh")
    if args.pipeline is not None and args.background is not None:
        _check_background(args.pipeline, args.background)
        args.background = None  # the segmenter's, which it equals
    dataset = read_scored_dataset(args.data, args.format, args.classifier, args.scores, args.background)
    if args.pipeline is not None:
        from factorasm.experiments.segment_runs import apply_saved_segmenter

        applied = apply_saved_segmenter(args.pipeline, dataset, args.out, args.overwrite, options.progress)
        print("\n".join(applied.lines()))
    elif args.save is not None:
        from factorasm.experiments.segment_runs import fit_and_save_segmenter

        from factorasm.text import counted

        segmenter = fit_and_save_segmenter(dataset, args.save, _settings(args), args.overwrite, options.progress)
        print(f"segmenter fitted on {counted(len(segmenter.trained_on), 'video')}, saved to {args.save}")
    else:
        from factorasm.executors import make_executor
        from factorasm.experiments.segment_runs import segment_crossval

        from factorasm.pipelines.selection import parse_grid

        selection = parse_grid(args.select, args.select_folds) if args.select else None
        with make_executor("local", args.workers) as executor:
            run = segment_crossval(dataset, args.out, _settings(args), args.folds, args.methods, executor,
                                   args.overwrite, args.resume, not args.no_plots, options.progress, args.fold_seed,
                                   not args.no_marginals, selection)
        print("\n".join(run.lines()))
    return 0


def _check_background(pipeline: Path, background: str) -> None:
    """``--background`` with ``--pipeline``: allowed where it names the segmenter's own background
    class (chosen when it was fitted), else a :class:`~factorasm.errors.FactorasmError` naming both."""
    from factorasm.errors import FactorasmError
    from factorasm.pipelines.segmenter import load_segmenter

    segmenter = load_segmenter(pipeline)
    own = None if segmenter.background is None else segmenter.labels[segmenter.background]
    if background != own:
        raise FactorasmError(f"--background {background}: the segmenter in {pipeline} was fitted with background "
                             f"{own if own is not None else 'none'}; it is fixed at fitting (leave --background out)")


def _settings(args: argparse.Namespace):  # -> SegmenterSettings
    from factorasm.pipelines.segmenter import SegmenterSettings

    return SegmenterSettings(downsample=args.downsample, durations=args.durations,
                             w_frame_grid=tuple(args.w_frame_grid), learn_bias=not args.no_bias,
                             learn_w_obs=args.learn_w_obs, learn_videos=args.learn_videos, seed=args.seed)
