"""``factorasm segment``: cross-validated segmentation of framewise classifier scores, the
semi-Markov segmenter beside the rungs of a baseline ladder (:data:`~factorasm.experiments.segment_folds.METHODS`),
and applying a saved segmenter.

:func:`cross_validate` splits the labelled videos into folds (:func:`fold_videos`: every video
alone, ``"loo"``, or ``K`` groups dealt from the sorted video names by ``fold_seed``), fits each method on the other videos only
(:func:`run_fold`: nothing of a test video reaches its fold's fit), and writes to ``out``:

- ``config.json``: the data, the settings, the folds and the library versions;
- ``folds/fold_NNN.json`` and ``.npz``: each fold's test videos, what it fitted, its
  predictions and its calibration bins, written as the fold finishes (a crashed run keeps them;
  ``resume`` skips them);
- ``marginals/METHOD/VIDEO.npy``: (T, C) float32 per-frame posterior marginals at the method's
  fitted temperature (:mod:`~factorasm.experiments.segment_folds`), unless ``marginals=False``;
- ``summary.csv``: per method, accuracy over all frames, edit (mean over videos) and F1@10/25/50
  pooled over the dataset (MS-TCN's evaluation, Abu Farha and Gall, CVPR 2019), then the
  per-video means of accuracy and F1 (columns ``*_video_mean``), and the expected calibration
  error of the marginals before and after the temperature (``ece_raw``, ``ece``) with the
  median temperature over folds; the background class is left out of edit and F1;
- ``per_video.csv``: every metric per video and method;
- ``predictions/METHOD/VIDEO.txt``: one predicted class name per frame (the ground-truth layout
  of :mod:`factorasm.data.readers.scores`), ``/`` in video names written ``__``;
- ``plots/VIDEO.png``: the true and predicted timelines of every method; ``plots/reliability.png``
  the reliability diagram of every method's marginals, before and after the temperature.

:func:`apply_segmenter` decodes every video of a dataset, labelled or not, with a saved
segmenter and writes ``apply.json`` (what was decoded) and the same predictions (and metrics
where labels exist) and marginals, at the segmenter's temperature.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.data.readers.scores import ScoredDataset, ScoredVideo
from factorasm.pipelines.grid import grid_edge_warning
from factorasm.pipelines.baselines import hmmlearn_model
from factorasm.executors import Executor
from factorasm.evaluation.calibration import ReliabilityBins
from factorasm.evaluation.metrics import accuracy, edit_score, f1_at_k, pooled_f1_at_k
from factorasm.files import atomic_write, csv_text, library_versions
from factorasm.text import counted
from factorasm.experiments.segment_folds import DEFAULT_METHODS, METHODS, SegmentRunError, run_fold, tempered_marginals
from factorasm.pipelines.segmenter import Segmenter, SegmenterSettings
from factorasm.pipelines.selection import SettingsGrid, deal_folds

Progress = Callable[[str], None]
THRESHOLDS = (10, 25, 50)


def fold_videos(names: Sequence[str], folds: str | int, seed: int = 0) -> list[list[int]]:
    """Test-video indices (into ``names``) per fold: ``"loo"`` one fold per video (in ``names``
    order), an integer ``K >= 2`` the sorted names dealt into ``K`` groups by ``seed``
    (:func:`~factorasm.pipelines.selection.deal_folds`: never dependent on the order a reader
    lists the videos in). Needs two videos or more."""
    num_videos = len(names)
    if num_videos < 2:
        raise SegmentRunError(f"cross-validation needs at least 2 labelled videos, got {num_videos}")
    if folds == "loo":
        return [[k] for k in range(num_videos)]
    if not isinstance(folds, int) or not 2 <= folds <= num_videos:
        raise SegmentRunError(f"folds must be 'loo' or an integer 2..{num_videos} (the labelled videos), got {folds!r}")
    return deal_folds(names, folds, seed)


def check_methods(methods: Sequence[str]) -> tuple[str, ...]:
    """The distinct ``methods``, each one of :data:`METHODS` and runnable here (the HMM needs hmmlearn)."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise SegmentRunError(f"unknown methods {unknown or 'none'}; choose from {', '.join(METHODS)}")
    if {"hmm", "hmm-blocks"} & set(methods):
        hmmlearn_model(1)  # raises, naming the extra to install, before any fold starts
    return tuple(dict.fromkeys(methods))


def video_digest(video: ScoredVideo) -> str:
    """SHA-256 of a video's scores and labels: a resumed run must read the same data."""
    digest = hashlib.sha256(np.ascontiguousarray(video.log_scores).tobytes())
    digest.update(b"unlabelled" if video.truth is None else np.ascontiguousarray(video.truth, dtype=np.int64).tobytes())
    return digest.hexdigest()


def cross_validate(dataset: ScoredDataset, out: str | Path, settings: SegmenterSettings | None = None,
                   folds: str | int = "loo", methods: Sequence[str] = DEFAULT_METHODS, executor: Executor | None = None,
                   resume: bool = False, plots: bool = True, progress: Progress = lambda message: None,
                   fold_seed: int = 0, marginals: bool = True, selection: SettingsGrid | None = None) -> list[dict]:
    """Run the cross-validation of the module docstring on ``executor`` (entered by the caller;
    default this process), each fold choosing its settings from ``selection`` by nested
    cross-validation on its training videos where given; returns the ``summary.csv`` rows."""
    settings = settings or SegmenterSettings()
    methods = check_methods(methods)
    unlabelled = [v.name for v in dataset.videos if not v.labelled]
    if unlabelled:
        raise SegmentRunError(f"{dataset.source}: cross-validation needs labels for every video; no labels for "
                              f"{', '.join(unlabelled[:5])}{' ...' if len(unlabelled) > 5 else ''} (add them, or "
                              f"decode them with a saved segmenter: --pipeline)")
    out = Path(out)
    plan = fold_videos([v.name for v in dataset.videos], folds, fold_seed)
    config = {"data": str(Path(dataset.source).resolve()), "classifier": dataset.classifier,
              "labels": list(dataset.labels), "background": dataset.background,
              "videos": [v.name for v in dataset.videos], "digests": [video_digest(v) for v in dataset.videos],
              "folds": folds, "fold_seed": fold_seed if folds != "loo" else None,
              "methods": list(methods), "settings": dataclasses.asdict(settings), "marginals": marginals,
              "selection": None if selection is None else selection.to_json(),
              "versions": library_versions()}
    _start_folder(out, config, resume)
    todo = [k for k, test in enumerate(plan) if not _fold_done(out, k, dataset, test)]
    progress(f"{counted(len(plan), 'fold')} of {counted(len(dataset.videos), 'video')} "
             f"({len(plan) - len(todo)} done before), methods {', '.join(methods)}")
    failures = []
    bar = _bar(len(todo), "folds")
    for position, result in (executor or Executor()).run(run_fold, [(dataset, plan[k], settings, methods, selection)
                                                                                for k in todo]):
        fold = todo[position]
        if isinstance(result, Exception):
            failures.append((fold, result))
            progress(f"fold {fold} failed: {type(result).__name__}: {result}")
        else:
            _write_fold(out, fold, [dataset.videos[k].name for k in plan[fold]], result, marginals)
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
    return write_results(out, dataset, predicted, plots, progress, _read_calibration(out, len(plan)))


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
    seen = [v.name for v in dataset.videos if v.labelled and v.name in set(segmenter.trained_on)]
    if seen:
        progress(f"warning: the segmenter was fitted on {counted(len(seen), 'of these labelled video')} "
                 f"({', '.join(seen[:3])}{' ...' if len(seen) > 3 else ''}): their metrics are not held-out figures "
                 f"(apply.json lists them)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "apply.json", json.dumps({"data": str(Path(dataset.source).resolve()),
                                                 "classifier": dataset.classifier, "segmenter_trained_on":
                                                 list(segmenter.trained_on), "labelled_videos_it_was_fitted_on": seen,
                                                 "versions": library_versions()}, indent=1))
    bar = _bar(len(dataset.videos), "videos")
    predicted = {}
    for video in dataset.videos:
        predicted[video.name] = {"semi-markov": segmenter.predict(video.log_scores)}
        bar.update()
    bar.close()
    before, after, written = tempered_marginals(lambda x: segmenter.marginals(x, calibrated=False),
                                                segmenter.temperature, dataset.videos)
    for video, values in zip(dataset.videos, written):
        save_array(out / "marginals" / "semi-markov" / f"{_file_name(video.name)}.npy", values)
    progress(f"decoded {counted(len(predicted), 'video')}")
    calibration = {"semi-markov": MethodCalibration(before, after, (segmenter.temperature,))}
    return write_results(out, dataclasses.replace(dataset, background=segmenter.background), predicted, False, progress,
                         calibration)


def write_results(out: Path, dataset: ScoredDataset, predicted: dict[str, dict[str, NDArray[np.intp]]],
                  plots: bool, progress: Progress,
                  calibration: Mapping[str, MethodCalibration] | None = None) -> list[dict]:
    """Write ``predictions/``, and over the labelled videos ``per_video.csv``, ``summary.csv``
    (with the ``calibration`` columns of the methods it holds) and (``plots``) ``plots/``;
    returns the summary rows."""
    calibration = calibration or {}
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
        nan = float("nan")
        row.update(calibration[method].columns() if method in calibration
                   else {"ece_raw": nan, "ece": nan, "temperature": nan})
        rows.append(row)
    atomic_write(out / "per_video.csv", csv_text(per_video))
    header = list(rows[0])
    atomic_write(out / "summary.csv", csv_text([header, *[[_cell(r[h]) for h in header] for r in rows]]))
    if plots:
        _plot_all(out / "plots", dataset, labelled, predicted, progress)
        if calibration:
            from factorasm.experiments.plots import plot_reliability

            plot_reliability({m: (calibration[m].before, calibration[m].after) for m in methods if m in calibration},
                             out / "plots" / "reliability.png", title=dataset.classifier)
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


def _write_fold(out: Path, fold: int, test: list[str], result: dict[str, object], marginals: bool) -> None:
    """The fold's marginals (``marginals``), predictions and, last (it marks the fold done), its json."""
    path = _fold_path(out, fold)
    if marginals:
        for method, per_video in result["marginals"].items():
            for name, values in zip(test, per_video):
                save_array(out / "marginals" / method / f"{_file_name(name)}.npy", values)
    arrays = {f"{method}__{k}": labels for method, per_video in result["predictions"].items()
              for k, labels in enumerate(per_video)}
    np.savez(path.with_suffix(".tmp.npz"), **arrays)
    path.with_suffix(".tmp.npz").replace(path.with_suffix(".npz"))
    atomic_write(path.with_suffix(".json"), json.dumps({"fold": fold, "test": test, "fitted": result["fitted"],
                                                        "calibration": result["calibration"],
                                                        "seconds": result["seconds"]}, indent=1))


def save_array(path: Path, values: NDArray) -> None:
    """``np.save`` to a temporary file beside ``path``, renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.tmp.npy")
    np.save(temporary, values)
    temporary.replace(path)


@dataclasses.dataclass(frozen=True)
class MethodCalibration:
    """A method's reliability bins over the test videos, before and after its temperatures (one
    per fold)."""

    before: ReliabilityBins
    after: ReliabilityBins
    temperatures: tuple[float, ...]

    def columns(self) -> dict[str, float]:
        """The summary columns: ``ece_raw``, ``ece`` (percent) and the median ``temperature``."""
        return {"ece_raw": self.before.ece(), "ece": self.after.ece(), "temperature": float(np.median(self.temperatures))}


def _read_calibration(out: Path, folds: int) -> dict[str, MethodCalibration]:
    """Every method's :class:`MethodCalibration`, summed over the folds' json files."""
    summed: dict[str, MethodCalibration] = {}
    for fold in range(folds):
        for method, saved in json.loads(_fold_path(out, fold).with_suffix(".json").read_text()).get("calibration", {}).items():
            before, after = ReliabilityBins.from_json(saved["before"]), ReliabilityBins.from_json(saved["after"])
            if method in summed:
                known = summed[method]
                before, after = known.before + before, known.after + after
                temperatures = (*known.temperatures, saved["temperature"])
            else:
                temperatures = (saved["temperature"],)
            summed[method] = MethodCalibration(before, after, temperatures)
    return summed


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

