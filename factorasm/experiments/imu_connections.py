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
of ``m`` IMU samples is the majority. A fold whose ``metrics.json`` exists is kept on
``resume``: a crashed run loses only the fold it was in.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.data.format.dataset import Dataset, Video, load_dataset
from factorasm.errors import FactorasmError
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


def train_imu(plan: ImuPlan, out: str | Path, resume: bool = False, plots: bool = True,
              progress: Progress = lambda message: None) -> list[dict[str, object]]:
    """Run ``plan`` into ``out`` (module docstring); returns the summary rows."""
    import torch

    from factorasm.factors.imu.classifier import save_classifier
    from factorasm.factors.imu.tcn import TcnConfig
    from factorasm.factors.imu.training import TrainSettings, train_classifier

    out = Path(out)
    dataset = load_dataset(plan.data)
    if dataset.imu is None:
        raise ImuRunError(f"{plan.data}: the manifest declares no IMUs; train-imu needs a dataset with IMU tables")
    if not 0 < plan.validation_share < 1:
        raise ImuRunError(f"--validation-share must lie in (0, 1), got {plan.validation_share}")
    config = TcnConfig.from_mapping({**plan.tcn, "inputs": plan.features.channels})
    settings = TrainSettings.from_mapping(plan.training)
    record_run_config(out, plan.config(), resume, ImuRunError, "a train-imu run")
    names = [v.name for v in dataset.videos]
    groups = fold_groups(names, str(plan.folds), plan.fold_seed)
    progress(f"preparing {len(names)} videos' IMU pairs ({plan.features.inputs} at {plan.features.rate_hz} Hz)")
    prepared = {v.name: prepare_video(dataset, v, plan.features) for v in dataset.videos}
    for fold, test in enumerate(groups):
        folder = out / "folds" / f"fold_{fold}"
        if (folder / "metrics.json").exists():
            progress(f"fold {fold + 1}/{len(groups)} kept from the earlier run")
            continue
        rest = [n for n in names if n not in set(test)]
        split_seed, training_seed = np.random.SeedSequence([plan.seed, fold]).spawn(2)
        order = np.random.default_rng(split_seed).permutation(len(rest))
        held = max(1, int(round(plan.validation_share * len(rest))))
        validation = [rest[k] for k in sorted(order[:held])]
        train = [rest[k] for k in sorted(order[held:])]
        started = time.perf_counter()
        classifier = train_classifier([prepared[n].labelled for n in train], [prepared[n].labelled for n in validation],
                                      dataset.imu.parts, plan.features, config, settings,
                                      seed=int(training_seed.generate_state(1)[0]),
                                      device=plan.device, progress=True)
        seconds = time.perf_counter() - started
        folder.mkdir(parents=True, exist_ok=True)
        save_classifier(classifier, folder / "classifier.pt")
        decided = {}
        for name in test:
            logits = classifier.logits(prepared[name].labelled.features)
            log_odds = classifier.calibration(logits)
            _write_log_odds(out / "log_odds" / f"{name}.npz", prepared[name], logits, log_odds)
            decided[name] = log_odds > 0
        record = {"fold": fold, "test": test, "train": train, "validation": validation, "seconds": seconds,
                  "torch_threads": torch.get_num_threads(),
                  "chosen_epoch": classifier.training["chosen_epoch"],
                  "tcn": _pooled([(decided[n], prepared[n]) for n in test]),
                  "baseline": _pooled([(prepared[n].baseline, prepared[n]) for n in test])}
        if plots:
            from factorasm.experiments.blocks_plots import plot_connections

            plot_connections(out / "log_odds" / f"{test[0]}.npz", out / "plots" / f"{test[0]}.png")
        atomic_write(folder / "metrics.json", json.dumps(record, indent=1))
        progress(f"fold {fold + 1}/{len(groups)} done in {seconds:.0f} s (epoch {record['chosen_epoch']}): "
                 f"TCN F1 {record['tcn']['f1']:.1f}, detector F1 {record['baseline']['f1']:.1f}")
    rows = summary_rows(out, len(groups))
    atomic_write(out / "summary.csv", csv_text([["name", *COLUMNS]] + [[r["name"], *(r[m] for m in METRICS)] for r in rows]))
    return rows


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
