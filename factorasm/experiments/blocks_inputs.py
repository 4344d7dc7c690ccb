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

**The stream** (:func:`stream_corpus`, joint segmentation): each keyframed video (every labelled
video where none has keyframes) on a grid of
``bin_s``-second bins from 0 to its last IMU sample or stream frame, its truth the state at each
bin's centre, its terms (T, C): the IMU factor's score summed over the samples in each bin and the
template registration summed over the stream frames in it (an ``image-assembly --stream`` run's
``stream_scores/``: every stored frame but the keyframes, which are annotation). The pose-graph
route is not run on the stream: :data:`JOINT_FACTORS` are the factors joint segmentation fuses.

A run folder holds the evidence of one dataset only: each run's ``config.json`` must name the
dataset folder and its candidate states must be the dataset's.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyState
from factorasm.data.format.dataset import Dataset, Video
from factorasm.errors import FactorasmError
from factorasm.experiments.blocks_states import PhysicalStates, state_indices
from factorasm.experiments.image_assembly import ImageRunError, keyframed_vocabulary
from factorasm.experiments.imu_connections import audit_out_of_fold
from factorasm.factors.base import make_factor
from factorasm.factors.imu.connections import labelled_intervals
from factorasm.factors.imu.factor import ConnectionObservations, ImuConnectionFactor
from factorasm.pipelines.joint_segments import StreamVideo
from factorasm.pipelines.known_segments import SegmentVideo

Array = NDArray[np.float64]
BLOCKS_FACTORS = {"imu_connection": "IMU", "template_registration": "VIDEO", "pose_graph": "POSE GRAPH"}
"""The factors the blocks experiment fuses, by the name the paper's tables give their rows."""
FACTOR_TERMS = {"imu_connection": ("imu_connection",), "template_registration": ("template_registration",),
                "pose_graph": ("pose_graph", "pose_graph.components")}
"""Each factor's terms (module docstring)."""
SIGNED_TERMS = ("pose_graph.components",)
"""Terms whose weight may take either sign (``-w log V``)."""
JOINT_FACTORS = ("imu_connection", "template_registration")
"""The factors whose evidence exists on the full streams (module docstring)."""
BIN_S = 1.0
"""Seconds per bin of joint segmentation's grid (five IMU classifier samples; the stream frames
are about three seconds apart): fixed for cost before any run, not tuned."""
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
    keyframed videos in dataset order (cut at their known segments, or on the stream's grid)."""

    candidates: PhysicalStates
    videos: list[SegmentVideo] | list[StreamVideo]


def keyframed_segments(dataset: Dataset, stream: bool = False
                       ) -> tuple[list[Video], dict[str, list[AssemblyState]], dict[str, Array]]:
    """The videos of :func:`~.image_assembly.keyframed_vocabulary` (with ``stream``: every
    labelled one where none has keyframes), each one's per-segment states and its action end
    times; a :class:`BlocksInputError` where there are none or keyframes are not one per segment."""
    try:
        videos, states, _ = keyframed_vocabulary(dataset, stream)
    except ImageRunError as error:
        raise BlocksInputError(str(error)) from None
    ends = {v.name: labelled_intervals(v.labels, dataset.model, str(v.folder / "labels.csv"))[1] for v in videos}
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
    videos, sequences, ends, candidates, columns, run_states, imu = _checked_inputs(dataset, factors, runs)
    corpus = []
    for video in videos:
        truth = state_indices(candidates, sequences[video.name])
        terms: dict[str, Array] = {}
        if "imu_connection" in factors:
            terms["imu_connection"] = _imu_terms(runs["imu"], video.name, ends[video.name], len(truth), imu, candidates)
        if "template_registration" in factors:
            stored = _arrays(runs["image"] / "image_scores" / f"{video.name}.npz", "image scores", "image-assembly")
            terms["template_registration"] = _keyframe_terms(stored, "scores", columns, len(truth), run_states)
        if "pose_graph" in factors:
            stored = _arrays(runs["image"] / "pose_graph" / "detections" / f"{video.name}.npz",
                             "pose-graph detections", "image-assembly --route pose-graph")
            terms["pose_graph"] = _keyframe_terms(stored, "offset", columns, len(truth), run_states)
            terms["pose_graph.components"] = _keyframe_terms(stored, "components", columns, len(truth), run_states)
        times = np.zeros(len(truth))
        for keyframe in video.keyframes:
            times[keyframe.segment] = keyframe.timestamp
        corpus.append(SegmentVideo(video.name, truth, terms, times))
    return BlocksCorpus(candidates, corpus)


def stream_corpus(dataset: Dataset, factors: Sequence[str], runs: dict[str, Path], bin_s: float = BIN_S
                  ) -> BlocksCorpus:
    """Every keyframed video's :class:`StreamVideo` on the ``bin_s`` grid with the terms of
    ``factors`` (of :data:`JOINT_FACTORS`) from ``runs`` (module docstring)."""
    other = [f for f in factors if f not in JOINT_FACTORS]
    if other:
        raise BlocksInputError(f"joint segmentation fuses {', '.join(JOINT_FACTORS)}, the factors with evidence on the "
                               f"full streams; [factors.{other[0]}] scores keyframes only")
    if not (np.isfinite(bin_s) and bin_s > 0):
        raise BlocksInputError(f"the joint grid's bin must be > 0 seconds, got {bin_s}")
    inputs = _checked_inputs(dataset, factors, runs, True)
    return BlocksCorpus(inputs.candidates, [stream_video(inputs, video, factors, runs, bin_s) for video in inputs.videos])


def stream_video(inputs: _Inputs, video: Video, factors: Sequence[str], runs: dict[str, Path], bin_s: float
                 ) -> StreamVideo:
    """One video of :func:`stream_corpus`."""
    samples: dict[str, tuple[Array, Array]] = {}
    if "imu_connection" in factors:
        samples["imu_connection"] = _imu_scores(runs["imu"], video.name, inputs.imu, inputs.candidates)
    if "template_registration" in factors:
        stored = _arrays(runs["image"] / "stream_scores" / f"{video.name}.npz", "stream image scores",
                         "image-assembly --stream")
        scores = np.asarray(stored["scores"], dtype=np.float64)
        if scores.ndim != 2 or scores.shape[1] != inputs.run_states or len(stored["timestamps"]) != len(scores):
            raise BlocksInputError(f"stored stream scores of shape {scores.shape} at {len(stored['timestamps'])} "
                                   f"times for video '{video.name}'; the labels have {inputs.run_states} states "
                                   f"(run it again)")
        samples["template_registration"] = (np.asarray(stored["timestamps"], dtype=np.float64),
                                            scores[:, inputs.columns])
    last = max(float(times.max()) for times, _ in samples.values())
    count = int(np.floor(last / bin_s)) + 1
    centres = (np.arange(count) + 0.5) * bin_s
    states = state_indices(inputs.candidates, inputs.sequences[video.name])
    truth = states[np.searchsorted(inputs.ends[video.name], centres, side="right")]
    terms = {term: summed_rows(np.floor(times / bin_s).astype(np.intp), values, count)
             for term, (times, values) in samples.items()}
    return StreamVideo(video.name, truth, terms, centres)


class _Inputs(NamedTuple):
    """The ``videos`` scored, their ``sequences`` of states and action ``ends``, the
    ``candidates``, each candidate's ``column`` in the image runs' ``run_states`` states, and the
    ``imu`` factor."""

    videos: list[Video]
    sequences: dict[str, list[AssemblyState]]
    ends: dict[str, Array]
    candidates: PhysicalStates
    columns: NDArray[np.intp]
    run_states: int
    imu: ImuConnectionFactor


def _checked_inputs(dataset: Dataset, factors: Sequence[str], runs: dict[str, Path], stream: bool = False) -> _Inputs:
    """The inputs of ``factors``, with every run checked (module docstring)."""
    check_streams(dataset, factors)
    videos, sequences, ends = keyframed_segments(dataset, stream)
    labelled = list(dict.fromkeys(s for v in videos for s in sequences[v.name]))  # the image runs' states
    candidates = PhysicalStates(dataset.model, labelled)
    texts = [str(s) for s in labelled]
    for factor in factors:
        check_run(runs.get(RUN_KINDS[factor]), factor, dataset, texts)
    if "imu_connection" in factors:
        audit_out_of_fold(runs["imu"])
    classes = [candidates.index(s) for s in labelled]
    columns = np.array([classes.index(c) for c in range(len(candidates))], dtype=np.intp)  # first member
    imu = make_factor("imu_connection", dataset.model.factor_specs.get("imu_connection", {}))
    return _Inputs(videos, sequences, ends, candidates, columns, len(labelled), imu)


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


def _imu_scores(run: Path, name: str, factor: ImuConnectionFactor, candidates: PhysicalStates) -> tuple[Array, Array]:
    """The classifier's sample times (G,) and the factor's unweighted score there (G, C)."""
    stored = _arrays(run / "log_odds" / f"{name}.npz", "out-of-fold connection odds", "train-imu")
    observations = ConnectionObservations.create([tuple(p) for p in stored["pairs"]], stored["log_odds"].T,
                                                 stored["valid"].T)
    return np.asarray(stored["times"], dtype=np.float64), factor.unweighted(observations, list(candidates))


def _imu_terms(run: Path, name: str, ends: Array, segments: int, factor: ImuConnectionFactor,
               candidates: PhysicalStates) -> Array:
    """(M, C) the factor's unweighted score summed over the samples in each segment."""
    times, scores = _imu_scores(run, name, factor, candidates)
    return summed_rows(np.searchsorted(ends, times, side="right"), scores, segments)


def summed_rows(rows: NDArray[np.intp], values: Array, count: int) -> Array:
    """(count, C): ``values`` (N, C) summed by their ``rows`` (N,), those at ``count`` or beyond
    left out."""
    summed = np.zeros((count, values.shape[1]))
    inside = rows < count
    np.add.at(summed, rows[inside], values[inside])
    return summed
