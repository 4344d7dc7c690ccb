"""The image factor's command: ``image-assembly``."""

from __future__ import annotations

import argparse
import json

from factorasm.cli import options


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare ``image-assembly`` on the subcommand table ``commands``."""
    rows = commands.add_parser(
        "image-assembly", help="score every keyframe of a blocks dataset for every candidate state (template "
                               "registration, the pose-graph route, or both), and the VIDEO-only row of the paper's "
                               "blocks ablation",
        description="Each keyframed video is one task: every candidate state's components are registered to each "
                    "keyframe (the paper's masked sum of squared errors) and the scores are written to "
                    "OUT/image_scores/VIDEO.npz. Then, leave one video out, ground-truth segments, no sequence model: "
                    "each segment's state is the vocabulary state of highest image score; edit score of the assembly "
                    "states (mean +/- std over videos), how often the true state scores best, and, where the "
                    "dataset holds the simulation's truth, each visible part's registration error "
                    "(OUT/summary.json, OUT/registration.csv). The pose-graph route finds each brick alone, with a "
                    "covariance, and scores each state by the pose_graph factor over its stud joints "
                    "(OUT/pose_graph/); with both routes, OUT/routes.json sets them side by side.")
    options.data_argument(rows, "a blocks dataset folder (RGB-D frames, keyframes and labels)")
    options.out_option(rows, "results folder", required=True)
    options.folder_rule_options(rows, resume=True)
    rows.add_argument("--refine-share", type=float, default=None, metavar="R",
                      help="refine a component whose screened score reaches R of its ideal score (default: the "
                           "scorer's, 0.7; above 1: none)")
    rows.add_argument("--route", choices=["template", "pose-graph", "both"], default="both",
                      help="which route scores the states (default: both, and the table comparing them)")
    rows.add_argument("--stream", action="store_true",
                      help="also score every stored frame that is not a keyframe (OUT/stream_scores/VIDEO.npz, "
                           "template registration; the evidence of crossval --segments joint)")
    rows.add_argument("--executor", choices=["local", "dask"], default="local", help="where videos run")
    options.workers_option(rows, default=2, what="videos scored at once (1: one after another in this process)")
    rows.add_argument("--scheduler", default=None, help="dask scheduler address (default: a LocalCluster)")
    options.json_option(rows)
    rows.set_defaults(run=_image_assembly)


def _image_assembly(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from factorasm.executors import Executor, make_executor
    from factorasm.errors import FactorasmError
    from factorasm.experiments.image_assembly import ImagePlan, image_rows, score_images, score_stream_images
    from factorasm.experiments.pose_graph_route import DetectionPlan, detect_videos, pose_graph_rows, route_table
    from factorasm.experiments.run_folders import claim_folder
    from factorasm.factors.image.scenes import ImageScoreSettings

    if args.stream and args.route == "pose-graph":
        raise FactorasmError("--stream scores the stream by template registration; pass --route template or both")
    settings = ImageScoreSettings()
    if args.refine_share is not None:
        settings = replace(settings, refine_share=args.refine_share)
    claim_folder(args.out, overwrite=args.overwrite, resume=args.resume, inputs=[args.data])
    runs = []
    if args.route in ("template", "both"):
        runs.append(lambda executor: score_images(ImagePlan(str(args.data), settings), args.out, executor,
                                                  resume=args.resume, progress=options.progress))
    if args.route in ("pose-graph", "both"):
        runs.append(lambda executor: detect_videos(DetectionPlan(str(args.data), settings), args.out, executor,
                                                   resume=args.resume, progress=options.progress))
    if args.stream:
        runs.append(lambda executor: score_stream_images(ImagePlan(str(args.data), settings), args.out, executor,
                                                         resume=True, progress=options.progress))
    if args.workers == 1 and args.executor == "local":
        for run in runs:
            run(Executor())
    else:
        with make_executor(args.executor, args.workers, args.scheduler) as executor:
            for run in runs:
                run(executor)
    summaries = {}
    if args.route in ("template", "both"):
        summaries["template registration"] = image_rows(args.data, args.out)
    if args.route in ("pose-graph", "both"):
        summaries["pose graph"] = pose_graph_rows(args.data, args.out)
    if (args.out / "summary.json").is_file() and (args.out / "pose_graph" / "summary.json").is_file():
        route_table(args.out)  # both routes in this folder, from this call or an earlier one
    if args.json:
        print(json.dumps(summaries if len(summaries) > 1 else next(iter(summaries.values()))))
        return 0
    for route, summary in summaries.items():
        _print_route(route, summary)
    print(f"results in {args.out}")
    return 0


def _print_route(route: str, summary: dict) -> None:
    """One route's figures, as the README's tables give them."""
    print(f"{route}: VIDEO only, ground-truth segments, no sequence model, {summary['videos']} keyframed videos "
          f"(leave one out), {summary['states']} candidate states:")
    print(f"  assembly edit score       {summary['video_only_edit']}  (paper 43.5+/-23.0)")
    print(f"  true state scores best    {100 * summary['true_state_best']:.1f}% of {summary['true_state_best_of']} "
          f"keyframes ({100 * summary['true_state_best_shared']:.1f}% with ties shared)")
    print(f"  truth above its rivals    {100 * summary['stud_offset_precision']:.1f}% of "
          f"{summary['stud_offset_keyframes']} keyframes (same bricks joined, other studs)")
    hands = summary["by_hands"]
    if hands["hands"]["keyframes"] and hands["clear"]["keyframes"]:
        print(f"  hands over the model      {100 * hands['hands']['true_state_best_shared']:.1f}% "
              f"({hands['hands']['keyframes']} keyframes), clear {100 * hands['clear']['true_state_best_shared']:.1f}% "
              f"({hands['clear']['keyframes']})")
    mm, deg = summary["pose_error_mm"], summary["pose_error_deg"]
    if mm["median"] is not None:
        print(f"  pose error                {mm['median']:.2f} mm / {deg['median']:.2f} deg median, "
              f"{mm['p90']:.2f} mm / {deg['p90']:.2f} deg 90th percentile")
    if summary.get("refined_share"):
        mm, deg = summary["refined_pose_error_mm"], summary["refined_pose_error_deg"]
        print(f"  of the refined ({100 * summary['refined_share']:.0f}%)  {mm['median']:.2f} mm / "
              f"{deg['median']:.2f} deg median, {mm['p90']:.2f} mm / {deg['p90']:.2f} deg 90th percentile")
    if "detected_share" in summary:
        print(f"  bricks of the assembly found  {100 * summary['detected_share']:.0f}% of {summary['visible_parts']}")
    print(f"  seconds per keyframe      {summary['keyframe_s']['median']:.2f} median")
