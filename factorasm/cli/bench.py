"""``factorasm bench``: run one benchmark of the source checkout's ``benchmarks/``.

The benchmarks are not part of the library (an installed wheel does not ship them, and the
library never imports them): :func:`load_benchmark` loads one from the checkout that
this ``factorasm`` was imported from (:func:`benchmarks_root`, the seam tests replace).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

from factorasm.cli import options
from factorasm.errors import FactorasmError

BENCHMARKS = {
    "symmetry": "canonical keys and look-ups, cold and warm",
    "decode": "semi-Markov inference beside the standard O(T S^2 + T D S) recursion, the textbook O(T D S^2) DP and torch-struct",
    "score": "the pose-graph fast path against one-Pose3-per-component GTSAM and the per-part GTSAM graphs on "
             "the chair twin",
    "identify": "how often each factor ranks a twin frame's true state first",
    "crossval": "the full 18-fold run on 1 and 2 local workers and a 2-worker Dask LocalCluster; with a blocks "
                "--model, the blocks experiment's 61-fold run from cached evidence on 1 and 2 workers (--full: "
                "also with the image evidence made from scratch)",
    "simulate": "time and disk of the DUPLO blocks twin, per video and in all, and the renderer's costs",
    "imu": "the IMU connection classifier: training time per epoch, inference pair-samples/s, the 5-fold wall time",
    "image": "the image factor: renders/s of its renderer beside the exact one, seconds per registration and per "
             "keyframe, the whole scoring run's wall time",
}
"""Each benchmark (a module of ``benchmarks/``) and what it measures."""
REFERENCE_SIZES = ((1000, 30, 30), (300, 100, 100))
PEER_SIZES = (25,)


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare ``bench`` on the subcommand table ``commands``."""
    bench = commands.add_parser(
        "bench", help="run a benchmark of the source checkout's benchmarks/ and print its measured figures",
        description="Benchmarks live in benchmarks/ beside the library (a source checkout only). Timed figures "
                    "are the best and the median of --repeats interleaved runs after one warm-up run.")
    bench.add_argument("name", choices=list(BENCHMARKS), help="; ".join(f"{k}: {v}" for k, v in BENCHMARKS.items()))
    bench.add_argument("--frames", type=int, default=None,
                       help="decode: T (default 10000); score: frames the GTSAM formulation runs on (default 8); "
                            "identify: evaluation frames (default 600)")
    bench.add_argument("--repeats", type=int, default=3, help="timed runs after the warm-up (default %(default)s)")
    _decode_options(bench)
    options.model_option(bench, default="ikea_chair")
    bench.add_argument("--max-states", type=options.count, default=2000,
                       help="symmetry: states to enumerate (default %(default)s)")
    bench.add_argument("--max-actions", type=options.count, default=None,
                       help="score, identify: only hypotheses within this many actions of the empty state")
    options.seed_option(bench, "seed of the twin, the random problems and relabellings")
    bench.add_argument("--videos", type=int, default=None,
                       help="simulate: videos to generate (default: the default twin's 145)")
    options.workers_option(bench, what="simulate: generating processes; imu --full: folds trained at once; "
                                        "image --full: videos scored at once; crossval (blocks) --full: the "
                                        "uncached run's local workers")
    bench.add_argument("--data", type=Path, default=None,
                       help="imu, image: a blocks dataset folder (default: the cached default twin of --seed); "
                            "crossval (blocks): the dataset the cached runs read")
    bench.add_argument("--full", action="store_true", help="imu: also run the whole 5-fold train-imu and time it; "
                                                           "image: also score the whole dataset and time it; "
                                                           "crossval (blocks): also the run without cached image scores")
    bench.add_argument("--skip-cached", action="store_true",
                       help="crossval (blocks) with --full: time the uncached run only (the cached runs' figures are "
                            "another run's)")
    bench.add_argument("--imu-run", type=Path, default=None, help="crossval (blocks): the train-imu run of --data")
    bench.add_argument("--image-run", type=Path, default=None, help="crossval (blocks): the image-assembly run of --data")
    options.json_option(bench)
    bench.set_defaults(run=_bench)


def _decode_options(bench: argparse.ArgumentParser) -> None:
    """The sizes of ``bench decode``'s problems."""
    bench.add_argument("--states", type=int, default=300, help="decode: S (default %(default)s)")
    bench.add_argument("--max-duration", type=int, default=300, help="decode: D (default %(default)s)")
    bench.add_argument("--successors", type=int, default=10, help="decode: sparse successors per state")
    bench.add_argument("--batch", type=int, default=8, help="decode: sequences in the batched call")
    bench.add_argument("--reference-sizes", type=options.shapes, default=REFERENCE_SIZES,
                       help=f"decode: TxSxD problems for the plain DP and the library, comma-separated "
                            f"(default {options.typed(REFERENCE_SIZES)}; the peer's sizes are added)")
    bench.add_argument("--peer-sizes", type=options.sizes, default=PEER_SIZES,
                       help=f"decode: torch-struct's T values at S=10, D=30, comma-separated, '' for none "
                            f"(default {options.typed(PEER_SIZES)})")
    bench.add_argument("--peer-timeout", type=float, default=60.0, help="decode: seconds allowed per torch-struct call")


def benchmarks_root() -> Path:
    """The source checkout this ``factorasm`` was imported from (the folder above the package)."""
    return Path(__file__).resolve().parents[2]


def load_benchmark(root: Path, name: str) -> ModuleType:
    """The benchmark module ``name`` of the ``benchmarks`` package beside ``factorasm/`` in the
    checkout ``root``, loaded from its file.

    ``factorasm bench`` works from a source checkout only (an editable install or a clone on
    ``sys.path``); elsewhere a :class:`FactorasmError` says so. The package and the module are
    loaded from their files (the library never imports ``benchmarks`` through ``sys.path``), so
    no other top-level ``benchmarks`` module on ``sys.path`` can stand in for them.
    """
    init = root / "benchmarks" / "__init__.py"
    if not (init.is_file() and (root / "pyproject.toml").is_file()):
        raise FactorasmError(
            f"`factorasm bench` runs the benchmarks of a source checkout (benchmarks/ beside factorasm/), and "
            f"{root} has none: this factorasm is installed without its sources. Clone the repository and run "
            f"`pip install -e .` there to use `factorasm bench`")
    loaded = sys.modules.get("benchmarks")
    if loaded is not None and Path(getattr(loaded, "__file__", None) or "").resolve() != init.resolve():
        raise FactorasmError(f"a different module named 'benchmarks' is already imported ({loaded.__file__}); "
                             f"factorasm bench needs {init}")
    if loaded is None:
        _load_file("benchmarks", init, package=True)
    return sys.modules.get(f"benchmarks.{name}") or _load_file(f"benchmarks.{name}", init.parent / f"{name}.py")


def _load_file(name: str, path: Path, package: bool = False) -> ModuleType:
    """Execute the file ``path`` as the module ``name`` (registered in ``sys.modules`` first, as
    an import does, and removed again if it fails)."""
    spec = importlib.util.spec_from_file_location(name, path, submodule_search_locations=[str(path.parent)]
                                                  if package else None)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _is_blocks(model: str) -> bool:
    from factorasm.assembly import load_model
    from factorasm.experiments.blocks_runs import is_blocks_model

    return is_blocks_model(load_model(model))


def _bench(args: argparse.Namespace) -> int:
    """Load the checkout's benchmark (:func:`load_benchmark`) and run it."""
    if args.repeats < 1:
        raise FactorasmError(f"--repeats must be >= 1, got {args.repeats}")
    bench = load_benchmark(benchmarks_root(), args.name)
    model = args.model
    if args.name == "symmetry":
        result = bench.bench_symmetry(model, args.max_states, args.seed, repeats=args.repeats)
    elif args.name == "score":
        result = bench.bench_score(model, args.seed, frames=args.frames or 8, repeats=args.repeats,
                                   max_actions=args.max_actions)
    elif args.name == "crossval" and _is_blocks(model):
        if args.data is None or args.imu_run is None or args.image_run is None:
            raise FactorasmError("bench crossval on a blocks model times the run from cached evidence: give --data, "
                                 "--imu-run and --image-run (a blocks dataset, its train-imu and image-assembly runs)")
        result = load_benchmark(benchmarks_root(), "blocks_crossval").bench_blocks_crossval(
            model, args.data, args.imu_run, args.image_run, full=args.full, cached=not args.skip_cached,
            uncached_workers=args.workers)
    elif args.name == "crossval":
        result = bench.bench_crossval(model, args.seed)
    elif args.name == "simulate":
        result = bench.bench_simulate(args.seed, args.videos, args.workers, args.repeats)
    elif args.name == "imu":
        result = bench.bench_imu(args.seed, args.data, args.repeats, args.full, args.workers)
    elif args.name == "image":
        result = bench.bench_image(args.seed, args.data, args.repeats, args.full, args.workers)
    elif args.name == "identify":
        result = bench.identification_report(model, args.seed, frames=args.frames or 600,
                                             max_actions=args.max_actions)
    else:
        result = bench.bench_decode(args.frames or 10_000, args.states, args.max_duration, args.successors, args.seed,
                                    args.batch, args.repeats, args.reference_sizes, args.peer_sizes, args.peer_timeout)
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0
