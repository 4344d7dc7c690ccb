"""Warm, interleaved repeats: the timing protocol every benchmark here follows.

Each measured call runs once untimed (warm-up: imports, allocator, caches a real caller would
also have warm), then ``repeats`` times with the calls of all contenders interleaved (A B C A B
C ...), so that a burst of load on a shared machine slows every contender alike. The figure
reported is the best run (the least disturbed); the median is reported beside it.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple


class Timing(NamedTuple):
    """Wall seconds of the repeats of one call: ``best`` (the minimum), ``median`` and all ``runs``."""

    best: float
    median: float
    runs: tuple[float, ...]

    @classmethod
    def of(cls, runs: list[float]) -> Timing:
        return cls(min(runs), statistics.median(runs), tuple(runs))

    def rate(self, work: float) -> dict[str, float]:
        """``work`` units per second at the best and at the median run."""
        return {"best": work / self.best, "median": work / self.median}


def timed(call: Callable[[], Any]) -> tuple[float, Any]:
    """Wall seconds of one call, and what it returned."""
    start = time.perf_counter()
    value = call()
    return time.perf_counter() - start, value


def interleaved(calls: Mapping[str, Callable[[], Any]], repeats: int = 3,
                warm_up: Mapping[str, Callable[[], Any]] | None = None) -> tuple[dict[str, Timing], dict[str, Any]]:
    """Time every call of ``calls`` ``repeats`` times, interleaved, after one warm-up call each
    (``warm_up[name]`` where given, e.g. the same call on fewer frames; else the call itself).

    Returns the :class:`Timing` of each name and the value of each call's last run.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    for name, call in calls.items():
        (warm_up or {}).get(name, call)()
    runs: dict[str, list[float]] = {name: [] for name in calls}
    values: dict[str, Any] = {}
    for _ in range(repeats):
        for name, call in calls.items():
            seconds, values[name] = timed(call)
            runs[name].append(seconds)
    return {name: Timing.of(r) for name, r in runs.items()}, values


def rounded(value: float, digits: int = 4) -> float:
    """``value`` to ``digits`` significant digits (JSON figures stay readable)."""
    if value == 0 or not math.isfinite(value):
        return value
    return float(f"{value:.{digits}g}")
