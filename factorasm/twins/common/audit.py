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
  that both observe it, and the largest speed between any two successive observations of a
  part (a jump while it was hidden). Real parts move at hand speeds (about 1 m/s at most,
  0.5 m a frame at 2 fps); more is a teleport, or an outlier the fusion kept (fused poses also
  carry the head's sway and the marker noise, so the speed over one frame exceeds the hands').
- Rates are reported over all connect actions and over those that ever come within
  tolerance (a twin that hides more would otherwise pass more easily), with the quartiles of
  ``label end - onset``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from factorasm.assembly.labels import actions_from_labels, state_sequence
from factorasm.data.format.dataset import Dataset
from factorasm.errors import FactorasmError
from factorasm.geometry.lie import so3_log
from factorasm.geometry.se3 import invert

LEAD_S = 2.0


@dataclass(frozen=True)
class AuditReport:
    """Counts over a dataset (see the module docstring). ``lags`` are ``label end - onset`` (s)
    of every connect action that reaches tolerance; a regular lag would let a model shift its
    boundaries by a constant, so the report gives their spread too."""

    connect_actions: int
    onset_at_end: int
    settled_at_end: int
    never_within: int
    lags: tuple[float, ...]
    max_jump_m: float
    max_jump_where: str
    max_gap_speed_m_per_s: float

    def as_dict(self) -> dict[str, float | int | str]:
        n, reached = max(self.connect_actions, 1), max(self.connect_actions - self.never_within, 1)
        lags = np.array(self.lags) if self.lags else np.zeros(1)
        return {"connect_actions": self.connect_actions,
                "onset_within_one_frame_of_end": round(self.onset_at_end / n, 4),
                "settled_within_one_frame_of_end": round(self.settled_at_end / n, 4),
                "never_within_tolerance": round(self.never_within / n, 4),
                "onset_within_one_frame_of_end_among_reached": round(self.onset_at_end / reached, 4),
                "settled_within_one_frame_of_end_among_reached": round(self.settled_at_end / reached, 4),
                "lag_end_minus_onset_s_quartiles": [round(float(q), 2) for q in np.percentile(lags, [25, 50, 75])],
                "max_jump_m": round(self.max_jump_m, 4), "max_jump_where": self.max_jump_where,
                "max_speed_across_gaps_m_per_s": round(self.max_gap_speed_m_per_s, 4)}


def audit_dataset(dataset: Dataset, tol_m: float = 0.03, tol_deg: float = 10.0) -> AuditReport:
    """Measure the boundary give-away and the largest jump of ``dataset`` (module docstring)."""
    if not (np.isfinite(tol_m) and tol_m > 0 and np.isfinite(tol_deg) and tol_deg > 0):
        raise FactorasmError(f"audit tolerances --tol-m and --tol-deg must be finite and > 0, "
                             f"got {tol_m} and {tol_deg}")
    parts = list(dataset.model.part_names)
    counts = np.zeros(4, dtype=int)  # connects, onset at end, settled at end, never within
    lags: list[float] = []
    worst, where, fastest = 0.0, "", 0.0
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
            error = invert(nominal) @ invert(observations.poses[window, ia]) @ observations.poses[window, ib]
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
            lags.append(float(labelled.end - onset))
        for k in range(len(parts)):
            seen = np.flatnonzero(observations.observed[:, k])
            if len(seen) < 2:
                continue
            position = observations.poses[seen, k, :3, 3]
            step = np.linalg.norm(np.diff(position, axis=0), axis=-1)
            consecutive = np.diff(seen) == 1
            if consecutive.any() and step[consecutive].max() > worst:
                f = int(np.flatnonzero(consecutive)[np.argmax(step[consecutive])])
                worst, where = float(step[f]), f"{video.name} {parts[k]} at {times[seen[f + 1]]:.1f} s"
            fastest = max(fastest, float((step / np.diff(times[seen])).max()))
    return AuditReport(*map(int, counts), tuple(lags), worst, where, fastest)
