"""The image factor's command: ``image-assembly``."""

from __future__ import annotations

import argparse
import json

from factorasm.cli import options


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare ``image-assembly`` on the subcommand table ``commands``."""
    rows = commands.add_parser(
        "image-assembly", help="score every keyframe of a blocks dataset for every candidate state by template "
                               "registration, and the VIDEO-only row of the paper's blocks ablation",
        description="Each keyframed video is one task: every candidate state's components are registered to each "
                    "keyframe (the paper's masked sum of squared errors) and the scores are written to "
                    "OUT/image_scores/VIDEO.npz. Then, leave one video out, ground-truth segments, no sequence model: "
                    "each segment's state is the vocabulary state of highest image score; edit score of the assembly "
                    "states (mean +/- std over videos), how often the true state scores best, and, where the "
                    "dataset holds the simulation's truth, each visible part's registration error "
                    "(OUT/summary.json, OUT/registration.csv).")
    options.data_argument(rows, "a blocks dataset folder (RGB-D frames, keyframes and labels)")
    options.out_option(rows, "results folder", required=True)
    options.folder_rule_options(rows, resume=True)
    rows.add_argument("--refine-share", type=float, default=None, metavar="R",
                      help="refine a component whose screened score reaches R of its ideal score (default: the "
                           "scorer's, 0.7; above 1: none)")
    rows.add_argument("--executor", choices=["local", "dask"], default="local", help="where videos run")
    options.workers_option(rows, default=2, what="videos scored at once (1: one after another in this process)")
    rows.add_argument("--scheduler", default=None, help="dask scheduler address (default: a LocalCluster)")
    options.json_option(rows)
    rows.set_defaults(run=_image_assembly)


def _image_assembly(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from factorasm.executors import Executor, make_executor
    from factorasm.experiments.image_assembly import ImagePlan, image_rows, score_images
    from factorasm.experiments.run_folders import claim_folder
    from factorasm.factors.image.scenes import ImageScoreSettings

    settings = ImageScoreSettings()
    if args.refine_share is not None:
        settings = replace(settings, refine_share=args.refine_share)
    claim_folder(args.out, overwrite=args.overwrite, resume=args.resume, inputs=[args.data])
    plan = ImagePlan(str(args.data), settings)
    if args.workers == 1 and args.executor == "local":
        score_images(plan, args.out, Executor(), resume=args.resume, progress=options.progress)
    else:
        with make_executor(args.executor, args.workers, args.scheduler) as executor:
            score_images(plan, args.out, executor, resume=args.resume, progress=options.progress)
    summary = image_rows(args.data, args.out)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"VIDEO only, ground-truth segments, no sequence model, {summary['videos']} keyframed videos (leave one "
          f"out), {summary['states']} candidate states:")
    print(f"  assembly edit score       {summary['video_only_edit']}  (paper {summary['video_only_edit_paper']})")
    print(f"  true state scores best    {100 * summary['true_state_best']:.1f}% of {summary['true_state_best_of']} "
          f"keyframes")
    if summary["visible_parts"]:
        mm, deg = summary["pose_error_mm"], summary["pose_error_deg"]
        print(f"  registration error        {mm['median']:.2f} mm / {deg['median']:.2f} deg median, "
              f"{mm['p90']:.2f} mm / {deg['p90']:.2f} deg 90th percentile ({summary['visible_parts']} visible parts)")
        if summary["refined_share"]:
            mm, deg = summary["refined_pose_error_mm"], summary["refined_pose_error_deg"]
            print(f"  of the refined ({100 * summary['refined_share']:.0f}%)  {mm['median']:.2f} mm / "
                  f"{deg['median']:.2f} deg median, {mm['p90']:.2f} mm / {deg['p90']:.2f} deg 90th percentile")
    print(f"results in {args.out}")
    return 0
