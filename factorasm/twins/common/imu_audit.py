"""What a dataset's IMUs give away about its labels: where the clicks fall against the boundaries.

Reads only what a recording has (the ``imu_PART.csv`` tables and the labels), so it applies to
any dataset in the format with IMUs, the blocks twin's and real ones. Snapping bricks together
or pulling them apart jolts their accelerometers; a twin whose jolts sit on the labelled
boundaries would let a model read the boundaries off the IMUs. Per labelled action
``[start, end]``, the **click** is the sample of the largest jolt of any block within the
action, the jolt of a block at a sample being ``| |a| - median |a| |`` (its specific force's
deviation from its resting magnitude, gravity). Reported: the share of actions whose click
lies within ``tol_s`` of the start or of the end (a give-away), the quartiles of ``end -
click`` and ``click - start`` (a regular lag would let a model shift its boundaries by a
constant), and the share of actions whose click stands out (its jolt above ``jolt_m_s2``).
"""

from __future__ import annotations

import numpy as np

from factorasm.data.format.dataset import Dataset, Video
from factorasm.errors import FactorasmError


def action_clicks(video: Video) -> list[tuple[float, float, float, float]]:
    """``(start, end, click time, jolt)`` of every distinct labelled interval of ``video`` that
    holds an IMU sample (module docstring), in time order."""
    jolts = [(t.timestamp, np.abs(np.linalg.norm(t.accel, axis=1) - np.median(np.linalg.norm(t.accel, axis=1))))
             for t in video.imus.values() if len(t.timestamp)]
    clicks = []
    for start, end in sorted({(r.start, r.end) for r in video.labels}):
        best, when = -1.0, np.nan
        for times, jolt in jolts:
            inside = np.flatnonzero((times >= start) & (times <= end))
            if inside.size and jolt[inside].max() > best:
                best, when = float(jolt[inside].max()), float(times[inside[np.argmax(jolt[inside])]])
        if not np.isnan(when):
            clicks.append((start, end, when, best))
    return clicks


def audit_imu_boundaries(dataset: Dataset, tol_s: float = 0.1, jolt_m_s2: float = 2.0) -> dict[str, object]:
    """The figures of the module docstring as a JSON-ready dict."""
    if not (np.isfinite(tol_s) and tol_s > 0 and np.isfinite(jolt_m_s2) and jolt_m_s2 > 0):
        raise FactorasmError(f"IMU audit tolerances must be finite and > 0, got {tol_s} and {jolt_m_s2}")
    clicks = [c for video in dataset.videos if video.imus and video.labels for c in action_clicks(video)]
    if not clicks:
        raise FactorasmError(f"{dataset.root}: no labelled video with IMU tables to audit")
    start, end, when, best = (np.array(column) for column in zip(*clicks))
    to_end, from_start = end - when, when - start
    near = (to_end <= tol_s) | (from_start <= tol_s)
    return {"actions": len(to_end), "click_within_tol_of_a_boundary": round(float(near.mean()), 4),
            "end_minus_click_s_quartiles": [round(float(q), 2) for q in np.percentile(to_end, [25, 50, 75])],
            "click_minus_start_s_quartiles": [round(float(q), 2) for q in np.percentile(from_start, [25, 50, 75])],
            "clicks_above_jolt_threshold": round(float((best > jolt_m_s2).mean()), 4), "tol_s": tol_s,
            "jolt_m_s2": jolt_m_s2}
