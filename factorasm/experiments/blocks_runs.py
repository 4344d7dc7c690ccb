"""``factorasm crossval`` on a blocks model: its evidence made or found, then the blocks experiment.

:func:`blocks_crossval` takes what ``crossval`` takes. The dataset is ``data`` or, without it,
the cached default blocks twin of ``seed`` (:func:`~factorasm.twins.cached_blocks_twin`,
generated once). The evidence of each declared factor comes from the runs given (``imu_run``, a
``train-imu`` folder; ``image_run``, an ``image-assembly`` folder) or, where none is given, from
``OUT/inputs/imu`` and ``OUT/inputs/image``, run here with the model file's recipe and default
settings (on the same executor; ``resume`` finishes them as it finishes the folds; for
``segments="joint"`` the image run scores the stream). Then
:func:`~factorasm.experiments.blocks_crossval.run_blocks_crossval`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from factorasm.assembly import AssemblyModel, load_model
from factorasm.errors import FactorasmError
from factorasm.executors import Executor
from factorasm.experiments.blocks_crossval import SEGMENTS, BlocksPlan, run_blocks_crossval
from factorasm.experiments.blocks_inputs import RUN_KINDS
from factorasm.experiments.run_folders import claim_folder

Progress = Callable[[str], None]
BLOCKS_CALIBRATION_SEEDS = (2,)
"""The blocks twin's seed on which the image and IMU factors' settings were chosen (the records
under ``benchmarks/results/``); figures on it are not held out."""
IMU_FOLDS = 5
"""Folds of the IMU classifier's cross-validation (the paper's), where the dataset has as many videos."""


STREAM_FACTORS = ("imu_connection", "template_registration")
"""Factors only the blocks streams feed (the pose graph also scores the chair's marker poses)."""


def is_blocks_model(model: AssemblyModel) -> bool:
    """Whether the model file declares a factor only the blocks streams feed (IMU, keyframes)."""
    return any(f in STREAM_FACTORS for f in model.factor_specs)


def blocks_crossval(model_path: Path, data: Path | None, out: Path, *, folds: str = "loo", fold_seed: int | None = None,
                    seed: int = 0, segments: str = "known", imu_run: Path | None = None, image_run: Path | None = None,
                    cache: Path | None = None, plots: bool = True, overwrite: bool = False, resume: bool = False,
                    executor: Executor | None = None, progress: Progress = lambda message: None) -> Path:
    """The module docstring's run into ``out``; returns ``out``."""
    from factorasm.twins import cached_blocks_twin

    if segments not in SEGMENTS:
        raise FactorasmError(f"--segments {segments!r}: a blocks run takes {', '.join(SEGMENTS)}")
    executor = executor or Executor()
    model = load_model(model_path)
    claim_folder(out, overwrite, resume, inputs=[p for p in (data, imu_run, image_run) if p is not None])
    if data is None:
        data = Path(cached_blocks_twin(seed, cache=cache, workers=executor.workers, progress=progress))
    data = Path(data).resolve()
    runs = {"imu": imu_run, "image": image_run}
    for kind in sorted({RUN_KINDS[f] for f in model.factor_specs if f in RUN_KINDS}):
        if runs[kind] is None:
            runs[kind] = out / "inputs" / kind
            make_input(kind, model, data, runs[kind], executor, resume or runs[kind].exists(), progress,
                       stream=segments == "joint")
    plan = BlocksPlan(model_path, data, {k: Path(v).resolve() for k, v in runs.items() if v is not None}, folds, fold_seed,
                      plots, segments)
    run_blocks_crossval(plan, out, executor, resume, progress)
    return out


def make_input(kind: str, model: AssemblyModel, data: Path, out: Path, executor: Executor, resume: bool,
               progress: Progress, stream: bool = False) -> None:
    """Run (or finish) the ``train-imu`` or ``image-assembly`` run a declared factor needs; with
    ``stream`` (joint segmentation) the image run scores the stream instead of the keyframes and
    the pose-graph route is not run."""
    if kind == "imu":
        from factorasm.experiments.imu_connections import recipe_plan, train_imu

        from factorasm.pipelines.corpus import cached_dataset

        folds = min(IMU_FOLDS, len(cached_dataset(data).videos))  # the paper's 5, or one video a fold
        progress(f"training the IMU connection classifier ({folds} folds over every video) into {out}")
        train_imu(recipe_plan(model, data, folds=folds), out, executor, resume=resume, progress=progress)
        return
    from factorasm.experiments.image_assembly import ImagePlan, score_images, score_stream_images

    if stream:
        if "template_registration" in model.factor_specs:
            progress(f"scoring every stored frame but the keyframes for every candidate state into {out}")
            score_stream_images(ImagePlan(str(data)), out, executor, resume=resume, progress=progress)
        return
    if "template_registration" in model.factor_specs:
        progress(f"scoring every keyframe for every candidate state into {out}")
        score_images(ImagePlan(str(data)), out, executor, resume=resume, progress=progress)
    if "pose_graph" in model.factor_specs:
        from factorasm.experiments.pose_graph_route import DetectionPlan, detect_videos

        progress(f"detecting the bricks of every keyframe into {out / 'pose_graph'}")
        detect_videos(DetectionPlan(str(data)), out, executor, resume=resume, progress=progress)
