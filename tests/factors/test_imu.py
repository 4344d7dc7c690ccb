"""The IMU factor's pieces (factorasm.factors.imu): streams on one clock (exact on known signals,
masks where packets were lost, typed errors naming the block), the connections a state implies,
the training-free detector and the connection metrics."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.data.format.streams import ImuTable
from factorasm.factors.imu import ImuSignalError, common_clock, pair_inputs, sample_times

RATE = 50.0
PERIOD = 1.0 / RATE


def _received(true_times: np.ndarray, delay: float, jitter: np.ndarray, lost_packets: set[int],
              per_packet: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Receive stamps of the samples that arrive and their indices: packets of ``per_packet``
    samples stamped on arrival (the last sample's time, ``delay`` and the packet's ``jitter``),
    never earlier than the packet before, some packets lost."""
    packets = np.arange(len(true_times)) // per_packet
    last = np.minimum((np.arange(packets[-1] + 1) + 1) * per_packet - 1, len(true_times) - 1)
    arrival = np.maximum.accumulate(true_times[last] + delay + jitter[: len(last)])
    kept = np.flatnonzero(~np.isin(packets, list(lost_packets)))
    return arrival[packets[kept]], kept


def _table(times: np.ndarray, stamps: np.ndarray, kept: np.ndarray, slope: float) -> ImuTable:
    """A table whose gyro is linear in the true time (so interpolation is exact) and whose
    accelerometer reads gravity plus the same ramp."""
    ramp = 0.3 + slope * times[kept]
    gyro = np.stack([ramp, -2 * ramp, np.full(len(kept), 0.1)], axis=1)
    return ImuTable(stamps, np.stack([ramp, ramp, 9.81 + 0 * ramp], axis=1), gyro)


def test_sample_times_are_exact_without_jitter_and_losses_only_leave_gaps() -> None:
    times = 0.013 + np.arange(400) * PERIOD
    stamps, kept = _received(times, 0.025, np.zeros(400), lost_packets={10, 11, 12, 57, 120})
    np.testing.assert_allclose(sample_times(stamps, RATE), times[kept] + 0.025, atol=1e-12)


def test_receive_jitter_is_removed_where_a_neighbour_arrived_on_time() -> None:
    """Packets late by up to 30 ms (a period and a half), every second one on time: the lower
    envelope never puts a sample before its true time, never leaves it later than its packet's
    jitter, and recovers almost every time exactly (a late packet cut off by a loss on one side
    and a jitter step on the other keeps its own delay)."""
    rng = np.random.default_rng(4)
    times = 0.004 + np.arange(600) * PERIOD
    jitter = np.where(np.arange(300) % 2 == 0, 0.0, rng.uniform(0.0, 0.03, 300))
    stamps, kept = _received(times, 0.031, jitter, lost_packets={40, 41, 200})
    error = sample_times(stamps, RATE) - times[kept] - 0.031
    assert error.min() > -1e-12 and (error <= jitter[kept // 2] + 1e-12).all()
    assert (np.abs(error) < 1e-12).mean() > 0.98
    naive = stamps - np.where(np.r_[stamps[1:] == stamps[:-1], False], PERIOD, 0.0)
    assert (np.abs(naive - times[kept] - 0.031) > 1e-3).mean() > 0.4  # the control: the stamps themselves are off


def test_the_common_clock_is_exact_on_linear_signals_and_masks_lost_bursts() -> None:
    times = 0.002 + np.arange(500) * PERIOD
    tables = {}
    for part, (delay, lost, slope) in {"red_2x2": (0.02, {30, 31, 32}, 0.5), "blue_2x4": (0.02, {100}, -0.25)}.items():
        stamps, kept = _received(times, delay, np.zeros(500), lost)
        tables[part] = _table(times, stamps, kept, slope)
    signals = common_clock(tables, RATE)
    assert signals.parts == ("blue_2x4", "red_2x2") and signals.gyro.shape == (2, len(signals.times), 3)
    np.testing.assert_allclose(np.diff(signals.times), PERIOD, atol=1e-12)
    true = signals.times - 0.02  # both devices' delay: the clock is the receive-time base
    red = signals.index("red_2x2")
    np.testing.assert_allclose(signals.gyro[red, :, 0], 0.3 + 0.5 * true, atol=1e-12)
    np.testing.assert_allclose(signals.accel[red, :, 2], 9.81, atol=1e-12)
    lost = (true > times[59] + 1e-9) & (true < times[66] - 1e-9)  # red's samples 60-65 lost, 59 and 66 kept
    assert (~signals.valid[red][lost]).all() and signals.valid[red][~lost].all()
    speeds, mask = pair_inputs(signals, "red_2x2", "blue_2x4")
    assert speeds.shape == (2, len(signals.times)) and (mask == signals.valid[0] & signals.valid[1]).all()
    np.testing.assert_allclose(speeds[0], np.linalg.norm(signals.gyro[red], axis=1))


@pytest.mark.parametrize("problem, match", [
    ("nan_stamp", r"block 'red_2x2': IMU stamp of sample 3 is nan"),
    ("backwards", r"block 'red_2x2': IMU stamps go back in time at sample 5"),
    ("nan_gyro", r"block 'red_2x2': IMU gyro of sample 2, axis y is nan"),
    ("missing", r"no IMU table for block 'green_2x2'; tables: blue_2x4, red_2x2"),
    ("apart", r"do not overlap in time"),
])
def test_bad_tables_raise_typed_errors_naming_the_block(problem: str, match: str) -> None:
    stamps = np.round(np.arange(20) * PERIOD, 6)
    good = ImuTable(stamps, np.tile([0.0, 0.0, 9.81], (20, 1)), np.zeros((20, 3)))
    bad = ImuTable(stamps.copy(), good.accel.copy(), good.gyro.copy())
    parts = None
    if problem == "nan_stamp":
        bad.timestamp[3] = np.nan
    elif problem == "backwards":
        bad.timestamp[5] = bad.timestamp[3]
    elif problem == "nan_gyro":
        bad.gyro[2, 1] = np.nan
    elif problem == "missing":
        parts = ["red_2x2", "green_2x2"]
    elif problem == "apart":
        bad = ImuTable(stamps + 10.0, good.accel, good.gyro)
    with pytest.raises(ImuSignalError, match=match):
        common_clock({"red_2x2": bad, "blue_2x4": good}, RATE, parts)
    with pytest.raises(ImuSignalError, match="rate must be a finite number > 0"):
        sample_times(stamps, 0.0, "red_2x2")


def _signals(gyro_by_part: dict[str, np.ndarray], valid: dict[str, np.ndarray] | None = None):
    from factorasm.factors.imu import ImuSignals

    parts = tuple(sorted(gyro_by_part))
    g = len(next(iter(gyro_by_part.values())))
    gyro = np.stack([gyro_by_part[p] for p in parts])
    mask = np.stack([valid[p] if valid and p in valid else np.ones(g, dtype=bool) for p in parts])
    return ImuSignals(parts, np.arange(g) * PERIOD, gyro, np.zeros_like(gyro), mask)


def test_the_speed_agreement_detector_joins_blocks_that_turn_together_and_holds_through_rest() -> None:
    """Blocks a and b turn together (one body) from 2 s, c turns alone from 6 s: the pair a-b reads
    connected from its first turn and through the rest after it; a-c and b-c apart; before any turn
    nothing is seen and every pair reads apart."""
    from factorasm.factors.imu.connections import block_pairs, speed_agreement

    t = np.arange(500) * PERIOD  # 10 s
    turn = lambda start: np.where((t > start) & (t < start + 1.0), 2.0 * np.sin(np.pi * (t - start)), 0.0)
    rng = np.random.default_rng(0)
    noise = lambda: rng.normal(size=(len(t), 3)) * 0.01
    together = np.stack([turn(2.0), 0 * t, 0 * t], axis=1)
    signals = _signals({"a": together + noise(), "b": together @ np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1]]) + noise(),
                        "c": np.stack([0 * t, 0 * t, turn(6.0)], axis=1) + noise()})
    pairs = block_pairs(signals.parts)
    assert pairs == [("a", "b"), ("a", "c"), ("b", "c")]
    decided = speed_agreement(signals, pairs)
    assert not decided[:, t < 1.5].any()
    assert decided[0, (t > 2.5) & (t < 10)].all()  # a-b: through the turn and the rest after it
    assert not decided[1:, t > 6.5].any()  # c alone: apart from both
    half = dict(zip(signals.parts, [np.ones(len(t), dtype=bool)] * 3))
    half["b"] = t > 5.0  # b's samples of its turn lost: a-b is never seen turning together
    assert not speed_agreement(_signals({p: signals.gyro[k] for k, p in enumerate(signals.parts)}, half), pairs)[0].any()


def test_connection_truth_and_metrics() -> None:
    from factorasm.assembly import AssemblyState, load_model
    from factorasm.assembly.labels import parse_paper_label, rows_for_action, state_sequence
    from factorasm.factors.imu.connections import block_pairs, connection_metrics, connection_truth, labelled_states

    model = load_model("duplo_blocks")
    row = parse_paper_label("connect(red_2x2, blue_2x4, stud_1-anti_stud_1)")
    joined = state_sequence([row], model)[1]
    labels = rows_for_action(joined - AssemblyState.empty(model), 1.0, 2.0)
    times = np.array([0.5, 1.5, 2.0, 3.0])
    pairs = block_pairs(["blue_2x4", "green_2x2", "red_2x2"])
    truth = connection_truth(labelled_states(labels, model, times), pairs)
    # pairs: blue-green, blue-red, green-red; blue and red joined from the label's end
    np.testing.assert_array_equal(truth, [[0, 0, 0, 0], [0, 0, 1, 1], [0, 0, 0, 0]])
    predicted = np.array([[0, 0, 1, 0], [0, 1, 1, 0], [0, 0, 0, 0]], dtype=bool)
    metrics = connection_metrics(predicted, truth)  # tp 1, fp 2, fn 1, tn 8
    assert metrics == pytest.approx({"accuracy": 75.0, "precision": 100 / 3, "recall": 50.0, "f1": 40.0})
    valid = np.ones_like(truth)
    valid[1, 3] = False
    assert connection_metrics(predicted, truth, valid)["recall"] == 100.0
    assert np.isnan(connection_metrics(predicted[[0, 2]], truth[[0, 2]])["recall"])
    with pytest.raises(ImuSignalError, match="differ in shape"):
        connection_metrics(predicted[:2], truth)
