"""``factorasm segment``: cross-validated segmentation of framewise classifier scores, with the
raw argmax and an hmmlearn HMM beside the semi-Markov segmenter, and applying a saved segmenter.

:func:`cross_validate` splits the labelled videos into folds (:func:`fold_videos`: every video
alone, ``"loo"``, or ``K`` round-robin groups), fits each method on the other videos only
(:func:`run_fold`: nothing of a test video reaches its fold's fit), and writes to ``out``:

- ``config.json``: the data, the settings, the folds and the library versions;
- ``folds/fold_NNN.json`` and ``.npz``: each fold's test videos, what it fitted and its
  predictions, written as the fold finishes (a crashed run keeps them; ``resume`` skips them);
- ``summary.csv``: per method, accuracy over all frames, edit (mean over videos) and F1@10/25/50
  pooled over the dataset (MS-TCN's evaluation, Abu Farha and Gall, CVPR 2019), then the
  per-video means of accuracy and F1 (columns ``*_video_mean``); the background class is left
  out of edit and F1;
- ``per_video.csv``: every metric per video and method;
- ``predictions/METHOD/VIDEO.txt``: one predicted class name per frame (the ground-truth layout
  of :mod:`factorasm.data.readers.scores`), ``/`` in video names written ``__``;
- ``plots/VIDEO.png``: the true and predicted timelines of every method.

:func:`apply_segmenter` decodes every video of a dataset, labelled or not, with a saved
segmenter and writes ``apply.json`` (what was decoded) and the same predictions (and metrics
where labels exist).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.data.readers.scores import ScoredDataset, ScoredVideo
from factorasm.errors import FactorasmError
from factorasm.pipelines.grid import grid_edge_warning
from factorasm.pipelines.baselines import argmax_labels, fit_counted_hmm, hmmlearn_model
from factorasm.executors import Executor
from factorasm.evaluation.metrics import accuracy, edit_score, f1_at_k, pooled_f1_at_k
from factorasm.files import atomic_write, csv_text, library_versions
from factorasm.text import counted
from factorasm.pipelines.segmenter import Segmenter, SegmenterSettings, fit_segmenter
from factorasm.segmental import labels_to_segments

METHODS = ("argmax", "hmm", "semi-markov", "true-boundaries")
"""``true-boundaries`` is a diagnostic, not a competitor: it reads the test video's true segment
boundaries and labels each segment with the class of the highest summed score, i.e. what the
classifier's evidence alone gives when the segmentation is known."""
DEFAULT_METHODS = METHODS[:3]
Progress = Callable[[str], None]
THRESHOLDS = (10, 25, 50)


class SegmentRunError(FactorasmError):
    """A segmentation run that cannot start or finish; the message says why."""


def fold_videos(num_videos: int, folds: str | int) -> list[list[int]]:
    """Test-video indices per fold: ``"loo"`` one fold per video, an integer ``K >= 2`` the
    round-robin groups ``{k, k + K, ...}``. Needs two videos or more."""
    if num_videos < 2:
        raise SegmentRunError(f"cross-validation needs at least 2 labelled videos, got {num_videos}")
    if folds == "loo":
        return [[k] for k in range(num_videos)]
    if not isinstance(folds, int) or not 2 <= folds <= num_videos:
        raise SegmentRunError(f"folds must be 'loo' or an integer 2..{num_videos} (the labelled videos), got {folds!r}")
    return [list(range(k, num_videos, folds)) for k in range(folds)]


def run_fold(dataset: ScoredDataset, test: Sequence[int], settings: SegmenterSettings,
             methods: Sequence[str]) -> dict[str, object]:
    """Fit ``methods`` on every video of ``dataset`` but ``test`` and predict the ``test`` ones:
    ``{"fitted": {...}, "predictions": {method: [(T_v,) labels per test video]}, "seconds": {...}}``."""
    training = [v for k, v in enumerate(dataset.videos) if k not in set(test)]
    tested = [dataset.videos[k] for k in test]
    predictions: dict[str, list[NDArray[np.intp]]] = {}
    fitted: dict[str, object] = {}
    seconds: dict[str, float] = {}
    for method in methods:
        start = time.perf_counter()
        if method == "argmax":
            predictions[method] = [argmax_labels(v.log_scores) for v in tested]
        elif method == "true-boundaries":
            predictions[method] = [true_boundary_labels(v) for v in tested]
        elif method == "hmm":
            hmm = fit_counted_hmm(training, len(dataset.labels), dataset.background, settings)
            fitted["hmm_weight"] = hmm.weight
            predictions[method] = [hmm.predict(v.log_scores, settings.floor) for v in tested]
        else:
            segmenter = fit_segmenter(training, dataset.labels, dataset.background, settings)
            fitted["semi-markov"] = describe(segmenter)
            predictions[method] = [segmenter.predict(v.log_scores) for v in tested]
        seconds[method] = time.perf_counter() - start
    return {"fitted": fitted, "predictions": predictions, "seconds": seconds}


def true_boundary_labels(video: ScoredVideo) -> NDArray[np.intp]:
    """(T,): each true segment labelled with the class of its highest summed log-score (the
    ``true-boundaries`` diagnostic of :data:`METHODS`)."""
    if video.truth is None:
        raise SegmentRunError(f"video {video.name!r}: true-boundaries needs its labels")
    predicted = np.empty_like(video.truth)
    for segment in labels_to_segments(video.truth):
        frames = slice(segment.start, segment.end + 1)
        predicted[frames] = int(np.argmax(video.log_scores[frames].sum(axis=0)))
    return predicted


def describe(segmenter: Segmenter) -> dict[str, object]:
    """What a fitted segmenter chose, JSON-ready."""
    return {"duration_family": segmenter.duration_family, "w_obs": segmenter.crf.w_obs, "w_seq": segmenter.crf.w_seq,
            "w_dur": segmenter.crf.w_dur, "bias": segmenter.bias.tolist(), **segmenter.fitted}


def check_methods(methods: Sequence[str]) -> tuple[str, ...]:
    """The distinct ``methods``, each one of :data:`METHODS` and runnable here (the HMM needs hmmlearn)."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise SegmentRunError(f"unknown methods {unknown or 'none'}; choose from {', '.join(METHODS)}")
    if "hmm" in methods:
        hmmlearn_model(1)  # raises, naming the extra to install, before any fold starts
    return tuple(dict.fromkeys(methods))


def video_digest(video: ScoredVideo) -> str:
    """SHA-256 of a video's scores and labels: a resumed run must read the same data."""
    digest = hashlib.sha256(np.ascontiguousarray(video.log_scores).tobytes())
    digest.update(b"unlabelled" if video.truth is None else np.ascontiguousarray(video.truth, dtype=np.int64).tobytes())
    return digest.hexdigest()


def cross_validate(dataset: ScoredDataset, out: str | Path, settings: SegmenterSettings | None = None,
                   folds: str | int = "loo", methods: Sequence[str] = DEFAULT_METHODS, executor: Executor | None = None,
                   resume: bool = False, plots: bool = True, progress: Progress = lambda message: None) -> list[dict]:
    """Run the cross-validation of the module docstring on ``executor`` (entered by the caller;
    default this process); returns the ``summary.csv`` rows."""
    settings = settings or SegmenterSettings()
    methods = check_methods(methods)
    unlabelled = [v.name for v in dataset.videos if not v.labelled]
    if unlabelled:
        raise SegmentRunError(f"{dataset.source}: cross-validation needs labels for every video; no labels for "
                              f"{', '.join(unlabelled[:5])}{' ...' if len(unlabelled) > 5 else ''} (add them, or "
                              f"decode them with a saved segmenter: --pipeline)")
    out = Path(out)
    plan = fold_videos(len(dataset.videos), folds)
    config = {"data": str(Path(dataset.source).resolve()), "classifier": dataset.classifier,
              "labels": list(dataset.labels), "background": dataset.background,
              "videos": [v.name for v in dataset.videos], "digests": [video_digest(v) for v in dataset.videos],
              "folds": folds,
              "methods": list(methods), "settings": dataclasses.asdict(settings), "versions": library_versions()}
    _start_folder(out, config, resume)
    todo = [k for k, test in enumerate(plan) if not _fold_done(out, k, dataset, test)]
    progress(f"{counted(len(plan), 'fold')} of {counted(len(dataset.videos), 'video')} "
             f"({len(plan) - len(todo)} done before), methods {', '.join(methods)}")
    failures = []
    bar = _bar(len(todo), "folds")
    for position, result in (executor or Executor()).run(run_fold, [(dataset, plan[k], settings, methods) for k in todo]):
        fold = todo[position]
        if isinstance(result, Exception):
            failures.append((fold, result))
            progress(f"fold {fold} failed: {type(result).__name__}: {result}")
        else:
            _write_fold(out, fold, [dataset.videos[k].name for k in plan[fold]], result)
        bar.update()
    bar.close()
    if failures:
        fold, error = failures[0]
        kept = len(plan) - len(failures)
        where = f"the {kept} others are kept in {out / 'folds'}; rerun with --resume" if kept else "none finished"
        raise SegmentRunError(f"{len(failures)} of {len(plan)} folds failed ({where}); fold {fold}: "
                              f"{type(error).__name__}: {error}") from error
    _warn_at_grid_edge(out, len(plan), settings, progress)
    predicted = _read_predictions(out, plan, dataset, methods)
    rows = write_results(out, dataset, predicted, plots, progress)
    return rows


def _warn_at_grid_edge(out: Path, folds: int, settings: SegmenterSettings, progress: Progress) -> None:
    """The one grid-edge check (:func:`~factorasm.pipelines.grid.grid_edge_warning`) over the
    semi-Markov segmenter's chosen ``w_frame`` of every fold (none when it learned the weight)."""
    if settings.learn_w_obs:
        return
    chosen = []
    for fold in range(folds):
        fitted = json.loads(_fold_path(out, fold).with_suffix(".json").read_text())["fitted"]
        if "w_frame" in fitted.get("semi-markov", {}):
            chosen.append(float(fitted["semi-markov"]["w_frame"]))
    warning = grid_edge_warning(chosen, settings.w_frame_grid, "w_frame") if chosen else None
    if warning is not None:
        progress(f"warning: {warning}")


def apply_segmenter(segmenter: Segmenter, dataset: ScoredDataset, out: str | Path,
                    progress: Progress = lambda message: None) -> list[dict]:
    """Decode every video of ``dataset`` with ``segmenter``; write its predictions to ``out``
    (and ``summary.csv`` / ``per_video.csv`` over the labelled videos). Returns the summary rows."""
    if tuple(dataset.labels) != segmenter.labels:
        differing = next((k for k, (a, b) in enumerate(zip(dataset.labels, segmenter.labels)) if a != b),
                         min(len(dataset.labels), len(segmenter.labels)))
        raise SegmentRunError(f"{dataset.source}: its classes differ from the segmenter's at index {differing} "
                              f"({counted(len(dataset.labels), 'class')} against {len(segmenter.labels)}); the score "
                              f"columns must be the classes the segmenter was fitted on, in order")
    if segmenter.classifier and segmenter.classifier != dataset.classifier:
        progress(f"warning: the segmenter was fitted on {segmenter.classifier!r} scores ({segmenter.data}); "
                 f"these are {dataset.classifier!r} scores")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "apply.json", json.dumps({"data": str(Path(dataset.source).resolve()),
                                                 "classifier": dataset.classifier, "segmenter_trained_on":
                                                 list(segmenter.trained_on), "versions": library_versions()}, indent=1))
    bar = _bar(len(dataset.videos), "videos")
    predicted = {}
    for video in dataset.videos:
        predicted[video.name] = {"semi-markov": segmenter.predict(video.log_scores)}
        bar.update()
    bar.close()
    progress(f"decoded {counted(len(predicted), 'video')}")
    return write_results(out, dataclasses.replace(dataset, background=segmenter.background), predicted, False, progress)


def write_results(out: Path, dataset: ScoredDataset, predicted: dict[str, dict[str, NDArray[np.intp]]],
                  plots: bool, progress: Progress) -> list[dict]:
    """Write ``predictions/``, and over the labelled videos ``per_video.csv``, ``summary.csv``
    and (``plots``) ``plots/``; returns the summary rows."""
    methods = list(next(iter(predicted.values())))
    for method in methods:
        folder = out / "predictions" / method
        folder.mkdir(parents=True, exist_ok=True)
        for name, by_method in predicted.items():
            atomic_write(folder / f"{_file_name(name)}.txt", "".join(f"{dataset.labels[c]}\n" for c in by_method[method]))
    labelled = [v for v in dataset.videos if v.labelled and v.name in predicted]
    if not labelled:
        return []
    background = dataset.background
    per_video = [["video", "method", "frames", "accuracy", "edit", *(f"f1@{k}" for k in THRESHOLDS)]]
    rows = []
    for method in methods:
        preds = [predicted[v.name][method] for v in labelled]
        truths = [v.truth for v in labelled]
        for video, p in zip(labelled, preds):
            per_video.append([video.name, method, len(p), round(accuracy(p, video.truth), 3),
                              round(edit_score(p, video.truth, background), 3),
                              *(round(f1_at_k(p, video.truth, k, background), 3) for k in THRESHOLDS)])
        frames = np.concatenate([p == t for p, t in zip(preds, truths)])
        row = {"method": method, "videos": len(labelled), "frames": int(frames.size),
               "accuracy": 100 * float(frames.mean()),
               "edit": float(np.mean([edit_score(p, t, background) for p, t in zip(preds, truths)]))}
        row.update({f"f1@{k}": pooled_f1_at_k(preds, truths, k, background) for k in THRESHOLDS})
        row["accuracy_video_mean"] = float(np.mean([accuracy(p, t) for p, t in zip(preds, truths)]))
        row.update({f"f1@{k}_video_mean": float(np.mean([f1_at_k(p, t, k, background) for p, t in zip(preds, truths)]))
                    for k in THRESHOLDS})
        rows.append(row)
    atomic_write(out / "per_video.csv", csv_text(per_video))
    header = list(rows[0])
    atomic_write(out / "summary.csv", csv_text([header, *[[_cell(r[h]) for h in header] for r in rows]]))
    if plots:
        _plot_all(out / "plots", dataset, labelled, predicted, progress)
    return rows


def _cell(value: object) -> object:
    return round(value, 3) if isinstance(value, float) else value


def _file_name(video: str) -> str:
    return video.replace("/", "__")


def _plot_all(folder: Path, dataset: ScoredDataset, videos: Sequence[ScoredVideo],
              predicted: dict[str, dict[str, NDArray[np.intp]]], progress: Progress) -> None:
    from factorasm.experiments.plots import plot_timelines

    bar = _bar(len(videos), "plots")
    for video in videos:
        rows = {"true": video.truth, **predicted[video.name]}
        plot_timelines(rows, folder / f"{_file_name(video.name)}.png", title=f"{dataset.classifier}: {video.name}",
                       names=dataset.labels)
        bar.update()
    bar.close()
    progress(f"wrote {counted(len(videos), 'timeline plot')} to {folder}")


# ------------------------------------------------------------------------------ the run folder
def _start_folder(out: Path, config: dict[str, object], resume: bool) -> None:
    config_path = out / "config.json"
    if config_path.is_file():
        if not resume:
            raise SegmentRunError(f"{out} holds a segmentation run (config.json); pass --resume to continue it, "
                                  f"--overwrite to replace it, or choose another --out")
        try:
            before, now = json.loads(config_path.read_text()), json.loads(json.dumps(config))
        except json.JSONDecodeError as error:
            raise SegmentRunError(f"{config_path}, line {error.lineno}: not JSON ({error.msg}); it cannot be "
                                  f"resumed") from None
        if isinstance(before.get("settings"), dict):  # a run recorded before a setting was renamed
            before["settings"] = json.loads(json.dumps(dataclasses.asdict(SegmenterSettings.from_saved(before["settings"]))))
        changed = [k for k in now if k != "versions" and before.get(k) != now[k]]
        if changed:
            why = " (the digests: a video's scores or labels)" if "digests" in changed else ""
            raise SegmentRunError(f"{config_path}: the run there differs in {', '.join(changed)}{why}; resume only "
                                  f"the same run on the same data")
        return
    (out / "folds").mkdir(parents=True, exist_ok=True)
    atomic_write(config_path, json.dumps(config, indent=1))


def _fold_path(out: Path, fold: int) -> Path:
    return out / "folds" / f"fold_{fold:03d}"


def _fold_done(out: Path, fold: int, dataset: ScoredDataset, test: Sequence[int]) -> bool:
    path = _fold_path(out, fold)
    if not (path.with_suffix(".json").is_file() and path.with_suffix(".npz").is_file()):
        return False
    try:
        return json.loads(path.with_suffix(".json").read_text())["test"] == [dataset.videos[k].name for k in test]
    except (json.JSONDecodeError, KeyError, TypeError):
        return False  # unreadable: run the fold again


def _write_fold(out: Path, fold: int, test: list[str], result: dict[str, object]) -> None:
    path = _fold_path(out, fold)
    arrays = {f"{method}__{k}": labels for method, per_video in result["predictions"].items()
              for k, labels in enumerate(per_video)}
    np.savez(path.with_suffix(".tmp.npz"), **arrays)
    path.with_suffix(".tmp.npz").replace(path.with_suffix(".npz"))
    atomic_write(path.with_suffix(".json"), json.dumps({"fold": fold, "test": test, "fitted": result["fitted"],
                                                        "seconds": result["seconds"]}, indent=1))


def _read_predictions(out: Path, plan: list[list[int]], dataset: ScoredDataset,
                      methods: Sequence[str]) -> dict[str, dict[str, NDArray[np.intp]]]:
    predicted: dict[str, dict[str, NDArray[np.intp]]] = {}
    for fold, test in enumerate(plan):
        with np.load(_fold_path(out, fold).with_suffix(".npz"), allow_pickle=False) as arrays:
            for k, index in enumerate(test):
                predicted[dataset.videos[index].name] = {m: arrays[f"{m}__{k}"] for m in methods}
    return {v.name: predicted[v.name] for v in dataset.videos}


def _bar(total: int, unit: str):
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, dynamic_ncols=True, leave=False)

