"""``factorasm train-imu``: the connection classifier cross-validated on a blocks dataset.

The paper's protocol (Sec. V-B, "Connection classification"): k folds over every video (5 by
default; with ``fold_seed`` a seeded deal, :func:`~factorasm.experiments.crossval.fold_groups`);
in each, ``validation_share`` (25 %) of the training videos, drawn by the seed, are held out to
choose the epoch and fit the calibration, and the classifier is trained on the rest
(:func:`~factorasm.factors.imu.training.train_classifier`). Each test video is then predicted
by the classifier of the one fold that did not train on it, so every video's connection odds
are out-of-fold: the input of the IMU-only assembly row (:mod:`.imu_assembly`).

A run's folder (``OUT``)::

    config.json               data, folds, seed, features, network, training; library versions
    folds/fold_K/classifier.pt   the fold's classifier (the checkpoint format of
                                 :mod:`factorasm.factors.imu.classifier`)
    folds/fold_K/metrics.json    its test videos, its training and validation videos, and the
                                 connection metrics of the TCN and of the training-free detector
    log_odds/VIDEO.npz        times (G,), pairs (P, 2), log_odds and logits (P, G), valid and
                              truth (P, G), baseline (P, G) the detector's decisions
    summary.csv               the paper's table: accuracy, precision, recall, F1 (per cent) of
                              the connected class, mean +/- std over folds, for the TCN, the
                              training-free detector and the paper's figures
    plots/VIDEO.png           each fold's first test video: predicted probability against truth

The TCN decides *connected* where its calibrated probability exceeds one half. Metrics pool
every valid sample of every pair of a fold's test videos (the paper does not say how it pools),
per fold, then mean +/- std over the folds, as its +/-. A metric a fold leaves undefined
(precision with nothing predicted connected) is averaged over the other folds, and the cell
says over how many. The detector (:func:`~factorasm.factors.imu.connections.speed_agreement`)
runs at the IMU rate and is compared at the classifier's samples: its decision over each block
of ``m`` IMU samples is the majority. The folds are independent tasks on an executor (this
process, local worker processes, or Dask; :mod:`factorasm.executors`); their results do not
depend on where they ran, except in the last bits of torch's multi-threaded sums (each fold
records its thread count). A fold whose ``metrics.json`` exists is kept on ``resume``: a crashed
run loses only the folds it was in.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from factorasm.assembly import AssemblyModel
from factorasm.data.format.dataset import Dataset, Video, load_dataset
from factorasm.errors import FactorasmError
from factorasm.executors import Executor, LocalExecutor
from factorasm.evaluation.summaries import format_mean_std
from factorasm.experiments.crossval import fold_groups
from factorasm.experiments.run_folders import record_run_config
from factorasm.factors.imu.connections import (
    block_pairs,
    connection_metrics,
    connection_truth,
    labelled_states,
    speed_agreement,
)
from factorasm.factors.imu.features import FeatureSpec, LabelledPairs, pair_features
from factorasm.factors.imu.signals import common_clock
from factorasm.files import atomic_write, csv_text, library_versions

if TYPE_CHECKING:
    from factorasm.factors.imu.classifier import ConnectionClassifier

PAPER_TCN = {"accuracy": "92.8+/-1.5", "precision": "87.1+/-3.1", "recall": "93.6+/-1.8", "f1": "90.2+/-1.6"}
"""The paper's connection figures (Sec. V-B), per cent."""
METRICS = ("accuracy", "precision", "recall", "f1")
COLUMNS = ("Accuracy", "Precision", "Recall", "F1")
Progress = Callable[[str], None]


class ImuRunError(FactorasmError):
    """A ``train-imu`` run that cannot start or resume; the message says why."""


@dataclass(frozen=True)
class ImuPlan:
    """What ``train-imu`` runs (module docstring). ``tcn`` and ``training`` are the settings of
    :class:`~factorasm.factors.imu.tcn.TcnConfig` (without ``inputs``, which the features set)
    and :class:`~factorasm.factors.imu.training.TrainSettings`."""

    data: Path
    folds: int = 5
    seed: int = 0
    fold_seed: int | None = 0
    validation_share: float = 0.25
    features: FeatureSpec = field(default_factory=FeatureSpec)
    tcn: dict[str, object] = field(default_factory=dict)
    training: dict[str, object] = field(default_factory=dict)
    device: str = "cpu"

    def config(self) -> dict[str, object]:
        return {"data": str(Path(self.data).resolve()), "folds": self.folds, "seed": self.seed,
                "fold_seed": self.fold_seed, "validation_share": self.validation_share,
                "features": asdict(self.features), "tcn": dict(self.tcn), "training": dict(self.training),
                "versions": library_versions()}


@dataclass(frozen=True)
class VideoPairs:
    """One video prepared: classifier inputs with truth, and the detector's decisions (P, G)."""

    labelled: LabelledPairs
    baseline: NDArray[np.bool_]


def prepare_video(dataset: Dataset, video: Video, features: FeatureSpec) -> VideoPairs:
    """The pairs of ``video`` on the classifier's grid, their truth from the labels, and the
    training-free detector's majority decision per classifier sample."""
    if dataset.imu is None:
        raise ImuRunError(f"{dataset.root}: the manifest declares no IMUs")
    signals = common_clock(video.imus, dataset.imu.rate_hz, dataset.imu.parts)
    pairs = block_pairs(signals.parts)
    prepared = pair_features(signals, pairs, features)
    truth = connection_truth(labelled_states(video.labels, dataset.model, prepared.times), pairs)
    m = features.decimation(dataset.imu.rate_hz)
    decided = speed_agreement(signals, pairs)[:, : len(prepared.times) * m]
    baseline = decided.reshape(len(pairs), len(prepared.times), m).mean(axis=2) > 0.5
    return VideoPairs(LabelledPairs(video.name, prepared, truth), baseline)


@dataclass(frozen=True)
class FoldJob:
    """One fold's videos by name and what trains it (a picklable task of :func:`train_fold`)."""

    fold: int
    test: list[str]
    train: list[str]
    validation: list[str]
    parts: tuple[str, ...]
    features: FeatureSpec
    tcn: dict[str, object]
    training: dict[str, object]
    seed: int
    device: str


@dataclass
class FoldResult:
    """A trained fold: its classifier, each test video's (logits, calibrated log-odds) (P, G),
    and the seconds and torch threads its training took."""

    classifier: ConnectionClassifier
    odds: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]
    seconds: float
    threads: int


def fold_jobs(plan: ImuPlan, names: Sequence[str], parts: Sequence[str]) -> list[FoldJob]:
    """The plan's folds: each fold's test videos; of the rest, the validation share drawn by the
    first child of ``SeedSequence([seed, fold])``, the training seed from the second."""
    jobs = []
    for fold, test in enumerate(fold_groups(list(names), str(plan.folds), plan.fold_seed)):
        tested = set(test)
        rest = [n for n in names if n not in tested]
        split_seed, training_seed = np.random.SeedSequence([plan.seed, fold]).spawn(2)
        order = np.random.default_rng(split_seed).permutation(len(rest))
        held = max(1, int(round(plan.validation_share * len(rest))))
        jobs.append(FoldJob(fold, list(test), [rest[k] for k in sorted(order[held:])],
                            [rest[k] for k in sorted(order[:held])], tuple(parts), plan.features, dict(plan.tcn),
                            dict(plan.training), int(training_seed.generate_state(1)[0]), plan.device))
    return jobs


def train_fold(job: FoldJob, prepared: Mapping[str, VideoPairs], threads: int | None = None,
               progress: bool = False) -> FoldResult:
    """Train ``job``'s classifier on its training videos of ``prepared`` (chosen and calibrated
    on its validation videos) and predict its test videos; ``threads`` sets torch's intra-op
    threads (a worker's share of the cores) where given."""
    import torch

    from factorasm.factors.imu.tcn import TcnConfig
    from factorasm.factors.imu.training import TrainSettings, train_classifier

    if threads is not None:
        torch.set_num_threads(threads)
    config = TcnConfig.from_mapping({**job.tcn, "inputs": job.features.channels})
    started = time.perf_counter()
    classifier = train_classifier([prepared[n].labelled for n in job.train],
                                  [prepared[n].labelled for n in job.validation], job.parts, job.features, config,
                                  TrainSettings.from_mapping(job.training), seed=job.seed, device=job.device,
                                  progress=progress)
    seconds = time.perf_counter() - started
    odds = {}
    for name in job.test:
        logits = classifier.logits(prepared[name].labelled.features)
        odds[name] = (logits, classifier.calibration(logits))
    return FoldResult(classifier, odds, seconds, torch.get_num_threads())


def recipe_plan(model: AssemblyModel, data: str | Path, overrides: Mapping[str, object] | None = None,
                **plan: object) -> ImuPlan:
    """The :class:`ImuPlan` of the model file's ``[factors.imu_connection.classifier]`` recipe on
    ``data``; ``overrides`` replace its ``inputs``, ``rate_hz`` or ``epochs`` where not ``None``;
    ``plan`` sets the plan's other fields (folds, seeds, device)."""
    from factorasm.factors.base import make_factor

    recipe = dict(make_factor("imu_connection", model.factor_specs.get("imu_connection", {})).classifier)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    settings = {k: recipe[k] for k in ("inputs", "rate_hz", "window_s") if k in recipe}
    settings.update({k: given[k] for k in ("inputs", "rate_hz") if k in given})
    training = dict(recipe.get("training", {}))
    if "epochs" in given:
        training["epochs"] = given["epochs"]
    return ImuPlan(Path(data), features=FeatureSpec(**settings), tcn=dict(recipe.get("tcn", {})), training=training,
                   **plan)


def train_imu(plan: ImuPlan, out: str | Path, executor: Executor | None = None, resume: bool = False,
              plots: bool = True, progress: Progress = lambda message: None) -> list[dict[str, object]]:
    """Run ``plan`` into ``out`` (module docstring), its folds on ``executor`` (default: one
    after another in this process, with a progress bar per training); returns the summary rows.
    Local workers share the machine's cores: each sets torch to ``cores // workers`` threads.
    Each fold's files are written as it finishes; a fold that fails is reported after every
    other has finished and been written (:class:`ImuRunError` naming it)."""
    import os

    from factorasm.factors.imu.tcn import TcnConfig
    from factorasm.factors.imu.training import TrainSettings, check_device

    out = Path(out)
    executor = executor or Executor()
    dataset = load_dataset(plan.data)
    if dataset.imu is None:
        raise ImuRunError(f"{plan.data}: the manifest declares no IMUs; train-imu needs a dataset with IMU tables")
    if not 0 < plan.validation_share < 1:
        raise ImuRunError(f"--validation-share must lie in (0, 1), got {plan.validation_share}")
    TcnConfig.from_mapping({**plan.tcn, "inputs": plan.features.channels})
    TrainSettings.from_mapping(plan.training)
    check_device(plan.device)
    record_run_config(out, plan.config(), resume, ImuRunError, "a train-imu run")
    names = [v.name for v in dataset.videos]
    jobs = fold_jobs(plan, names, dataset.imu.parts)
    pending = []
    for job in jobs:
        if (out / "folds" / f"fold_{job.fold}" / "metrics.json").exists():
            progress(f"fold {job.fold + 1}/{len(jobs)} kept from the earlier run")
        else:
            pending.append(job)
    if pending:
        progress(f"preparing {len(names)} videos' IMU pairs ({plan.features.inputs} at {plan.features.rate_hz} Hz)")
    prepared = {v.name: prepare_video(dataset, v, plan.features) for v in dataset.videos} if pending else {}
    in_process = type(executor) is Executor
    threads = None if in_process or not isinstance(executor, LocalExecutor) else \
        max(1, (os.cpu_count() or 1) // executor.workers)
    failures = []
    tasks = [(job, prepared, threads, in_process) for job in pending]  # one prepared dict: shipped once
    finished = tqdm(executor.run(train_fold, tasks), total=len(tasks), desc="training folds", unit="fold",
                    disable=in_process)  # in this process each training shows its own bar
    for index, result in finished:
        job = pending[index]
        if isinstance(result, BaseException):
            failures.append((job.fold, result))
            progress(f"fold {job.fold + 1}/{len(jobs)} FAILED: {result!r}")
            continue
        record = _write_fold(out, job, result, prepared, plots)
        progress(f"fold {job.fold + 1}/{len(jobs)} done in {result.seconds:.0f} s on {result.threads} torch "
                 f"threads (epoch {record['chosen_epoch']}): TCN F1 {record['tcn']['f1']:.1f}, "
                 f"detector F1 {record['baseline']['f1']:.1f}")
    if failures:
        fold, error = failures[0]
        raise ImuRunError(f"{out}: {len(failures)} fold(s) failed, first fold {fold}: {error!r}; the finished folds "
                          f"are kept (--resume runs the rest)") from error
    rows = summary_rows(out, len(jobs))
    atomic_write(out / "summary.csv", csv_text([["name", *COLUMNS]] + [[r["name"], *(r[m] for m in METRICS)] for r in rows]))
    return rows


def _write_fold(out: Path, job: FoldJob, result: FoldResult, prepared: Mapping[str, VideoPairs],
                plots: bool) -> dict[str, object]:
    """A finished fold's classifier, its test videos' odds, plot and ``metrics.json`` (last, so
    that a fold with a record is complete)."""
    from factorasm.factors.imu.classifier import save_classifier

    folder = out / "folds" / f"fold_{job.fold}"
    folder.mkdir(parents=True, exist_ok=True)
    save_classifier(result.classifier, folder / "classifier.pt")
    for name, (logits, log_odds) in result.odds.items():
        _write_log_odds(out / "log_odds" / f"{name}.npz", prepared[name], logits, log_odds)
    record = {"fold": job.fold, "test": job.test, "train": job.train, "validation": job.validation,
              "seconds": result.seconds, "torch_threads": result.threads,
              "chosen_epoch": result.classifier.training["chosen_epoch"],
              "tcn": _pooled([(result.odds[n][1] > 0, prepared[n]) for n in job.test]),
              "baseline": _pooled([(prepared[n].baseline, prepared[n]) for n in job.test])}
    if plots:
        from factorasm.experiments.blocks_plots import plot_connections

        plot_connections(out / "log_odds" / f"{job.test[0]}.npz", out / "plots" / f"{job.test[0]}.png")
    atomic_write(folder / "metrics.json", json.dumps(record, indent=1))
    return record


def summary_rows(out: Path, folds: int) -> list[dict[str, object]]:
    """The paper's table from the fold records: the TCN, the detector and the paper's TCN."""
    records = [json.loads((out / "folds" / f"fold_{k}" / "metrics.json").read_text()) for k in range(folds)]
    config = json.loads((out / "config.json").read_text())
    rows = []
    for key, name in (("tcn", f"TCN ({config['features']['inputs']}, ours)"), ("baseline", "speed agreement (training-free)")):
        rows.append({"name": name, **{m: _over_folds([r[key][m] for r in records]) for m in METRICS}})
    rows.append({"name": "TCN (paper)", **PAPER_TCN})
    return rows


def _over_folds(values: Sequence[float]) -> str:
    """``mean+/-std`` over the folds where the metric is defined (precision is not where nothing
    was predicted connected), with ``(k of n folds)`` where some are not."""
    values = np.asarray(values, dtype=float)
    defined = values[np.isfinite(values)]
    if not defined.size:
        return "undefined"
    text = format_mean_std(defined)
    return text if defined.size == values.size else f"{text} ({defined.size} of {values.size} folds)"


def _pooled(items: Sequence[tuple[NDArray[np.bool_], VideoPairs]]) -> dict[str, float]:
    """Connection metrics over every valid sample of every pair of the given videos."""
    decided = np.concatenate([d[v.labelled.features.valid] for d, v in items])
    truth = np.concatenate([v.labelled.truth[v.labelled.features.valid] for _, v in items])
    return {k: float(value) for k, value in connection_metrics(decided, truth).items()}


def _write_log_odds(path: Path, video: VideoPairs, logits: np.ndarray, log_odds: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    features = video.labelled.features
    partial = path.with_name(path.stem + ".partial.npz")
    np.savez_compressed(partial, times=features.times, pairs=np.array(features.pairs, dtype=str), logits=logits,
                        log_odds=log_odds, valid=features.valid,
                        truth=video.labelled.truth, baseline=video.baseline)
    partial.replace(path)


def audit_out_of_fold(out: str | Path) -> dict[str, int]:
    """Check that every video's stored odds are out-of-fold: each fold's classifier file records
    the videos its training read (``training.train_videos`` and ``validation_videos``, written
    by :func:`~factorasm.factors.imu.training.train_classifier` from what it was given), none of
    them is one of the fold's test videos, and each video with odds is the test video of exactly
    one fold. Raises :class:`ImuRunError` naming the fold and the video; returns the counts."""
    from factorasm.factors.imu.classifier import load_classifier

    out = Path(out)
    folds = sorted((out / "folds").glob("fold_*/metrics.json"))
    if not folds:
        raise ImuRunError(f"{out}: no finished folds (folds/fold_K/metrics.json)")
    tested: dict[str, str] = {}
    for record_path in folds:
        record = json.loads(record_path.read_text())
        fold = record_path.parent.name
        training = load_classifier(record_path.parent / "classifier.pt").training
        seen = set(training.get("train_videos", [])) | set(training.get("validation_videos", []))
        leaked = sorted(seen & set(record["test"]))
        if leaked:
            raise ImuRunError(f"{out}: {fold}'s classifier trained on its test video '{leaked[0]}'")
        for name in record["test"]:
            if name in tested:
                raise ImuRunError(f"{out}: video '{name}' is a test video of both {tested[name]} and {fold}")
            tested[name] = fold
    stray = sorted(p.stem for p in (out / "log_odds").glob("*.npz") if p.stem not in tested)
    if stray:
        raise ImuRunError(f"{out}: odds of video '{stray[0]}', which no finished fold tested")
    return {"folds": len(folds), "videos": len(tested)}
