"""Every block's IMU on one clock: what the connection classifier and its baseline read.

A recording stamps each IMU sample when its radio packet arrives (receive time), so a block's
table has stamps that repeat in runs (the samples of one packet: two on the paper's hardware),
that arrive late by a jitter of a few milliseconds, and that jump where packets were lost in
bursts. Per block (:func:`sample_times`):

1. **Within a packet.** The ``m`` samples of a run of equal stamps were taken one sampling
   period ``p = 1 / rate_hz`` apart, the stamp being the last's: sample ``k`` (0-based) gets
   ``stamp - (m - 1 - k) p``.
2. **De-jittering.** Arrival only ever delays, so each time is replaced by the lower envelope
   of its neighbours' times carried forward or back by whole periods,
   ``t_k <- min_{|j - k| <= W} (t_j + (k - j) p)`` over the samples ``j`` of the same
   *stretch*: consecutive samples whose times step by less than ``1.5 p``, so that no lost
   packet lies between (a loss steps by at least ``(m + 1) p``). Where one of the ``2 W + 1``
   samples about ``k`` arrived with no more delay than the device's least, ``t_k`` is exact up
   to that least delay, which stays: receive stamps cannot tell a device's constant radio
   delay from its clock.

Then on one clock (:func:`common_clock`): the grid ``t_g = t_0 + g p`` over the span every
block covers, each block's accelerometer and gyroscope interpolated linearly from its samples,
and a validity mask that is ``False`` wherever a grid time falls strictly between two
consecutive samples of that block more than ``max_gap_s`` apart (a lost burst).

Per pair of blocks (:func:`pair_inputs`), the inputs the paper's classifier fed (Sec. V-B,
"Inertial features"): the angular-speed magnitudes ``|w_i|, |w_j|``, rotation-invariant, with
the pair's mask ``valid_i & valid_j``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from factorasm.data.format.streams import ImuTable
from factorasm.errors import FactorasmError

Array = NDArray[np.float64]
ENVELOPE_SAMPLES = 8
"""``W``: how many samples either side the de-jittering envelope looks."""


class ImuSignalError(FactorasmError, ValueError):
    """An IMU table that cannot be put on a clock; the message names the block and the problem."""


@dataclass(frozen=True)
class ImuSignals:
    """Blocks on one clock: ``parts`` (N,), grid ``times`` (G,) s (receive-time base),
    ``gyro`` and ``accel`` (N, G, 3) in each block's body frame, ``valid`` (N, G)."""

    parts: tuple[str, ...]
    times: Array
    gyro: Array
    accel: Array
    valid: NDArray[np.bool_]

    def index(self, part: str) -> int:
        if part not in self.parts:
            raise ImuSignalError(f"no IMU signal for block '{part}'; blocks: {', '.join(self.parts)}")
        return self.parts.index(part)


def sample_times(stamps: Array, rate_hz: float, part: str = "?", window: int = ENVELOPE_SAMPLES) -> Array:
    """(K,) the sampling time of each of a block's received samples from their receive
    ``stamps`` (K,) (module docstring, steps 1 and 2)."""
    stamps = np.asarray(stamps, dtype=np.float64)
    _check_stamps(stamps, part)
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ImuSignalError(f"block '{part}': the IMU rate must be a finite number > 0, got {rate_hz}")
    period = 1.0 / rate_hz
    if not len(stamps):
        return stamps.copy()
    starts = np.flatnonzero(np.r_[True, stamps[1:] != stamps[:-1]])  # first sample of each packet
    sizes = np.diff(np.r_[starts, len(stamps)])
    position = np.arange(len(stamps)) - np.repeat(starts, sizes)  # k within its packet
    times = stamps - (np.repeat(sizes, sizes) - 1 - position) * period
    stretch = np.cumsum(np.r_[0, np.diff(times) >= 1.5 * period])
    envelope = times.copy()
    for shift in range(1, window + 1):  # t_j + (k - j) p for j = k - shift and j = k + shift
        same = stretch[shift:] == stretch[:-shift]
        envelope[shift:] = np.where(same, np.minimum(envelope[shift:], times[:-shift] + shift * period), envelope[shift:])
        envelope[:-shift] = np.where(same, np.minimum(envelope[:-shift], times[shift:] - shift * period), envelope[:-shift])
    return envelope


def common_clock(tables: Mapping[str, ImuTable], rate_hz: float, parts: Sequence[str] | None = None,
                 max_gap_s: float | None = None) -> ImuSignals:
    """The blocks ``parts`` (default every table's, sorted) on one clock at ``rate_hz`` (module
    docstring); ``max_gap_s`` defaults to 1.5 sampling periods. A block without a table, or
    with a malformed one, raises :class:`ImuSignalError` naming it."""
    parts = tuple(sorted(tables) if parts is None else parts)
    missing = [p for p in parts if p not in tables]
    if missing:
        raise ImuSignalError(f"no IMU table for block '{missing[0]}'; tables: {', '.join(sorted(tables)) or 'none'}")
    if not parts:
        raise ImuSignalError("no blocks to put on a clock")
    times = {p: sample_times(tables[p].timestamp, rate_hz, p) for p in parts}
    period = 1.0 / rate_hz
    max_gap_s = 1.5 * period if max_gap_s is None else max_gap_s
    if not (np.isfinite(max_gap_s) and max_gap_s >= period):
        raise ImuSignalError(f"max_gap_s must be finite and at least one sampling period ({period} s), got {max_gap_s}")
    for part in parts:
        _check_values(tables[part], part)
    if any(len(t) < 2 for t in times.values()):
        short = next(p for p in parts if len(times[p]) < 2)
        raise ImuSignalError(f"block '{short}': fewer than two IMU samples")
    start, end = max(t[0] for t in times.values()), min(t[-1] for t in times.values())
    if end <= start:
        raise ImuSignalError(f"the blocks' IMU recordings do not overlap in time ({', '.join(parts)})")
    grid = start + np.arange(int(np.floor((end - start) / period + 1e-9)) + 1) * period
    gyro, accel, valid = [], [], []
    for part in parts:
        t, table = times[part], tables[part]
        gyro.append(np.stack([np.interp(grid, t, table.gyro[:, a]) for a in range(3)], axis=1))
        accel.append(np.stack([np.interp(grid, t, table.accel[:, a]) for a in range(3)], axis=1))
        after = np.clip(np.searchsorted(t, grid, side="left"), 1, len(t) - 1)  # t[after - 1] <= grid <= t[after]
        on_sample = np.minimum(grid - t[after - 1], t[after] - grid) <= 1e-9
        valid.append((t[after] - t[after - 1] <= max_gap_s + 1e-12) | on_sample)
    return ImuSignals(parts, grid, np.stack(gyro), np.stack(accel), np.stack(valid))


def pair_inputs(signals: ImuSignals, first: str, second: str) -> tuple[Array, NDArray[np.bool_]]:
    """(2, G) the pair's angular-speed magnitudes ``|w_first|, |w_second|`` (rad/s) and its
    (G,) mask (module docstring)."""
    i, j = signals.index(first), signals.index(second)
    if i == j:
        raise ImuSignalError(f"a pair needs two blocks, got '{first}' twice")
    speeds = np.linalg.norm(signals.gyro[[i, j]], axis=-1)
    return speeds, signals.valid[i] & signals.valid[j]


def _check_stamps(stamps: Array, part: str) -> None:
    if stamps.ndim != 1:
        raise ImuSignalError(f"block '{part}': IMU stamps must be one-dimensional, got shape {stamps.shape}")
    bad = np.flatnonzero(~np.isfinite(stamps))
    if bad.size:
        raise ImuSignalError(f"block '{part}': IMU stamp of sample {bad[0]} is {stamps[bad[0]]} (must be finite)")
    back = np.flatnonzero(np.diff(stamps) < 0)
    if back.size:
        k = int(back[0]) + 1
        raise ImuSignalError(f"block '{part}': IMU stamps go back in time at sample {k} "
                             f"({stamps[k - 1]!r} then {stamps[k]!r}); receive stamps never decrease")


def _check_values(table: ImuTable, part: str) -> None:
    for name in ("accel", "gyro"):
        values = np.asarray(getattr(table, name))
        if values.shape != (len(table.timestamp), 3):
            raise ImuSignalError(f"block '{part}': IMU {name} must be ({len(table.timestamp)}, 3), got {values.shape}")
        bad = np.argwhere(~np.isfinite(values))
        if bad.size:
            k, axis = bad[0]
            raise ImuSignalError(f"block '{part}': IMU {name} of sample {k}, axis {'xyz'[axis]} is {values[k, axis]} "
                                 "(must be finite)")
