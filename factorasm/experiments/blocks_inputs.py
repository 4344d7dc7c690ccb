"""The blocks experiment's evidence: every keyframed video cut at its known segments, with each
declared factor's segment scores over the corpus candidates, read from the runs that cache them.

- **Candidates**: every physical state (:class:`~.blocks_states.PhysicalStates`: colours
  told apart, up to each brick's own turns) that the keyframed videos' labels pass through, in
  an order that depends on the states alone; each fold keeps its training ones. The image runs
  scored every labelled state; a physical state takes its first labelled member's scores (its
  members render alike).
- **Segments** (:func:`~factorasm.factors.imu.connections.labelled_intervals`): state ``s_m``
  holds from the end of action ``m - 1`` to the end of action ``m``; one keyframe each.
- **Terms**, each (M, C) float64 (:class:`~factorasm.pipelines.known_segments.SegmentVideo`):

  - ``imu_connection``: the factor's unweighted score (:mod:`factorasm.factors.imu.factor`, the
    model file's ``form``) summed over the classifier samples inside the segment, from a
    ``train-imu`` run's out-of-fold odds (audited: no video's odds come from a classifier that
    trained on it);
  - ``template_registration``: the keyframe's cached registration score (an ``image-assembly``
    run's ``image_scores/``);
  - ``pose_graph`` and ``pose_graph.components``: the pose-graph route's evidence at ``V = 1 m^3``
    and its count of components with a part seen (``pose_graph/detections/``), so that
    ``w * offset + b * components`` is the factor at weight ``w`` and ``log V = -b / w``.

A run folder holds the evidence of one dataset only: each run's ``config.json`` must name the
dataset folder and its candidate states must be the dataset's.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.data.format.dataset import Dataset, Video
from factorasm.errors import FactorasmError
from factorasm.experiments.blocks_states import PhysicalStates, state_indices
from factorasm.experiments.imu_connections import audit_out_of_fold
from factorasm.factors.base import make_factor
from factorasm.factors.imu.connections import labelled_intervals
from factorasm.factors.imu.factor import ConnectionObservations, ImuConnectionFactor
from factorasm.pipelines.known_segments import SegmentVideo

Array = NDArray[np.float64]
BLOCKS_FACTORS = {"imu_connection": "IMU", "template_registration": "VIDEO", "pose_graph": "POSE GRAPH"}
"""The factors the blocks experiment fuses, by the name the paper's tables give their rows."""
FACTOR_TERMS = {"imu_connection": ("imu_connection",), "template_registration": ("template_registration",),
                "pose_graph": ("pose_graph", "pose_graph.components")}
"""Each factor's terms (module docstring)."""
SIGNED_TERMS = ("pose_graph.components",)
"""Terms whose weight may take either sign (``-w log V``)."""
RUN_KINDS = {"imu_connection": "imu", "template_registration": "image", "pose_graph": "image"}
"""Which cached run each factor reads: a ``train-imu`` run or an ``image-assembly`` run."""
RUN_CONFIGS = {"imu_connection": ("config.json", "train-imu"), "template_registration": ("config.json", "image-assembly"),
               "pose_graph": ("pose_graph/config.json", "image-assembly --route pose-graph")}
"""Where in its run each factor's evidence records its configuration, and the command that makes it."""


class BlocksInputError(FactorasmError):
    """Evidence the blocks experiment cannot read: a missing stream, run or video; names which."""


@dataclass(frozen=True)
class BlocksCorpus:
    """``candidates`` (the states every video's truth and terms index) and ``videos``, the
    keyframed videos in dataset order."""

    candidates: PhysicalStates
    videos: list[SegmentVideo]


def keyframed_segments(dataset: Dataset) -> tuple[list[Video], dict[str, list[AssemblyState]], dict[str, Array]]:
    """The keyframed videos, each one's per-segment states and its action end times; a
    :class:`BlocksInputError` where none has keyframes or a video's keyframes are not one per
    segment."""
    videos = [v for v in dataset.videos if v.keyframes]
    if not videos:
        raise BlocksInputError(f"{dataset.root}: no video has keyframes (keyframes.csv); --segments known needs one "
                               f"keyframe per labelled segment (or run --segments joint on the full streams)")
    states, ends = {}, {}
    for video in videos:
        states[video.name], ends[video.name] = labelled_intervals(video.labels, dataset.model,
                                                                  str(video.folder / "labels.csv"))
        if sorted(k.segment for k in video.keyframes) != list(range(len(states[video.name]))):
            raise BlocksInputError(f"{video.folder / 'keyframes.csv'}: keyframes of segments "
                                   f"{sorted(k.segment for k in video.keyframes)}, the labels have "
                                   f"{len(states[video.name])} segments; one keyframe per segment")
    return videos, states, ends


def check_streams(dataset: Dataset, factors: Sequence[str]) -> None:
    """A :class:`BlocksInputError` for a declared factor whose data stream the dataset lacks, or
    a factor the blocks experiment does not fuse."""
    unknown = [f for f in factors if f not in BLOCKS_FACTORS]
    if unknown:
        raise BlocksInputError(f"the blocks experiment fuses {', '.join(BLOCKS_FACTORS)}; the model file declares "
                               f"[factors.{unknown[0]}] (remove it, or run another model)")
    needs = {"imu_connection": ("imu", "IMU streams (imu_PART.csv, the manifest's \"imu\" entry)"),
             "template_registration": ("rgbd", "RGB-D frames (the manifest's \"rgbd\" entry)"),
             "pose_graph": ("rgbd", "RGB-D frames (the manifest's \"rgbd\" entry)")}
    for factor in factors:
        attribute, stream = needs[factor]
        if getattr(dataset, attribute) is None:
            raise BlocksInputError(f"the model file declares [factors.{factor}], whose data stream {dataset.root} "
                                   f"lacks: {stream}; remove the factor or record the stream")


def blocks_corpus(dataset: Dataset, factors: Sequence[str], runs: dict[str, Path]) -> BlocksCorpus:
    """Every keyframed video's :class:`SegmentVideo` with the terms of ``factors`` from ``runs``
    (``{"imu": train-imu folder, "image": image-assembly folder}``, module docstring)."""
    check_streams(dataset, factors)
    videos, sequences, ends = keyframed_segments(dataset)
    labelled = list(dict.fromkeys(s for v in videos for s in sequences[v.name]))  # the image runs' states
    candidates = PhysicalStates(dataset.model, labelled)
    texts = [str(s) for s in labelled]
    for factor in factors:
        check_run(runs.get(RUN_KINDS[factor]), factor, dataset, texts)
    if "imu_connection" in factors:
        audit_out_of_fold(runs["imu"])
    classes = [candidates.index(s) for s in labelled]
    image_columns = np.array([classes.index(c) for c in range(len(candidates))], dtype=np.intp)  # first member
    imu = make_factor("imu_connection", dataset.model.factor_specs.get("imu_connection", {}))
    corpus = []
    for video in videos:
        truth = state_indices(candidates, sequences[video.name])
        terms: dict[str, Array] = {}
        if "imu_connection" in factors:
            terms["imu_connection"] = _imu_terms(runs["imu"], video.name, ends[video.name], len(truth), imu, candidates)
        if "template_registration" in factors:
            stored = _arrays(runs["image"] / "image_scores" / f"{video.name}.npz", "image scores", "image-assembly")
            terms["template_registration"] = _keyframe_terms(stored, "scores", image_columns, len(truth),
                                                             len(labelled))
        if "pose_graph" in factors:
            stored = _arrays(runs["image"] / "pose_graph" / "detections" / f"{video.name}.npz",
                             "pose-graph detections", "image-assembly --route pose-graph")
            terms["pose_graph"] = _keyframe_terms(stored, "offset", image_columns, len(truth), len(labelled))
            terms["pose_graph.components"] = _keyframe_terms(stored, "components", image_columns, len(truth),
                                                             len(labelled))
        times = np.zeros(len(truth))
        for keyframe in video.keyframes:
            times[keyframe.segment] = keyframe.timestamp
        corpus.append(SegmentVideo(video.name, truth, terms, times))
    return BlocksCorpus(candidates, corpus)


def check_run(run: Path | None, factor: str, dataset: Dataset, states: Sequence[str]) -> dict:
    """The configuration of the run that holds ``factor``'s evidence, checked to exist and to
    have read this dataset (and, for the image routes, to have scored ``states``: the texts of
    the keyframed videos' labelled states in the order first seen)."""
    name, command = RUN_CONFIGS[factor]
    if run is None or not (run / name).is_file():
        raise BlocksInputError(f"[factors.{factor}] needs a `factorasm {command}` run of {dataset.root}"
                               f"{f'; {run} holds none ({name})' if run else ''}: run it and pass its folder, "
                               f"or let crossval run it")
    config = json.loads((run / name).read_text())
    if Path(config.get("data", "")).resolve() != Path(dataset.root).resolve():
        raise BlocksInputError(f"{run / name}: a run of {config.get('data')}, not of {dataset.root}")
    if RUN_KINDS[factor] == "image" and config.get("states") != list(states):
        raise BlocksInputError(f"{run / name}: its candidate states are not those of {dataset.root}'s labels; "
                               f"run {command} again")
    return config


def _arrays(path: Path, what: str, command: str) -> dict[str, NDArray]:
    if not path.is_file():
        raise BlocksInputError(f"no {what} for video '{path.stem}' ({path}); run `factorasm {command}` "
                               f"(--resume finishes a run)")
    with np.load(path) as stored:
        return {key: stored[key] for key in stored.files}


def _keyframe_terms(stored: dict[str, NDArray], key: str, columns: NDArray[np.intp], segments: int,
                    states: int) -> Array:
    """(M, C) from the stored (K, S_run) ``key``: row ``m`` the keyframe of segment ``m``, column
    ``c`` the run's state ``columns[c]``."""
    values, marks = np.asarray(stored[key], dtype=np.float64), np.asarray(stored["segments"], dtype=np.intp)
    if values.shape != (segments, states) or sorted(marks) != list(range(segments)):
        raise BlocksInputError(f"stored {key} of shape {values.shape} for segments {sorted(marks)}; the labels "
                               f"have {segments} segments and {states} states (run it again)")
    terms = np.empty((segments, len(columns)))
    terms[marks] = values[:, columns]
    return terms


def _imu_terms(run: Path, name: str, ends: Array, segments: int, factor: ImuConnectionFactor,
               candidates: PhysicalStates) -> Array:
    """(M, C) the factor's unweighted score summed over the samples in each segment."""
    stored = _arrays(run / "log_odds" / f"{name}.npz", "out-of-fold connection odds", "train-imu")
    observations = ConnectionObservations.create([tuple(p) for p in stored["pairs"]], stored["log_odds"].T,
                                                 stored["valid"].T)
    scores = factor.unweighted(observations, list(candidates))  # (G, C)
    segment = np.searchsorted(ends, stored["times"], side="right")
    summed = np.zeros((segments, len(candidates)))
    inside = segment < segments
    np.add.at(summed, segment[inside], scores[inside])
    return summed

