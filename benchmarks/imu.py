"""``factorasm bench imu``: the connection classifier's costs on a blocks dataset.

On ``data`` (a blocks dataset folder; default the cached default twin of ``seed``), with the
classifier recipe of ``models/duplo_blocks.toml`` (the paper's network, 5 Hz magnitudes,
15 epochs of 4 pairs per training video):

- ``prepare_s_per_video``: one video's IMU tables onto the clock, its 28 pairs' inputs and truth;
- ``epoch_s``: the passes of an epoch at a 5-fold split's size (the training videos of fold 0
  less the 25 % validation share), read from the training history of a 2-epoch training timed
  ``repeats`` times (best of the runs and epochs): the training pass (``train_pass``), the
  validation pass, and the training's one-off costs (network set-up, the calibration's pass over
  every validation pair);
- ``length_batches``: the training pass of the model file's ``length_pool`` against random
  batches (``length_pool = 1``), interleaved in the same run, and their ratio;
- ``inference``: a video's 28 pairs through the network (seconds, and pair-samples per second);
- ``five_fold_training_estimate_s``: ``5 x (epochs x (train_pass + validation_pass) + one_off)``;
  with ``full``, the run itself into a scratch folder on ``workers`` fold workers
  (``five_fold_run_wall_s``, the whole run's wall time, and its folds' training seconds summed).

Torch runs on ``torch.get_num_threads()`` threads (reported). Targets (issue 22): the 5-fold
training under 15 minutes on the 2-core machine; a video's 28 pairs well under a second.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import torch

from benchmarks.timing import interleaved, rounded
from factorasm.assembly import load_model
from factorasm.data.format.dataset import load_dataset
from factorasm.experiments.crossval import fold_groups
from factorasm.experiments.imu_connections import ImuPlan, prepare_video, train_imu
from factorasm.factors import make_factor
from factorasm.factors.imu.features import FeatureSpec
from factorasm.factors.imu.tcn import TcnConfig
from factorasm.factors.imu.training import TrainSettings, train_classifier


def bench_imu(seed: int = 0, data: str | Path | None = None, repeats: int = 3, full: bool = False,
              workers: int = 1) -> dict[str, object]:
    """The figures of the module docstring as one JSON-ready dict."""
    if data is None:
        from factorasm.twins import cached_blocks_twin

        data = cached_blocks_twin(seed)
    recipe = make_factor("imu_connection", load_model("duplo_blocks").factor_specs["imu_connection"]).classifier
    features = FeatureSpec(**{k: recipe[k] for k in ("inputs", "rate_hz", "window_s") if k in recipe})
    config = TcnConfig.from_mapping({**recipe.get("tcn", {}), "inputs": features.channels})
    settings = TrainSettings.from_mapping(recipe.get("training", {}))
    dataset = load_dataset(data)
    names = [v.name for v in dataset.videos]
    start = time.perf_counter()
    prepared = {v.name: prepare_video(dataset, v, features) for v in dataset.videos}
    prepare_s = (time.perf_counter() - start) / len(names)
    test = set(fold_groups(names, str(min(5, len(names))), 0)[0])
    rest = [n for n in names if n not in test]
    held = round(0.25 * len(rest))
    train = [prepared[n].labelled for n in rest[held:]]
    validation = [prepared[n].labelled for n in rest[:held]]
    two_epochs = TrainSettings(**{**settings.__dict__, "epochs": 2})
    random_batches = TrainSettings(**{**two_epochs.__dict__, "length_pool": 1})
    histories: dict[str, list[list[dict[str, float]]]] = {"pooled": [], "random": []}

    def training(name: str, chosen: TrainSettings):
        classifier = train_classifier(train, validation, dataset.imu.parts, features, config, chosen, progress=False)
        histories[name].append(classifier.training["history"])
        return classifier

    classifier = training("pooled", two_epochs)
    video = prepared[sorted(test)[0]].labelled.features
    timings, _ = interleaved({"training": lambda: training("pooled", two_epochs),
                              "random_batches": lambda: training("random", random_batches),
                              "inference": lambda: classifier.logits(video)}, repeats=repeats)
    timed_runs = histories["pooled"][-repeats:]
    best_pass = {key: min(epoch[key] for run in timed_runs for epoch in run) for key in ("train_s", "validation_s")}
    one_off = min(total - sum(e["train_s"] + e["validation_s"] for e in run)
                  for total, run in zip(timings["training"].runs, timed_runs))
    random_pass = min(epoch["train_s"] for run in histories["random"][-repeats:] for epoch in run)
    pair_samples = video.inputs.shape[0] * video.inputs.shape[2]
    result: dict[str, object] = {
        "benchmark": "imu", "data": str(data), "videos": len(names), "torch_threads": torch.get_num_threads(),
        "features": features.__dict__, "tcn": config.as_dict(), "training": settings.__dict__,
        "prepare_s_per_video": rounded(prepare_s),
        "epoch_s": {"train_pass": rounded(best_pass["train_s"]), "validation_pass": rounded(best_pass["validation_s"]),
                    "one_off": rounded(one_off), "train_videos": len(train), "validation_videos": len(validation)},
        "length_batches": {"pool": settings.length_pool, "train_pass_s": rounded(best_pass["train_s"]),
                           "random_train_pass_s": rounded(random_pass),
                           "random_over_pooled": rounded(random_pass / best_pass["train_s"])},
        "inference": {"pairs": video.inputs.shape[0], "samples_per_pair": video.inputs.shape[2],
                      "best_s": rounded(timings["inference"].best), "median_s": rounded(timings["inference"].median),
                      "pair_samples_per_s": rounded(timings["inference"].rate(pair_samples)["best"])},
        "five_fold_training_estimate_s": rounded(
            5 * (settings.epochs * (best_pass["train_s"] + best_pass["validation_s"]) + one_off)),
        "targets": {"five_fold_training_s": 900, "inference_s_per_video": 1.0}}
    if full:
        from factorasm.executors import make_executor

        with tempfile.TemporaryDirectory() as scratch, make_executor("local", workers) as executor:
            began = time.perf_counter()
            train_imu(ImuPlan(Path(data), features=features, tcn=recipe.get("tcn", {}),
                              training=recipe.get("training", {})), Path(scratch) / "run", executor, plots=False)
            result["five_fold_run_wall_s"] = rounded(time.perf_counter() - began)
            folds = [json.loads(p.read_text()) for p in sorted((Path(scratch) / "run" / "folds").glob("*/metrics.json"))]
            result["five_fold_workers"] = workers
            result["five_fold_training_s_summed_over_folds"] = rounded(sum(f["seconds"] for f in folds))
    return result
