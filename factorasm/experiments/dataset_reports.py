"""Reports on a dataset or a label file: ``factorasm check``, ``audit``, ``plot`` and ``labels`` as functions.

:func:`dataset_summary` validates a dataset folder (every file, line and field is read by
:func:`~factorasm.data.format.dataset.load_dataset`; the labels are replayed on the model) and
says what it holds: cameras and markers, and per video its marker frames and their time span,
detections, other streams (RGB-D frames, IMUs, keyframes) and labelled actions.
:func:`audit_folder` measures what a dataset's geometry and IMU jolts give away about its labels,
:func:`plot_dataset_video` draws one video, :func:`replay_labels` replays a ``labels.csv`` file on a model.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from factorasm.assembly import StateVocabulary, load_model
from factorasm.assembly.labels import actions_from_labels, read_labels, state_sequence
from factorasm.data.format.dataset import Dataset, Video, load_dataset
from factorasm.errors import FactorasmError
from factorasm.experiments.apply import select_videos
from factorasm.experiments.blocks_plots import plot_blocks_video
from factorasm.experiments.plots import plot_video
from factorasm.text import counted
from factorasm.twins.common.audit import audit_dataset
from factorasm.twins.blocks.snap_audit import audit_snap_timing
from factorasm.twins.common.imu_audit import audit_imu_boundaries


@dataclass(frozen=True)
class VideoSummary:
    """One video of :class:`DatasetSummary`: marker ``frames`` (distinct detection times) and
    their ``span`` (first and last, s; ``None`` without detections), ``detections`` in all,
    its other ``streams`` (described), and its labelled ``actions`` (``None``: unlabelled)."""

    name: str
    frames: int
    span: tuple[float, float] | None
    detections: int
    streams: tuple[str, ...]
    actions: int | None

    def line(self) -> str:
        span = f"{self.span[0]:.1f}-{self.span[1]:.1f} s" if self.span else "no detections"
        labels = "unlabelled" if self.actions is None else counted(self.actions, "labelled action")
        streams = "".join(f", {s}" for s in self.streams)
        return f"  {self.name}: {counted(self.frames, 'marker frame')} ({span}), " \
               f"{counted(self.detections, 'detection')}{streams}, {labels}"


@dataclass(frozen=True)
class DatasetSummary:
    """What :func:`dataset_summary` found: the dataset, each video's summary, and the number of
    distinct states (up to symmetry) its labels pass through."""

    dataset: Dataset
    videos: tuple[VideoSummary, ...]
    distinct_states: int

    def lines(self) -> list[str]:
        """What ``factorasm check`` prints: the dataset, a line per video, the totals."""
        dataset = self.dataset
        markers = sum(len(b) for b in dataset.bundles.values())
        head = (f"{dataset.root}: dataset {dataset.name!r}, model {dataset.model.name!r} ({dataset.model_path}), "
                f"{counted(len(dataset.cameras), 'camera')} ({', '.join(dataset.cameras)}), "
                f"{counted(markers, 'marker')} on {counted(len(dataset.bundles), 'part')}")
        labelled = sum(v.actions is not None for v in self.videos)
        tail = (f"{counted(len(self.videos), 'video')}, {labelled} labelled; "
                f"{counted(self.distinct_states, 'distinct state')} in the labels (up to symmetry); valid")
        return [head, *(v.line() for v in self.videos), tail]


def dataset_summary(data: str | Path, model: str | Path | None = None) -> DatasetSummary:
    """Validate the dataset folder ``data`` (with ``model`` in place of its manifest's, where
    given) and summarise it (module docstring); a :class:`FactorasmError` names the file, line
    and field of the first problem."""
    dataset = load_dataset(data, model=model)
    states = StateVocabulary(dataset.model)
    videos = []
    for video in dataset.videos:
        actions = None
        if video.labelled:
            sequence = state_sequence(video.labels, dataset.model, source=video.folder / "labels.csv")
            for state in sequence:
                states.add(state)
            actions = len(sequence) - 1
        videos.append(_video_summary(video, actions))
    return DatasetSummary(dataset, tuple(videos), len(states))


def _video_summary(video: Video, actions: int | None) -> VideoSummary:
    times = sorted({float(t) for table in video.markers.values() for t in table.timestamp})
    streams = []
    if video.rgbd is not None:
        streams.append(f"{counted(len(video.rgbd), 'RGB-D frame')}")
    if video.imus:
        samples = sum(len(t.timestamp) for t in video.imus.values())
        streams.append(f"IMUs on {counted(len(video.imus), 'part')} ({counted(samples, 'sample')})")
    if video.keyframes:
        streams.append(counted(len(video.keyframes), "keyframe"))
    return VideoSummary(video.name, len(times), (times[0], times[-1]) if times else None,
                        sum(len(t.timestamp) for t in video.markers.values()), tuple(streams), actions)


def audit_folder(data: str | Path, tol_m: float = 0.03, tol_deg: float = 10.0) -> dict[str, object]:
    """What the dataset folder ``data`` gives away about its labels: the marker geometry's
    audit (:func:`~factorasm.twins.common.audit.audit_dataset`, joints within ``tol_m`` and
    ``tol_deg``) where it has detections, the IMU jolts' (keys ``imu_...``,
    :func:`~factorasm.twins.common.imu_audit.audit_imu_boundaries`) where it has IMUs, and on a
    blocks twin (IMUs and a ``truth/`` folder) the true snaps against the labels (keys
    ``twin_snap_...``, :func:`~factorasm.twins.blocks.snap_audit.audit_snap_timing`)."""
    dataset = load_dataset(data)
    has_markers = any(len(t.timestamp) for v in dataset.videos for t in v.markers.values())
    has_imus = any(v.imus for v in dataset.videos)
    if not has_markers and not has_imus:
        raise FactorasmError(f"{data}: no marker detections and no IMU tables: nothing to audit")
    result: dict[str, object] = {}
    if has_markers:
        result |= audit_dataset(dataset, tol_m, tol_deg).as_dict()
    if has_imus:
        result |= {f"imu_{k}": v for k, v in audit_imu_boundaries(dataset).items()}
    if has_imus and (Path(data) / "truth").is_dir():  # a blocks twin: its snaps against its labels
        result |= {f"twin_snap_{k}": v for k, v in audit_snap_timing(data, dataset).items()}
    return result


def plot_dataset_video(data: str | Path, video: str, out: str | Path) -> Path:
    """Write a PNG of the video ``video`` of the dataset folder ``data`` to ``out`` and return
    its path: a blocks video (IMUs or RGB-D) by :func:`~factorasm.experiments.blocks_plots.plot_blocks_video`,
    any other by :func:`~factorasm.experiments.plots.plot_video`."""
    dataset = load_dataset(data)
    (chosen,) = select_videos(dataset, [video])
    if chosen.imus or chosen.rgbd is not None:
        return plot_blocks_video(dataset, chosen, out)
    return plot_video(dataset, chosen, out)


def replay_labels(model: str | Path, labels: str | Path) -> list[str]:
    """Replay the label file ``labels`` on the model ``model``: a line per action (its interval
    and the state difference it makes), then the count of actions and distinct states."""
    assembly = load_model(model)
    rows = read_labels(labels, assembly)
    states = state_sequence(rows, assembly, source=labels)
    lines = [f"[{labelled.start:8.2f}, {labelled.end:8.2f}] {after - before!r}"
             for labelled, before, after in zip(actions_from_labels(rows, assembly, labels), states, states[1:])]
    return [*lines, f"{counted(len(states) - 1, 'action')}, "
                    f"{counted(len(StateVocabulary(assembly, states)), 'distinct state')} up to symmetry"]
