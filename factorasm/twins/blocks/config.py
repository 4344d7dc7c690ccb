"""The knobs of the DUPLO blocks twin, each with its default and the reason for it."""

from __future__ import annotations

from dataclasses import dataclass

from factorasm.twins.common.knobs import Knobs


@dataclass(frozen=True)
class BlocksTwinConfig(Knobs):
    """Knobs of the blocks twin (validated as :class:`~factorasm.twins.common.knobs.Knobs` says,
    and ``keyframed_videos`` at most ``videos``; :meth:`with_knobs` sets some from text). Where a
    default comes from:

    - ``videos`` 145, ``keyframed_videos`` 61: the paper's study (Sec. V-B).
    - Builders (:mod:`~factorasm.twins.blocks.builder`): ``error_rate`` 0.47,
      ``wrong_slot_share`` 0.8, ``late_notice`` 0.5, ``disassembly_rate`` 0.15,
      ``subassembly_rate`` 0.35, ``level_bias`` 0.45, ``under_weight`` 0.55 (calibrated, on
      seeds 100-102 and from the build plans alone, towards the paper's 311 unique assemblies
      over 145 videos: 312, 323 and 318 there;
      :mod:`~factorasm.twins.blocks.statistics`). The real
      Assembly101 logs in ``../shared`` mark 18% of actions as mistakes and 18% as detaches.
    - Timing: ``attach_median_s`` 1.5 is the time a builder spends finding and aligning a brick
      beyond the hand's travel (the whole connect, travel included, comes out at a median of
      about 5 s); ``action_log_sd`` 0.95 and ``detach_ratio`` 0.16 are the Assembly101 logs'
      (attach: median 13.5 s, log-sd 0.95; detach: median 2.2 s), whose toys are screwed
      together, so only their spread and the detach/attach ratio carry over to bricks that
      snap. ``gap_median_s`` 1.0, ``pause_rate`` 0.1, ``pause_median_s`` 5: between actions
      builders look at the reference model. ``hover_median_s`` 0.8: before fetching a brick
      the hand hovers over the model while the builder works out where it goes (a log-normal
      time; 0: no hovering).
    - What happens at a snap, and what an annotator marks (:mod:`~factorasm.twins.blocks.scene`):
      the hand lingers on the pressed brick ``linger_median_s`` 0.45 (log-sd ``linger_log_sd``
      0.8) before it opens, and with ``repress_rate`` 0.2 presses a second time (a brick
      re-seated: a jolt, no state change). The annotator marks a connect's end when they see
      the hand leave the brick: each video's annotator waits a habit drawn from
      U(0, ``annotator_habit_s`` 0.3) after the hand opens, and every boundary (start and
      end) is off by U(-``annotator_jitter_s``, +``annotator_jitter_s``), 0.1 s: three frames
      at 30 Hz. No measured spread of snap-to-label-end lags was found; these give a lag
      interquartile range of about 0.6 s (``factorasm audit``'s twin audit).
    - Geometry (:mod:`~factorasm.twins.blocks.bricks`): bricks are LDraw's (40 LDU = 16.0 mm stud
      pitch, 48 LDU = 19.2 mm body height), not the model file's 15.9 mm; every joined brick
      sits off its nominal seat by clutch play: ``clutch_play_mm`` 0.1 (sd per horizontal
      axis), ``seat_gap_mm`` 0.1 (mean of an exponential height above a full press),
      ``clutch_yaw_deg`` 0.25 and ``clutch_tilt_deg`` 0.1 (sd). No published measurement of
      DUPLO clutch play was found: these are assumed, a stud 9.6 mm across (LDraw) held by a
      tube's ribs; moulding tolerances (about 0.01 mm) are below them and folded in.
    - ``hand_speed_m_per_s`` 0.8: reaching and carrying speeds of everyday manipulation peak
      near 1 m/s.
    - ``reposition_rate`` 0.2, ``lift_rate`` 0.15: the growing model is slid and turned on the
      table, or picked up, turned in hand and put down; ``steady_rate`` 0.85: the other hand
      holds the model while a brick is fetched (palm over it) and pressed on (moved aside),
      or pulled off. ``hover_median_s`` and ``steady_rate`` were calibrated on seeds 100-102
      (24 videos) towards the paper's "usually completely occluded" during actions, the smallest
      pair of a grid with the model fully hidden in more than half of the action frames: 53.5%
      there (49.7% at 0.8 and 0.7;
      ``benchmarks/calibrate_blocks_occlusion.py``, its grid in
      ``benchmarks/results/calibration_blocks_occlusion/``).
    - ``tremor_deg`` 0.15: physiological tremor of a hand holding a light object (8-12 Hz,
      a few tenths of a degree).
    - IMU (:mod:`~factorasm.twins.blocks.imu`): ``imu_rate_hz`` 50 (the paper);
      ranges ``accel_range_g`` 8 and ``gyro_range_dps`` 500 and 16-bit samples; noise densities
      ``accel_noise_ug`` 180 ug/sqrt(Hz) and ``gyro_noise_mdps`` 7 mdps/sqrt(Hz), turn-on biases
      ``accel_bias_m_s2`` 0.08 and ``gyro_bias_dps`` 0.5, bias random walks
      ``accel_walk`` 0.002 m/s^2/sqrt(s) and ``gyro_walk_dps`` 0.01 dps/sqrt(s): the datasheet
      figures of consumer MEMS IMUs (e.g. Bosch BMI160). Radio: ``imu_drop_rate`` 0.02 of
      packets lost in bursts (``imu_drop_burst`` 0.6 chance that a loss follows a loss),
      ``latency_ms`` 25 median with ``jitter_ms`` 6, per-device ``clock_offset_ms`` 40
      spread of the receive delay, ``clock_drift_ppm`` 50.
    - RGB-D (:mod:`~factorasm.twins.blocks.rgbd`): ``rgbd_rate_hz`` 30 (the camera);
      ``stored_rate_hz`` 0.33 frames kept per second of video (one every 3 s, plus every
      keyframe) to keep the default twin under 2 GB; ``search_rate_hz`` 2: frames per second
      rendered (instances only) to pick each segment's least-occluded keyframe (keyframed videos)
      and to measure occlusion during actions (all videos);
      ``camera_latency_ms`` 40.
    """

    videos: int = 145
    keyframed_videos: int = 61
    error_rate: float = 0.47
    wrong_slot_share: float = 0.8
    disassembly_rate: float = 0.15
    subassembly_rate: float = 0.35
    late_notice: float = 0.5
    level_bias: float = 0.45
    under_weight: float = 0.55
    attach_median_s: float = 1.5
    action_log_sd: float = 0.95
    detach_ratio: float = 0.16
    gap_median_s: float = 1.0
    pause_rate: float = 0.1
    pause_median_s: float = 5.0
    hover_median_s: float = 0.8
    linger_median_s: float = 0.45
    linger_log_sd: float = 0.8
    repress_rate: float = 0.2
    annotator_habit_s: float = 0.3
    annotator_jitter_s: float = 0.1
    clutch_play_mm: float = 0.1
    seat_gap_mm: float = 0.1
    clutch_yaw_deg: float = 0.25
    clutch_tilt_deg: float = 0.1
    hand_speed_m_per_s: float = 0.8
    reposition_rate: float = 0.2
    lift_rate: float = 0.15
    steady_rate: float = 0.85
    tremor_deg: float = 0.15
    imu_rate_hz: float = 50.0
    accel_range_g: float = 8.0
    gyro_range_dps: float = 500.0
    accel_noise_ug: float = 180.0
    gyro_noise_mdps: float = 7.0
    accel_bias_m_s2: float = 0.08
    gyro_bias_dps: float = 0.5
    accel_walk: float = 0.002
    gyro_walk_dps: float = 0.01
    imu_drop_rate: float = 0.02
    imu_drop_burst: float = 0.6
    latency_ms: float = 25.0
    jitter_ms: float = 6.0
    clock_offset_ms: float = 40.0
    clock_drift_ppm: float = 50.0
    rgbd_rate_hz: float = 30.0
    stored_rate_hz: float = 0.33
    search_rate_hz: float = 2.0
    camera_latency_ms: float = 40.0

    PROBABILITIES = ("error_rate", "wrong_slot_share", "disassembly_rate", "subassembly_rate", "reposition_rate",
                     "lift_rate", "steady_rate", "pause_rate", "imu_drop_rate", "imu_drop_burst", "under_weight",
                     "late_notice")
    POSITIVE = ("attach_median_s", "detach_ratio", "gap_median_s", "pause_median_s", "hand_speed_m_per_s", "linger_median_s",
                "imu_rate_hz", "rgbd_rate_hz", "stored_rate_hz", "search_rate_hz", "accel_range_g", "gyro_range_dps")
    CLOSED = ("under_weight",)
    WHOLE = ("videos",)

    def __post_init__(self) -> None:
        super().__post_init__()
        if int(self.keyframed_videos) != self.keyframed_videos or not 0 <= self.keyframed_videos <= self.videos:
            raise ValueError(f"twin knob keyframed_videos must be a whole number in [0, videos={self.videos}], "
                             f"got {self.keyframed_videos}")

    @classmethod
    def small(cls, videos: int = 4) -> BlocksTwinConfig:
        """A few-video twin for tests: ``videos`` videos, half of them keyframed."""
        return cls(videos=videos, keyframed_videos=max(1, videos // 2))
