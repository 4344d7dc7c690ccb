"""Cross-validation runs: the paper's leave-one-video-out protocol end to end, on disk.

``run_crossval`` prepares every video once (fused poses, frame truths, factor terms; in
parallel), then runs the folds (:func:`~factorasm.pipelines.protocol.run_fold`) on an
executor and writes, under ``out``:

- ``config.json``: model, data, factor and its parameters, fold settings, library versions;
- ``candidates.json``: the corpus states that predictions index (``StateVocabulary`` JSON);
- ``folds/fold_NN.json``: one file per finished fold, written atomically (a temporary file
  renamed into place), so a crash loses no finished fold and ``resume=True`` skips them;
- ``predictions/``: ``states.csv`` and ``actions.csv`` (what the indices mean), and per video
  ``VIDEO/frames.csv`` (time, predicted and true state and action) and ``VIDEO/labels.csv``
  (the predicted actions in the dataset's label format), the layout of
  :mod:`factorasm.experiments.predictions` that ``apply`` and ``decode`` write too;
- ``per_video.csv``: every metric of every test video, with its fold and out-of-vocabulary rate;
- ``summary.csv``: the paper's table, rows ``assembly`` and ``action``, columns ``Accuracy``,
  ``Edit Score`` and ``Overlap Score``, each ``mean+/-std`` over videos (population std); then
  ``F1@k (mean over videos)`` (``mean+/-std``) and ``F1@k (pooled over videos)`` (one number:
  TP, FP and FN summed over the test videos, MS-TCN's convention) for k = 10, 25, 50;
- ``plots/VIDEO.png`` (true vs predicted segments) and ``plots/confusion.png``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from factorasm.assembly import StateVocabulary, load_model
from factorasm.data.format.dataset import Dataset
from factorasm.errors import FactorasmError
from factorasm.evaluation.actions import ActionVocabulary
from factorasm.pipelines.corpus import (
    Corpus,
    cached_dataset,
    candidate_states,
    frame_states,
    prepare_videos,
    single_step_moves,
)
from factorasm.executors import Executor
from factorasm.files import atomic_write, csv_text, library_versions
from factorasm.text import counted
from factorasm.experiments.outputs import (
    load_fold_results,
    result_record,
    summary_table,
    write_outputs,
)
from factorasm.experiments.run_folders import record_run_config
from factorasm.pipelines.grid import grid_edge_warning
from factorasm.pipelines.protocol import FoldResult, FoldSettings, VideoData, run_fold
from factorasm.factors.base import Factor, factors_from_model

Progress = Callable[[str], None]


class CrossvalError(FactorasmError):
    """A cross-validation run that could not finish; finished folds stay on disk."""


@dataclass(frozen=True)
class CrossvalPlan:
    """What a run does: the model file (its factor tables define the factors; its parts must be
    the dataset's), the dataset folder, the factor (by its model-file name), the folds
    (``"loo"`` or a number k of interleaved folds), the fold settings, whether to plot, and
    the seed that draws the k folds (``None``: round-robin; :func:`fold_groups`)."""

    model: Path
    data: Path
    factor_name: str
    folds: str = "loo"
    settings: FoldSettings = field(default_factory=FoldSettings)
    plots: bool = True
    fold_seed: int | None = None


def run_crossval(plan: CrossvalPlan, out: str | Path, executor: Executor, resume: bool = False,
                 progress: Progress = lambda message: None, corpus: Corpus | None = None) -> dict[str, dict[str, str]]:
    """Run ``plan`` into ``out`` (module docstring) and return the summary table
    ``{row: {column: value}}`` (``summary.csv``). ``corpus``: videos already prepared for this plan's
    factor and vocabulary (:func:`prepare_corpus`; runs that differ only in fold settings share
    one). Raises :class:`CrossvalError` naming the failed folds (after writing every other
    fold) if any fold raises."""
    out = Path(out)
    dataset = cached_dataset(plan.data, plan.model)
    factor = _factor(plan.model, dataset, plan.factor_name)
    groups = fold_groups([v.name for v in dataset.videos], plan.folds, plan.fold_seed)
    record_run_config(out, _config(plan, dataset, factor, groups), resume, CrossvalError)
    pending = [k for k in range(len(groups)) if not (out / "folds" / f"fold_{k:02d}.json").exists()]
    progress(f"{out}: {counted(len(groups), 'fold')}, {len(pending)} to run")
    if pending:
        corpus = corpus or prepare_corpus(plan, executor, progress)
        _check_candidates(out, corpus.candidates, finished=len(pending) < len(groups))
        corpus.candidates.to_json(out / "candidates.json")
        failures = _run_folds(corpus, groups, pending, factor, plan.settings, executor, out, progress)
        if failures:
            raise CrossvalError(f"{len(failures)} of {len(groups)} folds failed; the others are in {out / 'folds'}; "
                                + "; ".join(f"fold {k} ({', '.join(groups[k])}): {error!r}" for k, error in failures))
    results = load_fold_results(out)
    chosen = {r["fold"]: r["w_obs"] for r in results}  # one weight per fold, whatever its number of videos
    warning = grid_edge_warning(list(chosen.values()), plan.settings.w_obs_grid, "w_obs")
    if warning is not None and plan.settings.sequence_model:
        progress(f"warning: {warning}")
    actions = ActionVocabulary(StateVocabulary.from_json(dataset.model, out / "candidates.json"))
    videos = {v.name: v for v in dataset.videos}
    labelled = {r["video"]: frame_states(dataset, videos[r["video"]], np.asarray(r["times"], dtype=np.float64))
                for r in results if "times" in r and r["video"] in videos}
    write_outputs(out, results, actions, plan.plots, dataset.frame_rate_hz, labelled)
    return summary_table(results, actions)


def prepare_corpus(plan: CrossvalPlan, executor: Executor, progress: Progress = lambda message: None) -> Corpus:
    """Every video of ``plan.data`` prepared for ``plan``'s factor and vocabulary, on the executor."""
    dataset = cached_dataset(plan.data, plan.model)
    factor = _factor(plan.model, dataset, plan.factor_name)
    candidates = candidate_states(dataset, plan.settings.vocabulary)
    progress(f"preparing {counted(len(dataset.videos), 'video')} for {factor.name} over "
             f"{counted(len(candidates), 'candidate state')}")
    return _prepare(dataset, plan, factor, candidates, executor, progress)


def fold_groups(videos: Sequence[str], folds: str, seed: int | None = None) -> list[list[str]]:
    """Test videos of each fold: ``"loo"``, one per video; ``"k"`` (a number), video ``i`` in
    fold ``i mod k``, or with a ``seed``, the videos of a seeded permutation dealt round-robin
    (so fold membership says nothing about a video's name or position; each fold in the
    original order)."""
    if folds == "loo":
        if seed is not None:
            raise CrossvalError("--fold-seed draws k folds; leave-one-video-out ('loo') has nothing to draw")
        return [[v] for v in videos]
    try:
        k = int(folds)
    except ValueError:
        raise CrossvalError(f"--folds must be 'loo' or a number of folds, got {folds!r}") from None
    if not 2 <= k <= len(videos):
        raise CrossvalError(f"--folds {k}: need 2 <= k <= {len(videos)} (the number of videos)")
    if seed is None:
        return [list(videos[f::k]) for f in range(k)]
    order = np.random.default_rng([seed, 1 << 22]).permutation(len(videos))
    return [[videos[i] for i in sorted(order[f::k])] for f in range(k)]


def chosen_factor(model: str | Path, factor: str | None = None) -> str:
    """``factor``, checked to be one the model file ``model`` declares (a ``[factors.NAME]``
    table), or by default the first it declares; a :class:`CrossvalError` naming the declared ones."""
    names = list(load_model(model).factor_specs)
    if not names:
        raise CrossvalError(f"model file {model} declares no [factors.NAME] table to score with")
    chosen = factor or names[0]
    if chosen not in names:
        raise CrossvalError(f"model file {model} declares no factor {chosen!r}; "
                            f"it declares: {', '.join(names)} (add a [factors.{chosen}] table)")
    return chosen


def _factor(model_path: Path, dataset: Dataset, name: str) -> Factor:
    """The factor ``name`` as the model file declares it, checked against the dataset's model."""
    model = load_model(model_path)
    if model.fingerprint != dataset.model.fingerprint:
        raise CrossvalError(f"model file {model_path} describes another assembly than the dataset's model "
                            f"{dataset.model_path} (parts, contacts or rules differ)")
    factors = factors_from_model(model)
    if name not in factors:
        raise CrossvalError(f"model file {model_path} declares no factor {name!r}; "
                            f"it declares: {', '.join(factors) or 'none'} (add a [factors.{name}] table)")
    return factors[name]


def _config(plan: CrossvalPlan, dataset: Dataset, factor: Factor, groups: list[list[str]]) -> dict[str, object]:
    """Everything that determines the results, and the versions that produced them."""
    return {
        "model": str(plan.model), "model_fingerprint": dataset.model.fingerprint,
        "data": str(plan.data), "data_manifest_sha256": hashlib.sha256((plan.data / "dataset.json").read_bytes()).hexdigest(),
        "factor": factor.name, "factor_parameters": factor.parameters(), "folds": groups,
        "settings": dataclasses.asdict(plan.settings), "versions": library_versions(),
    }


def _check_candidates(out: Path, candidates: StateVocabulary, finished: bool) -> None:
    """Refuse to add folds to a run whose finished folds index other candidates (a run made
    by a version that ordered or labelled them otherwise): their predictions would be misread."""
    path = out / "candidates.json"
    if not finished or not path.exists():
        return
    earlier = StateVocabulary.from_json(candidates.model, path)
    if [s.joints for s in earlier] != [s.joints for s in candidates]:
        raise CrossvalError(f"{out} holds folds over other candidate states than this run's ({path} differs: made by "
                            f"another version of factorasm?); choose another --out")


def _prepare(dataset: Dataset, plan: CrossvalPlan, factor: Factor, candidates: StateVocabulary,
             executor: Executor, progress: Progress) -> Corpus:
    """Every video's :class:`VideoData`, prepared on the executor."""
    videos = prepare_videos(dataset, factor, candidates, executor, progress)
    allowed = single_step_moves(candidates) if plan.settings.vocabulary == "open" else np.zeros((0, 0), bool)
    return Corpus(candidates, videos, allowed)


def _run_folds(corpus: Corpus, groups: list[list[str]], pending: list[int], factor: Factor,
               settings: FoldSettings, executor: Executor, out: Path, progress: Progress) -> list[tuple[int, BaseException]]:
    """Run the pending folds, writing each as it finishes; the failures."""
    tasks = [(corpus, groups[k], factor, settings) for k in pending]  # one corpus object: Dask ships it once
    failures = []
    done = 0
    for index, result in executor.run(_fold_task, tasks):
        fold = pending[index]
        if isinstance(result, BaseException):
            failures.append((fold, result))
            progress(f"fold {fold} ({', '.join(groups[fold])}) FAILED: {result!r}")
            continue
        atomic_write(out / "folds" / f"fold_{fold:02d}.json", json.dumps([result_record(fold, r) for r in result]))
        done += 1
        accuracy = np.mean([r.metrics["assembly"]["accuracy"] for r in result])
        progress(f"fold {done}/{len(pending)} done: {', '.join(groups[fold])} (assembly accuracy {accuracy:.1f})")
    return failures


def _fold_task(corpus: Corpus, test_names: Sequence[str], factor: Factor, settings: FoldSettings) -> list[FoldResult]:
    """One fold: its test videos by name, trained on every other video of the corpus."""
    tests = [v for v in corpus.videos if v.name in test_names]
    training = [v for v in corpus.videos if v.name not in test_names]
    allowed = corpus.allowed if settings.vocabulary == "open" else None
    return run_fold(tests, training, factor, corpus.candidates, settings, allowed)


ABLATION_METRICS = ("Accuracy", "Edit Score", "Overlap Score")
"""The paper's summary columns each ablation row reports, for ``assembly`` and for ``action``."""
ABLATION_F1 = ("F1@50 (mean over videos)", "F1@50 (pooled over videos)")
"""The F1 columns each ablation row reports after them, for ``assembly`` and for ``action``."""
ABLATION_COLUMNS = ("factor", "decoding", "vocabulary",
                    *(f"{row} {metric}" for row in ("assembly", "action") for metric in ABLATION_METRICS),
                    "out-of-vocabulary frames",
                    *(f"{row} {metric}" for row in ("assembly", "action") for metric in ABLATION_F1))


def run_ablation(plan: CrossvalPlan, out: str | Path, executor: Executor, factors: Sequence[str],
                 vocabularies: Sequence[str] = ("closed",), resume: bool = False,
                 progress: Progress = lambda message: None) -> list[dict[str, str]]:
    """The same folds for each factor in ``factors``, each with the sequence model and with
    framewise argmax, for each vocabulary: one run per cell under ``out/ablation/``, and the
    table ``out/ablation.csv`` (rows as :data:`ABLATION_COLUMNS`)."""
    out = Path(out)
    rows = []
    for factor_name in factors:
        for vocabulary in vocabularies:
            corpus = None
            for sequence_model in (True, False):
                settings = dataclasses.replace(plan.settings, vocabulary=vocabulary, sequence_model=sequence_model)
                cell = dataclasses.replace(plan, factor_name=factor_name, settings=settings)
                decoding = "semi-Markov" if sequence_model else "framewise argmax"
                folder = out / "ablation" / f"{factor_name}-{vocabulary}-{'segmental' if sequence_model else 'framewise'}"
                if corpus is None and not (resume and (folder / "summary.csv").exists()):
                    corpus = prepare_corpus(cell, executor, progress)
                table = run_crossval(cell, folder, executor, resume, progress, corpus)
                oov = np.mean([r["out_of_vocabulary"] for r in load_fold_results(folder)])
                rows.append(dict(zip(ABLATION_COLUMNS, [
                    factor_name, decoding, vocabulary,
                    *(table[row][metric] for row in ("assembly", "action") for metric in ABLATION_METRICS),
                    f"{100 * oov:.1f}%",
                    *(table[row][metric] for row in ("assembly", "action") for metric in ABLATION_F1)])))
    atomic_write(out / "ablation.csv", csv_text([list(ABLATION_COLUMNS)] + [list(r.values()) for r in rows]))
    return rows


def decode_video(plan: CrossvalPlan, video: str, executor: Executor | None = None,
                 progress: Progress = lambda message: None) -> tuple[FoldResult, VideoData, StateVocabulary]:
    """Fit on every other video of ``plan.data`` and decode ``video`` (one fold of
    :func:`run_crossval`, nothing written): the fold's result, the video and the candidates."""
    dataset = cached_dataset(plan.data, plan.model)
    names = [v.name for v in dataset.videos]
    if video not in names:
        raise CrossvalError(f"no video {video!r} in {plan.data}; videos: {', '.join(names)}")
    if len(names) < 2:
        raise CrossvalError(f"{plan.data} has one video; decoding needs others to train on")
    corpus = prepare_corpus(plan, executor or Executor(), progress)
    factor = _factor(plan.model, dataset, plan.factor_name)
    (result,) = _fold_task(corpus, [video], factor, plan.settings)
    return result, next(v for v in corpus.videos if v.name == video), corpus.candidates
