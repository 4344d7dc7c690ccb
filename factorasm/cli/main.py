"""The ``factorasm`` command line: ``factorasm SUBCOMMAND --help`` documents each one."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

from factorasm.assembly import AssemblyState, StateVocabulary, load_model, reachable_states, relabel
from factorasm.assembly.labels import actions_from_labels, parse_paper_label, read_labels, state_sequence
from factorasm.assembly.modelfile import resolve_model_path
from factorasm.errors import FactorasmError

DEFAULT_MODEL = Path("ikea_chair")
"""The shipped chair model, by name (a model argument is a file, or a shipped model's name)."""



def _demo(args: argparse.Namespace) -> int:
    from factorasm.twins import FINISHED_CHAIR

    model = load_model(args.model)
    print(f"model {model.name}: {model.description}")
    for part in model.part_names:
        part_type = model.type_of(part)
        print(f"  {part:<11} type {part_type.name:<10} contacts {', '.join(part_type.contact_names)}"
              f"  (symmetry group of order {len(part_type.group)})")
    rows = [parse_paper_label(text, start=10.0 * i, end=10.0 * i + 8.0) for i, text in enumerate(FINISHED_CHAIR)]
    states = state_sequence(rows, model)
    print("\nA build, one labelled edge per action; each action recovered as a state difference:")
    for k, (row, labelled) in enumerate(zip(rows, actions_from_labels(rows, model)), start=1):
        recovered = states[k] - states[k - 1]
        relation = "==" if recovered == labelled.action else "!="
        print(f"  s{k} = {row.paper_form():<48} s{k}-s{k-1} {relation} label  "
              f"components {len(states[k].components)}")
    final = states[-1]
    print(f"\nfinished chair: {len(final)} joints, one component; "
          f"T_left_side_right_side translation = {final.relative_pose('left_side', 'right_side')[:3, 3].round(3)} m")
    swapped = relabel(final, {"front_beam": "back_beam", "back_beam": "front_beam"})
    print(f"swapping the identical beams gives a different labelled state ({swapped != final}) "
          f"that is equivalent up to symmetry ({swapped.equivalent(final)})")
    start = time.perf_counter()
    reachable = StateVocabulary(model, reachable_states(model))
    elapsed = time.perf_counter() - start
    by_joints = Counter(len(state) for state in reachable)
    print(f"\nreachable from the empty state, up to symmetry: {len(reachable)} states "
          f"({elapsed:.1f} s); by number of joints: {dict(sorted(by_joints.items()))}")
    sub_assemblies = StateVocabulary(model, (AssemblyState.from_joints(model, subset) for subset in _subsets(final)))
    print(f"sub-assemblies of the finished chair, up to symmetry: {len(sub_assemblies)}; "
          f"states of this build: {len(StateVocabulary(model, states))}")
    return 0


def _subsets(state: AssemblyState):
    joints = sorted(state.joints)
    for mask in range(1 << len(joints)):
        yield [j for i, j in enumerate(joints) if mask >> i & 1]


def _states(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    start = time.perf_counter()
    states = list(reachable_states(model, max_states=args.max_states, max_actions=args.max_actions))
    elapsed = time.perf_counter() - start
    result = {
        "model": model.name,
        "states": len(states),
        "by_joint_count": {str(k): v for k, v in sorted(Counter(len(s) for s in states).items())},
        "seconds": round(elapsed, 3),
        "bounded_by": {"max_states": args.max_states, "max_actions": args.max_actions},
    }
    print(json.dumps(result, indent=1) if args.json else
          f"{result['states']} states ({elapsed:.1f} s); by joints {result['by_joint_count']}")
    return 0


def _labels(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    rows = read_labels(args.labels, model)
    states = state_sequence(rows, model, source=args.labels)
    for labelled, before, after in zip(actions_from_labels(rows, model, args.labels), states, states[1:]):
        print(f"[{labelled.start:8.2f}, {labelled.end:8.2f}] {after - before!r}")
    print(f"{len(states) - 1} actions, {len(StateVocabulary(model, states))} distinct states up to symmetry")
    return 0


def _assembly101(args: argparse.Namespace) -> int:
    from factorasm.data.readers.assembly101 import coverage_report

    report = coverage_report(args.directory)
    print(json.dumps(report, indent=1))
    return 0


def _simulate(args: argparse.Namespace) -> int:
    knobs = dict(_knob(text) for text in args.knob)
    if args.dataset == "duplo-blocks":
        return _simulate_blocks(args, knobs)
    from factorasm.twins import TwinConfig, simulate_ikea_chair

    if args.small or args.workers is not None:
        raise FactorasmError("--small and --workers are options of the duplo-blocks twin")
    try:
        config = TwinConfig.with_knobs(knobs)
    except ValueError as error:
        raise FactorasmError(str(error)) from None
    root = simulate_ikea_chair(args.out, args.seed, config)
    print(f"wrote {2 * config.participants} videos of the {args.dataset} twin to {root} (seed {args.seed})")
    return 0


def _simulate_blocks(args: argparse.Namespace, knobs: dict[str, str]) -> int:
    from dataclasses import asdict

    from tqdm import tqdm

    from factorasm.twins.blocks.config import BlocksTwinConfig
    from factorasm.twins.blocks.twin import simulate_duplo_blocks

    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    if workers < 1:
        raise FactorasmError(f"--workers must be >= 1, got {workers}")
    try:
        base = asdict(BlocksTwinConfig.small() if args.small else BlocksTwinConfig())
        if "videos" in knobs and "keyframed_videos" not in knobs:  # keep the share of keyframed videos
            base["keyframed_videos"] = round(float(knobs["videos"]) * base["keyframed_videos"] / base["videos"])
        config = BlocksTwinConfig.with_knobs({**{k: str(v) for k, v in base.items()}, **knobs})
    except ValueError as error:
        raise FactorasmError(str(error)) from None
    root = simulate_duplo_blocks(args.out, args.seed, config, workers=workers,
                                 progress=lambda videos, total: tqdm(videos, total=total, unit="video", desc="duplo-blocks"))
    print(f"wrote {int(config.videos)} videos of the duplo-blocks twin to {root} (seed {args.seed})")
    return 0


def _stats(args: argparse.Namespace) -> int:
    from factorasm.twins.blocks.statistics import blocks_statistics, format_statistics

    figures = blocks_statistics(args.data)
    print(json.dumps(figures) if args.json else format_statistics(figures))
    return 0


def _plot(args: argparse.Namespace) -> int:
    from factorasm.data.format.dataset import load_dataset
    from factorasm.experiments.plots import plot_video

    dataset = load_dataset(args.data)
    names = [v.name for v in dataset.videos]
    if args.video not in names:
        raise FactorasmError(f"no video {args.video!r} in {args.data}; videos: {', '.join(names)}")
    video = dataset.videos[names.index(args.video)]
    if video.imus or video.rgbd is not None:
        from factorasm.experiments.blocks_plots import plot_blocks_video

        path = plot_blocks_video(dataset, video, args.out)
    else:
        path = plot_video(dataset, video, args.out)
    print(f"wrote {path}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from factorasm.assembly.labels import state_sequence
    from factorasm.data.format.dataset import load_dataset

    dataset = load_dataset(args.data, model=args.model)
    labelled = [v for v in dataset.videos if v.labelled]
    lines = [(f"{dataset.root}: dataset {dataset.name!r}, model {dataset.model.name!r} ({dataset.model_path}), "
              f"{len(dataset.cameras)} cameras ({', '.join(dataset.cameras)}), "
              f"{sum(len(b) for b in dataset.bundles.values())} markers on {len(dataset.bundles)} parts")]
    states = StateVocabulary(dataset.model)
    for video in dataset.videos:
        detections = sum(len(t.timestamp) for t in video.markers.values())
        times = sorted({float(t) for table in video.markers.values() for t in table.timestamp})
        span = f"{times[0]:.1f}-{times[-1]:.1f} s" if times else "no detections"
        if video.labelled:
            sequence = state_sequence(video.labels, dataset.model, source=video.folder / "labels.csv")
            for state in sequence:
                states.add(state)
            labels = f"{len(sequence) - 1} labelled actions"
        else:
            labels = "unlabelled"
        streams = ""
        if video.rgbd is not None:
            streams += f", {len(video.rgbd)} RGB-D frames"
        if video.imus:
            streams += f", IMUs on {len(video.imus)} parts ({sum(len(t.timestamp) for t in video.imus.values())} samples)"
        if video.keyframes:
            streams += f", {len(video.keyframes)} keyframes"
        lines.append(f"  {video.name}: {len(times)} marker frames ({span}), {detections} detections{streams}, {labels}")
    lines.append(f"{len(dataset.videos)} videos, {len(labelled)} labelled; {len(states)} distinct states in the labels "
                 f"(up to symmetry); valid")
    print("\n".join(lines))
    return 0


def _audit(args: argparse.Namespace) -> int:
    from factorasm.data.format.dataset import load_dataset
    from factorasm.twins.common.audit import audit_dataset
    from factorasm.twins.common.imu_audit import audit_imu_boundaries

    dataset = load_dataset(args.data)
    has_markers = any(len(t.timestamp) for v in dataset.videos for t in v.markers.values())
    has_imus = any(v.imus for v in dataset.videos)
    if not has_markers and not has_imus:
        raise FactorasmError(f"{args.data}: no marker detections and no IMU tables: nothing to audit")
    result: dict[str, object] = {}
    if has_markers:
        result |= audit_dataset(dataset, args.tol_m, args.tol_deg).as_dict()
    if has_imus:
        result |= {f"imu_{k}": v for k, v in audit_imu_boundaries(dataset).items()}
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from factorasm.twins import TwinConfig
    from factorasm.experiments.calibration import DEFAULT_GRID, calibrate
    from factorasm.executors import make_executor

    grid = {} if args.grid else dict(DEFAULT_GRID)
    for text in args.grid:
        name, values = _knob(text)
        try:
            grid[name] = tuple(float(v) for v in values.split(",") if v.strip())
        except ValueError:
            raise FactorasmError(f"--grid takes NAME=V1,V2,..., got {text!r}") from None
        if not grid[name]:
            raise FactorasmError(f"--grid {name}= lists no values; give NAME=V1,V2,...")
    factors = list(load_model(args.model).factor_specs)
    if args.factor not in factors:
        raise FactorasmError(f"model file {args.model} declares no factor {args.factor!r}; "
                             f"it declares: {', '.join(factors)} (add a [factors.{args.factor}] table)")
    try:
        base = TwinConfig.with_knobs(dict(_knob(text) for text in args.knob))
    except ValueError as error:
        raise FactorasmError(str(error)) from None
    unknown = sorted(set(grid) - set(vars(base)))
    if unknown:
        raise FactorasmError(f"unknown twin knob {unknown[0]!r} in --grid; knobs: {', '.join(vars(base))}")
    with make_executor("local", args.workers) as executor:
        chosen = calibrate(args.model.resolve(), args.out, executor, grid, args.seeds, args.factor, base, args.cache,
                           lambda message: print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True))
    print(json.dumps(chosen, indent=1))
    return 0


def _knob(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep:
        raise FactorasmError(f"--knob takes NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


def _crossval(args: argparse.Namespace) -> int:
    from factorasm.twins import TwinConfig, cached_twin
    from factorasm.experiments.calibration import CALIBRATION_SEEDS
    from factorasm.experiments.crossval import CrossvalPlan, run_ablation, run_crossval
    from factorasm.executors import make_executor
    from factorasm.evaluation.report import report
    from factorasm.evaluation.seeds import write_seed_table

    progress = _progress
    factor = _first_factor(args.model, args.factor)
    factors = list(load_model(args.model).factor_specs)
    if args.seeds and args.data is not None:
        raise FactorasmError("--seeds draws synthetic twins; it cannot apply to --data")
    if args.data is None:
        try:
            config = TwinConfig.with_knobs(dict(_knob(text) for text in args.knob))
        except ValueError as error:
            raise FactorasmError(str(error)) from None
    elif args.knob:
        raise FactorasmError("--knob sets the synthetic twin's difficulty; it cannot apply to --data")
    settings = _fold_settings(args)
    seeds = args.seeds or (args.seed,)
    if args.out is None:  # one folder per configuration: another factor or dataset never collides
        where = Path(args.data).name if args.data is not None else "twin_seed" + "-".join(map(str, seeds))
        cell = "ablation" if args.ablation else \
            f"{factor}-{settings.vocabulary}-{'framewise' if args.framewise else 'segmental'}"
        args.out = Path("runs") / "crossval" / where / cell
    if args.overwrite and args.resume:
        raise FactorasmError("--overwrite starts afresh and --resume finishes a run: pass one of them")
    if args.overwrite:
        _fresh_folder(args.out, overwrite=True)
    if args.data is None and set(seeds) & set(CALIBRATION_SEEDS):
        progress(f"note: seeds {sorted(set(seeds) & set(CALIBRATION_SEEDS))} are the twin's calibration seeds; "
                 "figures on them are not held out")
    cells: dict[str, dict[int, Path]] = {}
    start = time.perf_counter()
    with make_executor(args.executor, args.workers, args.scheduler) as executor:
        for seed in seeds:
            data = cached_twin(seed, config, args.cache, progress) if args.data is None else args.data
            out = args.out / f"seed_{seed}" if args.seeds else args.out
            plan = CrossvalPlan(args.model.resolve(), Path(data).resolve(), factor, args.folds, settings, not args.no_plots)
            if args.ablation:
                run_ablation(plan, out, executor, factors, ("closed", "open") if args.open else ("closed",),
                             args.resume, progress)
                for cell in sorted((out / "ablation").iterdir()):
                    cells.setdefault(cell.name, {})[seed] = cell
            else:
                run_crossval(plan, out, executor, args.resume, progress)
                cells.setdefault(factor, {})[seed] = out
    progress(f"finished in {time.perf_counter() - start:.1f} s; results in {args.out}")
    if args.seeds:
        rows = write_seed_table(args.out, cells)
        print(f"over seeds {', '.join(map(str, seeds))}: mean+/-std over videos (+/-std over seeds)")
        print("\n".join(",".join(row) for row in rows))
    else:
        print(report(args.out))
    return 0


def _fold_settings(args: argparse.Namespace):
    """The fold settings the crossval, decode and fit options give."""
    from factorasm.pipelines.protocol import W_OBS_GRID, FoldSettings

    try:
        return FoldSettings(vocabulary=args.vocabulary, sequence_model=not args.framewise, outlier_nats=args.outlier_nats,
                            w_obs_grid=args.w_obs_grid or W_OBS_GRID, end_states=args.end_states)
    except ValueError as error:
        raise FactorasmError(str(error)) from None


def _model_text(path: Path) -> str:
    return resolve_model_path(path).read_text()


def _first_factor(model_path: Path, factor: str | None) -> str:
    names = list(load_model(model_path).factor_specs)
    if not names:
        raise FactorasmError(f"model file {model_path} declares no [factors.NAME] table to score with")
    chosen = factor or names[0]
    if chosen not in names:
        raise FactorasmError(f"model file {model_path} declares no factor {chosen!r}; "
                             f"it declares: {', '.join(names)} (add a [factors.{chosen}] table)")
    return chosen


def _progress(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


OUTPUT_MARKERS = ("config.json", "states.csv", "summary.csv", "pipeline.json", "seeds.csv", "ablation.csv", "apply.json")
"""Files one of factorasm's output folders holds: only such a folder is replaced by --overwrite."""


def _fresh_folder(path: Path, overwrite: bool, alternatives: str = "") -> None:
    """Refuse an existing output folder unless ``overwrite`` (then it is removed); a non-empty
    folder that holds no factorasm output is never removed."""
    import shutil

    if path.exists() and any(path.iterdir()):
        if not overwrite:
            raise FactorasmError(f"{path} already exists and is not empty; {alternatives}pass --overwrite or choose "
                                 f"another --out")
        if not any((path / name).exists() for name in OUTPUT_MARKERS):
            raise FactorasmError(f"{path} holds no factorasm results (none of {', '.join(OUTPUT_MARKERS)}); "
                                 f"--overwrite replaces only those: choose another --out")
        shutil.rmtree(path)


def _print_metrics(metrics: dict[str, dict[str, float]]) -> None:
    for row, values in metrics.items():
        print(f"{row}: accuracy {values['accuracy']:.1f}, edit {values['edit']:.1f}, overlap {values['overlap']:.1f}, "
              f"F1@50 {values['f1@50']:.1f}")


def _decode(args: argparse.Namespace) -> int:
    import dataclasses

    from factorasm.data.format.dataset import load_dataset
    from factorasm.evaluation.actions import ActionVocabulary, assembly_and_action_report
    from factorasm.experiments.apply import select_videos
    from factorasm.pipelines.corpus import frame_states
    from factorasm.executors import make_executor
    from factorasm.pipelines.pipeline import fit, predict
    from factorasm.experiments.predictions import PredictedVideo, state_name, with_truth, write_predictions
    from factorasm.segmental.segments import labels_to_segments

    factor = _first_factor(args.model, args.factor)
    if args.data is None:
        from factorasm.twins import cached_twin

        args.data = cached_twin(args.seed, cache=args.cache, progress=_progress)
    dataset = load_dataset(args.data, model=args.model)
    (video,) = select_videos(dataset, [args.video])
    others = dataclasses.replace(dataset, videos=[v for v in dataset.videos if v.name != args.video])
    if args.out is not None:
        _fresh_folder(args.out, args.overwrite)
    with make_executor("local", args.workers) as executor:
        pipeline = fit(others, _model_text(args.model), factor, _fold_settings(args), executor, _progress)
    times, predicted = predict(pipeline, dataset, video)
    print(f"{args.video}: {factor}, fitted on the {len(pipeline.trained_on)} other labelled videos "
          f"({len(pipeline.states)} states)")
    previous = None
    for state, first, last in labels_to_segments(predicted):
        step = "" if previous is None else f"  <- {pipeline.states[state] - pipeline.states[previous]!r}"
        print(f"  [{times[first]:7.1f}, {times[last]:7.1f}] s state {state:>3} ({state_name(pipeline.states[state])}){step}")
        previous = state
    states, true_index = pipeline.states, None
    if video.labelled:
        states, true_index = with_truth(pipeline.states, frame_states(dataset, video, times))
        _print_metrics(assembly_and_action_report(predicted, true_index, ActionVocabulary(states)))
    else:
        print(f"{args.video} has no labels.csv: no metrics")
    if args.out is not None:
        write_predictions(args.out, states, [PredictedVideo(video.name, times, predicted, true_index)])
        print(f"wrote {args.out}: states.csv, actions.csv, {video.name}/frames.csv and labels.csv")
    return 0


def _fit(args: argparse.Namespace) -> int:
    from factorasm.data.format.dataset import load_dataset
    from factorasm.executors import make_executor
    from factorasm.pipelines.pipeline import fit, save

    factor = _first_factor(args.model, args.factor)
    dataset = load_dataset(args.data, model=args.model)
    if args.out.exists() and not args.overwrite:
        raise FactorasmError(f"{args.out} already exists; pass --overwrite or choose another --out")
    with make_executor("local", args.workers) as executor:
        pipeline = fit(dataset, _model_text(args.model), factor, _fold_settings(args), executor, _progress)
    save(pipeline, args.out, overwrite=args.overwrite)
    crf = pipeline.fold.crf
    weights = "framewise argmax" if crf is None else f"w_obs {crf.w_obs:g}"
    print(f"fitted {factor} on {len(pipeline.trained_on)} videos: {len(pipeline.states)} states, "
          f"{', '.join(f'{k} {v:.4g}' for k, v in pipeline.fold.values.items()) or 'no fitted parameters'}, "
          f"{weights}; wrote {args.out}")
    return 0


def _apply(args: argparse.Namespace) -> int:
    from factorasm.data.format.dataset import load_dataset
    from factorasm.experiments.apply import apply_pipeline
    from factorasm.pipelines.pipeline import load

    pipeline = load(args.pipeline)
    if args.open_end:
        pipeline = pipeline.with_open_end()
    dataset = load_dataset(args.data, model=pipeline.model)
    out = args.out or Path("runs") / "apply" / f"{args.pipeline.name}-{dataset.name}"
    _fresh_folder(out, args.overwrite)
    metrics = apply_pipeline(pipeline, dataset, out, args.video or None, _progress)
    for video, rows in metrics.items():
        print(f"{video}:")
        _print_metrics(rows)
    print(f"wrote {out} ({len(metrics)} labelled of {len(args.video or dataset.videos)} videos scored)")
    return 0


def _report(args: argparse.Namespace) -> int:
    from factorasm.evaluation.report import report

    print(report(args.out))
    return 0


def _benchmarks_root() -> Path:
    """The source checkout this ``factorasm`` was imported from (the folder above the package)."""
    return Path(__file__).resolve().parents[1]


def _load_benchmarks(root: Path) -> ModuleType:
    """The ``benchmarks`` package beside ``factorasm/`` in the checkout ``root``.

    The benchmarks are not part of the library (an installed wheel does not ship them), so
    ``factorasm bench`` works from a source checkout only (an editable install or a clone on
    ``sys.path``); elsewhere a :class:`FactorasmError` says so. The package is loaded from its
    file, so no other top-level ``benchmarks`` module on ``sys.path`` can stand in for it.
    """
    import importlib.util

    init = root / "benchmarks" / "__init__.py"
    if not (init.is_file() and (root / "pyproject.toml").is_file()):
        raise FactorasmError(
            f"`factorasm bench` runs the benchmarks of a source checkout (benchmarks/ beside factorasm/), and "
            f"{root} has none: this factorasm is installed without its sources. Clone the repository and run "
            f"`pip install -e .` there to use `factorasm bench`")
    loaded = sys.modules.get("benchmarks")
    if loaded is not None:
        if Path(getattr(loaded, "__file__", None) or "").resolve() != init.resolve():
            raise FactorasmError(f"a different module named 'benchmarks' is already imported ({loaded.__file__}); "
                                 f"factorasm bench needs {init}")
        return loaded
    spec = importlib.util.spec_from_file_location("benchmarks", init, submodule_search_locations=[str(init.parent)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["benchmarks"] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules["benchmarks"]
        raise
    return module


def _segment(args: argparse.Namespace) -> int:
    """Cross-validate (default), fit and save (--save), or apply (--pipeline) a segmenter."""
    import dataclasses

    from factorasm.executors import make_executor
    from factorasm.experiments.segmentation import apply_segmenter, check_methods, cross_validate
    from factorasm.pipelines.segmenter import (
        SegmenterSettings,
        fit_segmenter,
        load_segmenter,
        save_segmenter,
    )

    if args.save is not None and args.pipeline is not None:
        raise FactorasmError("--save fits a segmenter and --pipeline applies one: choose one")
    if args.resume and args.overwrite:
        raise FactorasmError("--resume continues the run in --out and --overwrite replaces it: choose one")
    dataset = _scored_dataset(args)
    name = Path(dataset.source).resolve().name if Path(dataset.source).is_dir() else Path(dataset.source).resolve().parent.name
    run_name = f"{name}-{dataset.classifier}" if dataset.classifier != Path(dataset.source).name else name
    if args.pipeline is not None:
        if args.background is not None:
            raise FactorasmError("--background is the segmenter's (chosen when it was fitted); leave it out with --pipeline")
        segmenter = load_segmenter(args.pipeline)
        out = args.out or Path("runs") / "segment" / f"{args.pipeline.resolve().name}-{run_name}"
        _fresh_folder(out, args.overwrite)
        apply_segmenter(segmenter, dataset, out, _progress)
        _progress(f"predictions in {out / 'predictions'}")
        return 0
    _progress(f"{len(dataset.videos)} videos, {len(dataset.labels)} classes, background: "
              f"{'none' if dataset.background is None else dataset.labels[dataset.background]}")
    settings = SegmenterSettings(
        downsample=args.downsample, durations=args.durations, w_obs_grid=tuple(args.w_obs_grid),
        learn_bias=not args.no_bias, learn_w_obs=args.learn_w_obs, learn_videos=args.learn_videos, seed=args.seed)
    if args.save is not None:
        labelled = [v for v in dataset.videos if v.labelled]
        if not labelled:
            raise FactorasmError(f"{dataset.source}: no video has labels (groundTruth/VIDEO.txt); nothing to fit on")
        if len(labelled) < len(dataset.videos):
            _progress(f"left out {len(dataset.videos) - len(labelled)} unlabelled videos")
        segmenter = fit_segmenter(labelled, dataset.labels, dataset.background, settings, _progress)
        segmenter = dataclasses.replace(segmenter, classifier=dataset.classifier,
                                        data=str(Path(dataset.source).resolve()))
        save_segmenter(segmenter, args.save, args.overwrite)
        _progress(f"segmenter fitted on {len(labelled)} videos, saved to {args.save}")
        return 0
    methods = check_methods(args.methods.split(","))
    out = args.out or Path("runs") / "segment" / run_name
    if not args.resume:
        _fresh_folder(out, args.overwrite, "pass --resume to finish its run, ")
    with make_executor("local", args.workers) as executor:
        cross_validate(dataset, out, settings, args.folds, methods, executor, args.resume, not args.no_plots, _progress)
    _progress(f"results in {out} (summary.csv, per_video.csv, predictions/, plots/)")
    return 0


def _scored_dataset(args: argparse.Namespace):  # -> ScoredDataset
    """The scores ``factorasm segment`` reads: an IKEA ASM export or the documented layout."""
    from factorasm.data.readers.ikea_asm import GROUND_TRUTH, ikea_asm_classifiers, read_ikea_asm
    from factorasm.data.readers.scores import read_scores

    layout = args.format or ("ikea-asm" if (args.data / GROUND_TRUTH).is_file() else "scores")
    if layout == "ikea-asm":
        if args.classifier is None:
            raise FactorasmError(f"{args.data} is an IKEA ASM export: pass --classifier, one of "
                                 f"{', '.join(ikea_asm_classifiers(args.data)) or 'none (no *.segments_pred.csv.gz)'}")
        dataset = read_ikea_asm(args.data, args.classifier)
        return dataset.with_background(args.background) if args.background is not None else dataset
    if args.scores is None:
        raise FactorasmError("say what the score files hold: --scores log (log-probabilities or logits) or "
                             "--scores probabilities")
    return read_scores(args.data, args.scores, args.background)


def _bench(args: argparse.Namespace) -> int:
    """Load the checkout's benchmarks (:func:`_load_benchmarks`) and run the one named."""
    import importlib

    if args.repeats < 1:
        raise FactorasmError(f"--repeats must be >= 1, got {args.repeats}")
    root = _benchmarks_root()
    _load_benchmarks(root)
    bench = importlib.import_module(f"benchmarks.{args.name}")
    model = args.model
    if args.name == "symmetry":
        result = bench.bench_symmetry(model, args.max_states, args.seed, repeats=args.repeats)
    elif args.name == "score":
        result = bench.bench_score(model, args.seed, frames=args.frames or 8, repeats=args.repeats,
                                   max_actions=args.max_actions)
    elif args.name == "crossval":
        result = bench.bench_crossval(model, args.seed)
    elif args.name == "simulate":
        result = bench.bench_simulate(args.seed, args.videos, args.workers, args.repeats)
    elif args.name == "identify":
        result = bench.identification_report(model, args.seed, frames=args.frames or 600,
                                             max_actions=args.max_actions)
    else:
        result = bench.bench_decode(args.frames or 10_000, args.states, args.max_duration, args.successors, args.seed,
                                    args.batch, args.repeats, args.reference_sizes, args.peer_sizes, args.peer_timeout)
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0


def _shapes(text: str) -> tuple[tuple[int, int, int], ...]:
    """'1000x30x30,300x100x100' -> ((1000, 30, 30), (300, 100, 100)); '' -> ()."""
    try:
        shapes = tuple(tuple(int(v) for v in part.lower().split("x")) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated TxSxD sizes, got {text!r}") from error
    if any(len(shape) != 3 or min(shape) < 1 for shape in shapes):
        raise argparse.ArgumentTypeError(f"expected comma-separated TxSxD sizes of positive integers, got {text!r}")
    return shapes


def _seeds(text: str) -> tuple[int, ...]:
    """'0,1,2' -> (0, 1, 2): distinct seeds >= 0."""
    seeds = _sizes(text)
    if any(seed < 0 for seed in seeds) or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct comma-separated seeds >= 0, got {text!r}")
    return seeds


def _sizes(text: str) -> tuple[int, ...]:
    """'25,50,100' -> (25, 50, 100); '' -> ()."""
    try:
        return tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from error


def _plugin_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plugin", action="append", default=[], metavar="PATH_OR_MODULE",
                        help="a .py file or module whose import registers factors (repeatable)")


def _fold_options(parser: argparse.ArgumentParser) -> None:
    """What a fold fits, shared by crossval, decode and fit."""
    parser.add_argument("--vocabulary", choices=["closed", "open"], default="closed",
                        help="closed: states of the training labels (the paper); open: every reachable state")
    parser.add_argument("--framewise", action="store_true", help="decode by framewise argmax (no sequence model)")
    parser.add_argument("--outlier-nats", type=float, default=30.0,
                        help="most a frame can cost a state, in nats (default %(default)s; inf: no floor)")
    parser.add_argument("--w-obs-grid", type=_weights, default=None,
                        help="observation weights tried, comma-separated (default: nine from 0.002 to 1, "
                             "factorasm.pipelines.protocol.W_OBS_GRID)")
    parser.add_argument("--end-states", choices=["counted", "any"], default="counted",
                        help="counted: recordings end where the training videos ended (default, the paper's); "
                             "any: a recording may stop mid-assembly")


def _folds(text: str) -> str | int:
    """'loo' or an integer >= 2."""
    if text.strip().lower() == "loo":
        return "loo"
    try:
        folds = int(text)
    except ValueError:
        folds = 0
    if folds < 2:
        raise argparse.ArgumentTypeError(f"expected 'loo' or an integer >= 2, got {text!r}")
    return folds


def _weights(text: str) -> tuple[float, ...]:
    """'0.01,0.1,1' -> (0.01, 0.1, 1.0): weights > 0."""
    try:
        weights = tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from error
    if not weights or any(not w > 0 or w == float("inf") for w in weights):
        raise argparse.ArgumentTypeError(f"expected comma-separated finite weights > 0, got {text!r}")
    return weights


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="factorasm", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    demo = commands.add_parser("demo", help="tour the assembly algebra on the chair model")
    demo.add_argument("model", nargs="?", default=DEFAULT_MODEL, type=Path, help="model file (default %(default)s)")
    demo.set_defaults(run=_demo)

    states = commands.add_parser("states", help="enumerate the states reachable from the empty state")
    states.add_argument("model", type=Path, help="model file, e.g. models/duplo.toml")
    states.add_argument("--max-states", type=int, default=None, help="stop after this many states")
    states.add_argument("--max-actions", type=int, default=None, help="only states within this many actions")
    states.add_argument("--json", action="store_true", help="print one JSON object")
    states.set_defaults(run=_states)

    labels = commands.add_parser("labels", help="replay a labels.csv file on a model")
    labels.add_argument("model", type=Path)
    labels.add_argument("labels", type=Path)
    labels.set_defaults(run=_labels)

    simulate = commands.add_parser("simulate", help="write a synthetic dataset in the dataset format")
    simulate.add_argument("dataset", choices=["ikea-chair", "duplo-blocks"], help="which twin")
    simulate.add_argument("--out", type=Path, required=True, help="folder to write (created)")
    simulate.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    simulate.add_argument("--knob", action="append", default=[], metavar="NAME=VALUE",
                          help="a knob of the twin's config (TwinConfig for ikea-chair, BlocksTwinConfig for duplo-blocks), "
                               "e.g. dropout=0.3 (repeatable)")
    simulate.add_argument("--small", action="store_true",
                          help="duplo-blocks: a 4-video twin for tests (2 keyframed); --knob videos=N keeps the share")
    simulate.add_argument("--workers", type=int, default=None,
                          help="duplo-blocks: videos generated at once in processes (default: one per core)")
    simulate.set_defaults(run=_simulate)

    stats = commands.add_parser("stats", help="a blocks dataset's figures beside the paper's (videos, unique "
                                              "assemblies, occlusion during actions)")
    stats.add_argument("data", type=Path, help="dataset folder")
    stats.add_argument("--json", action="store_true", help="print one JSON object")
    stats.set_defaults(run=_stats)

    plot = commands.add_parser("plot", help="plot one video of a dataset: part positions and true segments")
    plot.add_argument("data", type=Path, help="dataset folder")
    plot.add_argument("--video", required=True, help="video name, e.g. p01_efficient")
    plot.add_argument("--out", type=Path, required=True, help="PNG file to write")
    plot.set_defaults(run=_plot)

    check = commands.add_parser("check", help="validate a dataset folder and print a summary of it")
    check.add_argument("data", type=Path, help="dataset folder")
    check.add_argument("--model", type=Path, default=None, help="model file or shipped name (default: the manifest's)")
    check.set_defaults(run=_check)

    audit = commands.add_parser("audit", help="measure what a dataset's geometry (marker poses) and IMU clicks give "
                                              "away about its labels")
    audit.add_argument("data", type=Path, help="dataset folder")
    audit.add_argument("--tol-m", type=float, default=0.03, help="joint tolerance in metres (default %(default)s)")
    audit.add_argument("--tol-deg", type=float, default=10.0, help="joint tolerance in degrees (default %(default)s)")
    audit.add_argument("--json", action="store_true", help="print one JSON object")
    audit.set_defaults(run=_audit)

    calibrate = commands.add_parser("calibrate", help="fit the twin's knobs to the paper's figures on calibration seeds")
    calibrate.add_argument("dataset", choices=["ikea-chair"], help="which twin")
    calibrate.add_argument("--model", type=Path, default=DEFAULT_MODEL, help="model file or shipped name (default %(default)s)")
    calibrate.add_argument("--out", type=Path, default=Path("runs") / "calibration", help="results folder (default %(default)s)")
    calibrate.add_argument("--seeds", type=_seeds, default=(100, 101),
                           help="calibration seeds, comma-separated, disjoint from the reported 0-4 (default 100,101)")
    calibrate.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2",
                           help="values of one knob to try (repeatable; replaces the default grid of "
                                "mate_fraction, hand_occlusion and dropout)")
    calibrate.add_argument("--knob", action="append", default=[], metavar="NAME=VALUE",
                           help="a knob held fixed for the whole grid (repeatable)")
    calibrate.add_argument("--factor", default="pairwise_translation", help="the factor calibrated against (default: the paper's)")
    calibrate.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s)")
    calibrate.add_argument("--cache", type=Path, default=None, help="where twins are cached")
    _plugin_option(calibrate)
    calibrate.set_defaults(run=_calibrate)

    crossval = commands.add_parser("crossval", help="cross-validate a model's factor on a dataset (the paper's protocol)")
    crossval.add_argument("model", type=Path, help="model file whose [factors.NAME] tables define the factors, or a shipped model's name (ikea_chair, duplo)")
    crossval.add_argument("--data", type=Path, default=None,
                          help="dataset folder (default: the synthetic twin, generated once into the cache)")
    crossval.add_argument("--out", type=Path, default=None,
                          help="results folder (default runs/crossval/DATA/FACTOR-VOCABULARY-DECODING, "
                               "DATA the --data folder's name or twin_seedN; runs/crossval/DATA/ablation with --ablation)")
    crossval.add_argument("--overwrite", action="store_true", help="delete --out's earlier run first")
    crossval.add_argument("--factor", default=None, help="factor to score with (default: the model file's first)")
    crossval.add_argument("--folds", default="loo", help="'loo' (leave one video out, default) or a number k")
    _fold_options(crossval)
    crossval.add_argument("--ablation", action="store_true",
                          help="run every factor of the model file with and without the sequence model")
    crossval.add_argument("--open", action="store_true", help="with --ablation: the open vocabulary too (slow)")
    crossval.add_argument("--executor", choices=["local", "dask"], default="local", help="where folds run")
    crossval.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s; 1: in process)")
    crossval.add_argument("--scheduler", default=None, help="dask scheduler address (default: a LocalCluster)")
    crossval.add_argument("--resume", action="store_true", help="finish a run in --out, keeping its finished folds")
    crossval.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    crossval.add_argument("--seed", type=int, default=0, help="seed of the synthetic twin (default %(default)s)")
    crossval.add_argument("--seeds", type=_seeds, default=(),
                          help="several twin seeds, comma-separated (e.g. 0,1,2,3,4): one run each in OUT/seed_N, "
                               "and OUT/seeds.csv with the spread over videos and over seeds")
    crossval.add_argument("--knob", action="append", default=[], metavar="NAME=VALUE",
                          help="a difficulty knob of the synthetic twin (repeatable)")
    crossval.add_argument("--cache", type=Path, default=None,
                          help="where the twin is cached (default $FACTORASM_CACHE or ~/.cache/factorasm)")
    _plugin_option(crossval)
    crossval.set_defaults(run=_crossval)

    decode = commands.add_parser("decode", help="fit on a dataset's other videos and decode one video (labelled or not)")
    decode.add_argument("model", type=Path, help="model file whose [factors.NAME] tables define the factors, or a shipped model's name (ikea_chair, duplo)")
    decode.add_argument("--data", type=Path, default=None,
                        help="dataset folder (default: the synthetic twin of --seed, as for crossval)")
    decode.add_argument("--seed", type=int, default=0, help="seed of the synthetic twin (default %(default)s)")
    decode.add_argument("--cache", type=Path, default=None, help="where the twin is cached")
    decode.add_argument("--video", required=True, help="the video to decode, e.g. p01_efficient")
    decode.add_argument("--factor", default=None, help="factor to score with (default: the model file's first)")
    _fold_options(decode)
    decode.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s; 1: in process)")
    decode.add_argument("--out", type=Path, default=None,
                        help="folder for states.csv and VIDEO/frames.csv, labels.csv (the layout of apply)")
    decode.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    _plugin_option(decode)
    decode.set_defaults(run=_decode)

    fit = commands.add_parser("fit", help="fit a pipeline on a dataset's labelled videos and save it")
    fit.add_argument("model", type=Path, help="model file whose [factors.NAME] tables define the factors, or a shipped model's name (ikea_chair, duplo)")
    fit.add_argument("--data", type=Path, required=True, help="dataset folder (videos without labels.csv are left out)")
    fit.add_argument("--out", type=Path, required=True, help="pipeline folder to write")
    fit.add_argument("--factor", default=None, help="factor to score with (default: the model file's first)")
    _fold_options(fit)
    fit.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s; 1: in process)")
    fit.add_argument("--overwrite", action="store_true", help="replace an existing pipeline folder")
    _plugin_option(fit)
    fit.set_defaults(run=_fit)

    apply = commands.add_parser("apply", help="decode a dataset's videos, labelled or not, with a fitted pipeline")
    apply.add_argument("pipeline", type=Path, help="a folder written by `factorasm fit`")
    apply.add_argument("--data", type=Path, required=True, help="dataset folder")
    apply.add_argument("--video", action="append", default=[], help="only this video (repeatable; default: all)")
    apply.add_argument("--out", type=Path, default=None,
                       help="results folder (default runs/apply/PIPELINE-DATASET): states.csv, VIDEO/frames.csv, "
                            "VIDEO/labels.csv, metrics.csv for labelled videos")
    apply.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    apply.add_argument("--open-end", action="store_true",
                       help="recordings may stop in any state (lifts the end states counted at fit)")
    _plugin_option(apply)
    apply.set_defaults(run=_apply)

    segment = commands.add_parser(
        "segment", help="segment framewise classifier scores with the semi-Markov layer (cross-validated, "
                        "beside raw argmax and an HMM), or fit/apply a segmenter")
    segment.add_argument("data", type=Path, help="a folder of scores (mapping.txt, scores/, groundTruth/; see the "
                                                 "README) or an IKEA ASM export (gt_segments.csv.gz)")
    segment.add_argument("--format", choices=["scores", "ikea-asm"], default=None,
                         help="the folder's layout (default: ikea-asm where gt_segments.csv.gz exists)")
    segment.add_argument("--classifier", default=None, help="ikea-asm: which classifier's outputs")
    segment.add_argument("--scores", choices=["log", "probabilities"], default=None,
                         help="scores layout: what the score files hold (required there)")
    segment.add_argument("--background", default=None,
                         help="class left out of edit and F1 (default: NA for ikea-asm, none otherwise)")
    segment.add_argument("--downsample", type=int, default=10, help="frames per block decoded as one (default %(default)s)")
    segment.add_argument("--durations", default="auto",
                         help="duration family (histogram, poisson, negative_binomial, lognormal), uniform (no "
                              "duration term), or auto: the family of the best held-out likelihood (default)")
    segment.add_argument("--w-obs-grid", type=_weights, default=(0.025, 0.05, 0.1, 0.2, 0.4),
                         help="per-frame observation weights tried on the training videos (default %(default)s)")
    segment.add_argument("--no-bias", action="store_true", help="do not learn the per-class bias")
    segment.add_argument("--learn-w-obs", action="store_true",
                         help="learn the observation weight by the CLL too, instead of the grid (see the README: "
                              "on correlated framewise scores it under-segments)")
    segment.add_argument("--learn-videos", type=int, default=30,
                         help="training videos the CLL learning uses, a seeded choice (default %(default)s)")
    segment.add_argument("--seed", type=int, default=0, help="seed of that choice (default %(default)s)")
    segment.add_argument("--folds", type=_folds, default="loo", help="'loo' (leave one video out, default) or a number k >= 2")
    segment.add_argument("--methods", default="argmax,hmm,semi-markov",
                         help="comma-separated, of argmax, hmm, semi-markov and true-boundaries (a diagnostic that "
                              "reads the test labels' boundaries; default %(default)s)")
    segment.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s; 1: in process)")
    segment.add_argument("--out", type=Path, default=None, help="results folder (default runs/segment/DATA-CLASSIFIER)")
    segment.add_argument("--overwrite", action="store_true", help="replace --out's earlier run")
    segment.add_argument("--resume", action="store_true", help="finish a run in --out, keeping its finished folds")
    segment.add_argument("--no-plots", action="store_true", help="skip the timeline PNGs")
    segment.add_argument("--save", type=Path, default=None,
                         help="fit on every labelled video and save the segmenter to this folder (no cross-validation)")
    segment.add_argument("--pipeline", type=Path, default=None,
                         help="decode every video (labelled or not) with a segmenter saved by --save")
    segment.set_defaults(run=_segment)

    report = commands.add_parser("report", help="print a crossval run's tables as text and Markdown")
    report.add_argument("out", type=Path, help="a crossval --out folder")
    report.set_defaults(run=_report)

    bench = commands.add_parser(
        "bench", help="run a benchmark of the source checkout's benchmarks/ and print its measured figures",
        description="Benchmarks live in benchmarks/ beside the library (a source checkout only). Timed figures "
                    "are the best and the median of --repeats interleaved runs after one warm-up run.")
    bench.add_argument("name", choices=["symmetry", "decode", "score", "identify", "crossval", "simulate"],
                       help="symmetry: canonical keys and look-ups, cold and warm; "
                            "decode: semi-Markov inference beside the plain O(T D S^2) DP and torch-struct; "
                            "score: the pose-graph fast path against one-Pose3-per-component GTSAM and the per-part "
                            "GTSAM graphs on the chair twin; identify: how often each factor ranks a twin frame's "
                            "true state first; crossval: the full 18-fold run on 1 and 2 local workers and a "
                            "2-worker Dask LocalCluster; simulate: time and disk of the DUPLO blocks twin, "
                            "per video and in all, and the renderer's costs")
    bench.add_argument("--frames", type=int, default=None,
                       help="decode: T (default 10000); score: frames the GTSAM formulation runs on (default 8); "
                            "identify: evaluation frames (default 600)")
    bench.add_argument("--repeats", type=int, default=3, help="timed runs after the warm-up (default %(default)s)")
    bench.add_argument("--states", type=int, default=300, help="decode: S (default %(default)s)")
    bench.add_argument("--max-duration", type=int, default=300, help="decode: D (default %(default)s)")
    bench.add_argument("--successors", type=int, default=10, help="decode: sparse successors per state")
    bench.add_argument("--batch", type=int, default=8, help="decode: sequences in the batched call")
    bench.add_argument("--reference-sizes", type=_shapes, default=((1000, 30, 30), (300, 100, 100)),
                       help="decode: TxSxD problems for the plain DP and the library, comma-separated "
                            "(default 1000x30x30,300x100x100; the peer's sizes are added)")
    bench.add_argument("--peer-sizes", type=_sizes, default=(25,),
                       help="decode: torch-struct's T values at S=10, D=30, comma-separated, '' for none (default 25)")
    bench.add_argument("--peer-timeout", type=float, default=60.0, help="decode: seconds allowed per torch-struct call")
    bench.add_argument("--model", type=Path, default=DEFAULT_MODEL,
                       help="model file or shipped name (default %(default)s)")
    bench.add_argument("--max-states", type=int, default=2000, help="symmetry: states to enumerate (default %(default)s)")
    bench.add_argument("--max-actions", type=int, default=None,
                       help="score, identify: only hypotheses within this many actions of the empty state")
    bench.add_argument("--seed", type=int, default=0, help="seed of the twin, the random problems and relabellings")
    bench.add_argument("--videos", type=int, default=None,
                       help="simulate: videos to generate (default: the default twin's 145)")
    bench.add_argument("--workers", type=int, default=2, help="simulate: generating processes (default %(default)s)")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.set_defaults(run=_bench)

    a101 = commands.add_parser("assembly101", help="replay Assembly101 attach/detach logs, print counts")
    a101.add_argument("directory", type=Path, help="folder of Assembly101 sequence CSV files")
    a101.set_defaults(run=_assembly101)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; a library error prints one line to stderr and exits with status 2."""
    args = build_parser().parse_args(argv)
    for name in ("max_states", "max_actions"):
        value = getattr(args, name, None)
        if value is not None and value < 0:
            print(f"factorasm: --{name.replace('_', '-')} must be >= 0, got {value}", file=sys.stderr)
            return 2
    try:
        if isinstance(getattr(args, "model", None), Path):
            args.model = resolve_model_path(args.model)
        if getattr(args, "plugin", None):
            from factorasm.factors.plugins import load_plugin

            for plugin in args.plugin:
                load_plugin(plugin)
        return args.run(args)
    except FactorasmError as error:
        print(f"factorasm: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
