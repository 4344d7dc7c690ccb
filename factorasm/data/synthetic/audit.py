"""What a dataset gives away: label boundaries that coincide with geometry, and teleports.

Both measures read only what a recording has (the dataset folder: detections fused into part
poses, and the labels), so they apply to any dataset in the format, the twins' and real ones:

- **Boundary give-away.** For each connect action, the frames from 2 s before its labelled
  start to one frame after its labelled end; ``onset`` is the first of them at which its two
  parts are within ``tol_m`` and ``tol_deg`` of the joint's nominal relative pose (both parts
  observed), and ``settled`` the first from which every frame that observes both parts stays
  within. An action *gives its end away* when that time is within one frame of the labelled
  end (either side). A twin whose parts mate only as the label ends lets a model read the
  boundary off the geometry: the twin before this audit existed gave 53% (onset) and 62%
  (settled) at seed 7.
- **Jumps.** The largest distance a fused part position moves between consecutive frames
  that both observe it. Real parts move at hand speeds (about 1 m/s at most, 0.5 m a frame
  at 2 fps); a larger jump is a teleport, or an outlier the fusion kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from factorasm.assembly.labels import actions_from_labels, state_sequence
from factorasm.data.dataset import Dataset
from factorasm.geometry.lie import inverse, so3_log

LEAD_S = 2.0


@dataclass(frozen=True)
class AuditReport:
    """Counts over a dataset (see the module docstring)."""

    connect_actions: int
    onset_at_end: int
    settled_at_end: int
    never_within: int
    max_jump_m: float
    max_jump_where: str

    def as_dict(self) -> dict[str, float | int | str]:
        n = max(self.connect_actions, 1)
        return {"connect_actions": self.connect_actions,
                "onset_within_one_frame_of_end": round(self.onset_at_end / n, 4),
                "settled_within_one_frame_of_end": round(self.settled_at_end / n, 4),
                "never_within_tolerance": round(self.never_within / n, 4),
                "max_jump_m": round(self.max_jump_m, 4), "max_jump_where": self.max_jump_where}


def audit_dataset(dataset: Dataset, tol_m: float = 0.03, tol_deg: float = 10.0) -> AuditReport:
    """Measure the boundary give-away and the largest jump of ``dataset`` (module docstring)."""
    parts = list(dataset.model.part_names)
    counts = np.zeros(4, dtype=int)  # connects, onset at end, settled at end, never within
    worst, where = 0.0, ""
    for video in dataset.videos:
        times, observations = dataset.part_observations(video)
        frame = 1.0 / dataset.frame_rate_hz
        states = state_sequence(video.labels, dataset.model)
        for k, labelled in enumerate(actions_from_labels(video.labels, dataset.model)):
            if labelled.action.kind != "connect":
                continue
            a, b = min(labelled.action.edges)
            nominal = states[k + 1].relative_pose(a, b)
            window = np.flatnonzero((times >= labelled.start - LEAD_S) & (times <= labelled.end + frame + 1e-9))
            ia, ib = parts.index(a), parts.index(b)
            both = observations.observed[window, ia] & observations.observed[window, ib]
            error = inverse(nominal) @ inverse(observations.poses[window, ia]) @ observations.poses[window, ib]
            within = both & (np.linalg.norm(error[:, :3, 3], axis=1) <= tol_m) \
                & (np.degrees(np.linalg.norm(so3_log(error[:, :3, :3]), axis=1)) <= tol_deg)
            counts[0] += 1
            if not within.any():
                counts[3] += 1
                continue
            onset = times[window[np.argmax(within)]]
            outside = np.flatnonzero(both & ~within)
            settled_index = np.flatnonzero(within[outside[-1] + 1:]) + outside[-1] + 1 if len(outside) else np.flatnonzero(within)
            settled = times[window[settled_index[0]]] if len(settled_index) else np.inf
            counts[1] += abs(onset - labelled.end) <= frame + 1e-9
            counts[2] += abs(settled - labelled.end) <= frame + 1e-9
        position, seen = observations.poses[:, :, :3, 3], observations.observed
        step = np.linalg.norm(np.diff(position, axis=0), axis=-1) * (seen[1:] & seen[:-1])
        if step.size and step.max() > worst:
            f, k = np.unravel_index(np.argmax(step), step.shape)
            worst, where = float(step.max()), f"{video.name} {parts[k]} at {times[f + 1]:.1f} s"
    return AuditReport(*map(int, counts), worst, where)
