"""The IMU "same rigid body" factor (the paper's Sec. V-B, "Inertial features"): blocks that are
connected move as one body, so their angular velocities agree. :mod:`.signals` puts every
block's receive-stamped stream on one clock."""

from factorasm.factors.imu.signals import ImuSignalError, ImuSignals, common_clock, pair_inputs, sample_times

__all__ = ["ImuSignalError", "ImuSignals", "common_clock", "pair_inputs", "sample_times"]
