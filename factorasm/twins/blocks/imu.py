"""The blocks twin's inertial sensors: one IMU in every block, stamped on receipt.

What each block's IMU measures, from the performance's true motion
(:class:`~factorasm.twins.blocks.scene.Performance`), written independently of any
factor (no factor's likelihood is this noise):

- **Kinematics.** Poses on a 400 Hz grid; angular velocity in the body frame
  ``w_n = log(R_n^T R_{n+1}) / dt`` at the midpoints, acceleration by central second
  differences, both interpolated to the sample times. The accelerometer reads specific force
  ``f = R^T (a - g)``, ``g = (0, 0, -9.81)`` m/s^2, so a resting block reads only noise and
  ``+9.81`` along its up axis; blocks on one rigid body share the angular velocity (each in its
  own frame).
- **Snaps.** Pressing bricks together (or pulling them apart) clicks: a push ``dv``
  (log-normal, median 0.12 m/s along the press, a tenth of it across) over a Gaussian pulse of
  4 ms and its stop ``-dv`` right after, averaged over each sample period as the sensor's
  anti-alias filter does; a short angular jolt (median 0.3 rad/s about a random axis) too. The
  moving side feels all of it, the bricks it snaps onto or off 60%, no other block.
- **Sensor.** A mounting rotation of the IMU in its brick (1 degree per axis; the signals are
  turned into the IMU's axes before everything below), scale errors
  (0.5%), turn-on biases and bias random walks, white noise of the datasheet densities (the
  config's knobs), saturation at the range, 16-bit quantisation.
- **Clock and radio.** Each device samples on its own clock (a start phase and a drift in ppm)
  and sends two samples per packet; the recording computer stamps each packet when it arrives:
  the sample time plus a per-device delay (the clock offset between devices), exponential
  jitter, in arrival order. Packets are lost in bursts (a two-state Gilbert-Elliott chain).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from factorasm.data.format.streams import ImuTable
from factorasm.twins.blocks.config import BlocksTwinConfig
from factorasm.twins.blocks.scene import Performance
from factorasm.geometry.lie import so3_exp, so3_log

Array = NDArray[np.float64]
GRID_HZ = 400.0
GRAVITY = np.array([0.0, 0.0, -9.81])
SAMPLES_PER_PACKET = 2
PULSE_S = 0.004
DECIMALS = 6
"""Values and stamps are written to a micro-unit: below every LSB and clock resolution."""


def imu_tables(performance: Performance, config: BlocksTwinConfig, rng: np.random.Generator) -> dict[str, ImuTable]:
    """Every block's receive-stamped IMU table (module docstring), by part name."""
    grid = np.arange(0.0, performance.duration + 2.0 / GRID_HZ, 1.0 / GRID_HZ)
    poses = performance.poses(grid)[:, : len(performance.model.part_names)]  # (G, N, 4, 4)
    rotations = poses[..., :3, :3]
    omega = so3_log(np.swapaxes(rotations[:-1], -1, -2) @ rotations[1:]) * GRID_HZ  # (G-1, N, 3) body frame
    acceleration = np.zeros(poses.shape[:2] + (3,))
    acceleration[1:-1] = (poses[2:, :, :3, 3] - 2 * poses[1:-1, :, :3, 3] + poses[:-2, :, :3, 3]) * GRID_HZ**2
    tables = {}
    for k, part in enumerate(performance.model.part_names):
        tables[part] = _device(performance, k, grid, rotations[:, k], omega[:, k], acceleration[:, k], config, rng)
    return tables


def _device(performance: Performance, k: int, grid: Array, rotations: Array, omega: Array, acceleration: Array,
            config: BlocksTwinConfig, rng: np.random.Generator) -> ImuTable:
    """One block's table: its true samples through its sensor, clock and radio."""
    rate = config.imu_rate_hz
    period = 1.0 / rate
    phase = rng.uniform(0.0, period)
    drift = 1.0 + config.clock_drift_ppm * 1e-6 * rng.normal()
    times = phase + np.arange(int((performance.duration - phase) / (period * drift))) * period * drift  # (S,) true
    world_accel = np.stack([np.interp(times, grid, acceleration[:, i]) for i in range(3)], axis=1)
    midpoints = grid[:-1] + 0.5 / GRID_HZ
    gyro = np.stack([np.interp(times, midpoints, omega[:, i]) for i in range(3)], axis=1)
    nearest = np.clip(np.round(times * GRID_HZ).astype(int), 0, len(grid) - 1)
    specific = np.einsum("sji,sj->si", rotations[nearest], world_accel - GRAVITY)
    jolt_accel, jolt_gyro = _snaps(performance, k, times, period, rotations[nearest], rng)
    mount = so3_exp(rng.normal(size=3) * np.radians(1.0))  # R_brick_imu: the IMU turned slightly in its brick
    accel = _sense((specific + jolt_accel) @ mount, config.accel_range_g * 9.81, config.accel_noise_ug * 1e-6 * 9.81,
                   config.accel_bias_m_s2, config.accel_walk, rate, rng)
    gyro = _sense((gyro + jolt_gyro) @ mount, np.radians(config.gyro_range_dps), np.radians(config.gyro_noise_mdps * 1e-3),
                  np.radians(config.gyro_bias_dps), np.radians(config.gyro_walk_dps), rate, rng)
    stamps, kept = _receive(times, config, rng)
    return ImuTable(np.round(stamps, DECIMALS), np.round(accel[kept], DECIMALS), np.round(gyro[kept], DECIMALS))


def _snaps(performance: Performance, k: int, times: Array, period: float, rotations: Array,
           rng: np.random.Generator) -> tuple[Array, Array]:
    """(S, 3) body-frame acceleration and angular-rate jolts of the snaps that involve block
    ``k``: the moving side feels all of a snap, the side it snaps onto (or off) 60%. A jolt is
    a push and its stop, ``dv`` over one 4 ms pulse and ``-dv`` over the next, so it changes no
    velocity (the motion itself already comes to rest)."""
    accel, gyro = np.zeros((len(times), 3)), np.zeros((len(times), 3))
    for when, moving, onto in performance.snaps:
        if k not in moving and k not in onto:
            continue
        share = 1.0 if k in moving else 0.6
        near = np.flatnonzero(np.abs(times - when) < 0.1)
        weight = _pulse(times[near], when, period) - _pulse(times[near], when + 2 * PULSE_S, period)
        dv = share * 0.12 * np.exp(0.4 * rng.normal()) * np.array([*(rng.normal(size=2) * 0.1), 1.0])
        accel[near] += weight[:, None] * np.einsum("sji,j->si", rotations[near], dv)
        axis = rng.normal(size=3)
        gyro[near] += weight[:, None] * period * share * 0.3 * np.exp(0.4 * rng.normal()) * axis / np.linalg.norm(axis)
    return accel, gyro


def _pulse(times: Array, centre: float, period: float) -> Array:
    """Per sample, the share per second of a Gaussian pulse at ``centre`` (sd 4 ms) that falls in
    its averaging window ``[t - period, t]``: ``(Phi((t - c) / w) - Phi((t - period - c) / w)) / period``."""
    return (ndtr((times - centre) / PULSE_S) - ndtr((times - period - centre) / PULSE_S)) / period


def _sense(true: Array, full_scale: float, density: float, bias_sd: float, walk: float, rate: float,
           rng: np.random.Generator) -> Array:
    """(S, 3) what a 16-bit MEMS axis triple reports for ``true`` (S, 3): scale error, bias,
    bias walk, white noise of ``density`` per sqrt(Hz) (sd ``density sqrt(rate / 2)``),
    saturation at +-``full_scale`` and quantisation to ``2 full_scale / 2^16``."""
    scale = 1.0 + 0.005 * rng.normal(size=3)
    bias = bias_sd * rng.normal(size=3) + np.cumsum(rng.normal(size=true.shape) * walk / np.sqrt(rate), axis=0)
    measured = true * scale + bias + rng.normal(size=true.shape) * density * np.sqrt(rate / 2.0)
    lsb = 2.0 * full_scale / 2**16
    return np.clip(np.round(measured / lsb), -(2**15), 2**15 - 1) * lsb


def _receive(times: Array, config: BlocksTwinConfig, rng: np.random.Generator) -> tuple[Array, NDArray[np.intp]]:
    """Receive stamps (K,) of the samples that arrive, and their indices into ``times``."""
    packets = np.arange(len(times)) // SAMPLES_PER_PACKET
    count = int(packets[-1]) + 1 if len(times) else 0
    lost = _bursty_losses(count, config.imu_drop_rate, config.imu_drop_burst, rng)
    delay = config.latency_ms * 1e-3 + abs(rng.normal()) * config.clock_offset_ms * 1e-3
    last_sample = np.minimum((np.arange(count) + 1) * SAMPLES_PER_PACKET - 1, len(times) - 1)
    arrival = np.maximum.accumulate(times[last_sample] + delay + rng.exponential(config.jitter_ms * 1e-3, count))
    kept = np.flatnonzero(~lost[packets])
    return arrival[packets[kept]], kept


def _bursty_losses(count: int, rate: float, burst: float, rng: np.random.Generator) -> NDArray[np.bool_]:
    """(count,) lost packets: a two-state chain with stationary loss ``rate`` and
    P(loss | loss) = ``burst`` (so P(loss | received) = rate (1 - burst) / (1 - rate))."""
    enter = rate * (1.0 - burst) / (1.0 - rate) if rate < 1 else 1.0
    uniform = rng.random(count)
    lost = np.zeros(count, dtype=bool)
    state = False
    for n in range(count):
        state = uniform[n] < (burst if state else enter)
        lost[n] = state
    return lost
