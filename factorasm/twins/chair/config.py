"""The knobs of the IKEA-chair twin, each with its default and the reason for it."""

from __future__ import annotations

from dataclasses import dataclass

from factorasm.twins.common.knobs import Knobs, config_dict

__all__ = ["TwinConfig", "config_dict"]  # config_dict: imported from here before twins/common/knobs.py held it


@dataclass(frozen=True)
class TwinConfig(Knobs):
    """Difficulty knobs of the IKEA-chair twin (validated as :class:`~factorasm.twins.common.knobs.Knobs`
    says; :meth:`with_knobs` sets some from text). Where a default comes from:

    - ``participants``, ``frame_rate_hz``: the paper's study (9 people x 2 conditions, marker
      poses at 2 fps).
    - ``action_median_s`` 11, ``gap_median_s`` 2: the real Assembly101 logs in ``../shared``
      (median action 334 frames at 30 fps); ``final_gap_median_s`` 4: the recording runs on
      a few seconds after the last action, by a log-normal amount.
    - ``youtuber_slowdown`` 1.6 and the pauses to show parts: the paper's second condition.
    - ``manual_order``, ``swap_rate``, ``error_rate``: builders follow the manual's steps;
      ``swap_rate`` 0.06 (calibrated) swaps two steps, as in the paper's
      example of the beams of the left side.
    - ``annotator_jitter_s`` 0.5: human boundary placement at 2 fps is good to about a frame.
    - ``hand_speed_m_per_s`` 0.6: reaching and carrying speeds of everyday manipulation peak
      at about 1 m/s; ``fasten_min_s`` 2.5: the shortest screwing with an Allen key;
      ``mate_fraction`` 0.8 (calibrated): how far into an action the parts mate, the rest being
      fastening (spread 0.1 between actions).
    - ``joint_slack_deg`` 2 / ``joint_slack_m`` 0.004: a loose screw joint before it is
      tightened; ``slack_residual`` 0.25 of it stays (wood and hole tolerances).
    - ``reposition_rate`` 0.25: between actions the builder turns the chair to reach a side.
    - ``marker_calibration_deg`` 1 / ``_m`` 0.002: hand-glued markers measured with a ruler,
      re-glued per session; ``camera_calibration_deg`` 0.3 / ``_m`` 0.003: a stereo rig's
      extrinsic calibration error, the same for the whole dataset.
    - ``head_sway_deg`` 1.5 / ``head_sway_m`` 0.03: a seated builder's head-mounted cameras.
    - ``marker_length_m`` 0.08, ``focal_px`` 600: 8 cm ALVAR tags, a 640x480 camera with a
      56 degree field of view.
    - ``marker_noise_px`` 0.3 (calibrated), ``noise_correlation`` 0.7, ``dropout`` 0.15
      (calibrated), ``hand_occlusion`` 0.25 (calibrated), ``occlusion_persistence`` 0.6: see
      :mod:`factorasm.twins.chair.sensors`. ``flip_rate`` 0.5: where perspective cannot
      tell a marker's two planar solutions apart, the detector's pick is a coin toss; the
      sensor scales it down by the perspective cue (about 4% of the chair twin's detections).
    - Calibrated knobs come from ``factorasm calibrate ikea-chair`` on seeds 100 and 101
      (:mod:`factorasm.experiments.calibration`; its results are in
      ``benchmarks/results/calibration_ikea_chair/``).
    """

    participants: int = 9
    frame_rate_hz: float = 2.0
    action_median_s: float = 11.0
    gap_median_s: float = 2.0
    final_gap_median_s: float = 4.0
    youtuber_slowdown: float = 1.6
    manual_order: float = 1.0
    swap_rate: float = 0.06
    error_rate: float = 0.0
    annotator_jitter_s: float = 0.5
    hand_speed_m_per_s: float = 0.6
    fasten_min_s: float = 2.5
    mate_fraction: float = 0.8
    joint_slack_deg: float = 2.0
    joint_slack_m: float = 0.004
    slack_residual: float = 0.25
    reposition_rate: float = 0.25
    marker_calibration_deg: float = 1.0
    marker_calibration_m: float = 0.002
    camera_calibration_deg: float = 0.3
    camera_calibration_m: float = 0.003
    head_sway_deg: float = 1.5
    head_sway_m: float = 0.03
    marker_length_m: float = 0.08
    focal_px: float = 600.0
    marker_noise_px: float = 0.3
    noise_correlation: float = 0.7
    flip_rate: float = 0.5
    dropout: float = 0.15
    hand_occlusion: float = 0.25
    occlusion_persistence: float = 0.6

    PROBABILITIES = ("mate_fraction", "manual_order", "swap_rate", "error_rate", "reposition_rate", "flip_rate",
                     "dropout", "hand_occlusion", "occlusion_persistence", "noise_correlation", "slack_residual")
    POSITIVE = ("frame_rate_hz", "action_median_s", "gap_median_s", "final_gap_median_s", "youtuber_slowdown",
                "hand_speed_m_per_s", "fasten_min_s", "marker_length_m", "marker_noise_px", "focal_px")
    CLOSED = ("manual_order", "swap_rate")
    WHOLE = ("participants",)
