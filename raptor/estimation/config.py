"""Configuration of the pose EKF: geometry, the noise figures the filter assumes, gates, timeouts.

The defaults are tuned on the synthetic 4×2 m zig-zag of :mod:`tools.bench.synthetic`
(``python -m tools.bench.estimator``) whose sensors are modelled on the real ones; every noise
figure below says what it assumes, so a change of hardware means changing the figure, not
re-tuning by trial. Standard deviations are 1σ.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from raptor.errors import ConfigError


class HeadingMode(enum.Enum):
    """How an IMU heading (``on_imu(..., yaw_rad=...)``) is used.

    ``off`` by default: the Marvelmind's fused heading integrates the same gyro whose rate is
    already fused, so fusing both would count one sensor twice (robot_localization's "N−1
    differential" advice). ``absolute`` for a device whose heading is in the bed frame;
    ``relative`` takes the first reading after a reset as the current estimate (offset learned).
    """

    OFF = "off"
    ABSOLUTE = "absolute"
    RELATIVE = "relative"


@dataclass(frozen=True)
class EkfConfig:
    # --- geometry ---
    metres_per_count: float = math.pi * 0.080 / 2048
    """Wheel travel per encoder count: π × 80 mm wheel / 2048 counts per revolution."""
    track_width_m: float = 0.30
    """Distance between the left and right wheel centre lines."""
    track_slip_factor: float = 1.0
    """Effective track / geometric track of the skid-steer base (≥ 1 when wheels scrub in turns);
    calibrate by commanding N in-place turns and comparing the encoder and gyro angles."""
    beacon_lever_arm_m: tuple[float, float] = (0.0, 0.0)
    """Beacon antenna position in the robot frame (x forward, y left) from the rotation centre."""

    # --- noise the filter assumes ---
    wheel_speed_sigma_m_s: float = 0.004
    """Forward-speed noise of one encoder interval: count quantisation (1 count / 20 ms ≈ 6 mm/s
    per wheel, averaged over four) plus small floor irregularities."""
    wheel_speed_slip_fraction: float = 0.01
    """Extra forward-speed σ per unit speed: the random part of longitudinal slip (its
    systematic part is the estimated odometry scale)."""
    wheel_yaw_rate_sigma_rad_s: float = 0.05
    """Yaw-rate noise of the encoders at standstill / straight driving."""
    wheel_turn_slip_fraction: float = 0.05
    """Extra encoder yaw-rate σ per unit yaw rate: skid-steer scrub in turns (3 % expected,
    5 % assumed so the gyro dominates the heading whenever the robot turns)."""
    standstill_speed_sigma_m_s: float = 0.001
    standstill_yaw_rate_sigma_rad_s: float = 0.002
    """Speed and yaw-rate σ of an interval in which no encoder moved by a count: the robot
    stands, and the gyro bias is learned there, free of wheel-diameter errors."""
    odometry_scale_sigma: float = 0.03
    """Initial uncertainty of the odometry scale (ground per encoder travel): slip and the
    error of ``metres_per_count``."""
    odometry_scale_walk_sqrt_s: float = 1e-3
    """How fast the odometry scale may change (floor, load): σ of its change after 1 s."""
    gyro_sigma_rad_s: float = 0.01
    """White noise of one gyro sample (MEMS gyro at 100 Hz). Each sample in an encoder interval
    is gated on its own against the prediction; the mean of those kept updates the interval's
    yaw rate plus bias with σ²/n (one update per interval whatever the IMU rate)."""
    gyro_bias_sigma_rad_s: float = 0.02
    """Initial uncertainty of the gyro bias (≈ 1.1 °/s: an uncalibrated MEMS gyro)."""
    gyro_bias_walk_rad_s_sqrt_s: float = 2e-4
    """Bias random walk: σ of the bias change after one second."""
    heading_sigma_rad: float = 0.035
    """IMU heading noise (only with ``heading_mode`` absolute/relative)."""
    heading_mode: HeadingMode = HeadingMode.OFF
    beacon_sigma_m: float = 0.02
    """Marvelmind position noise per axis (its ±2 cm read as 1σ, on the safe side)."""
    pose_walk_m_sqrt_s: float = 0.001
    """Position random walk not explained by the wheels (bumps, sideways skid)."""
    yaw_walk_rad_sqrt_s: float = 0.002
    """Heading random walk not explained by wheels and gyro."""
    dead_reckoning_accel_m_s2: float = 0.3
    """σ of the speed change per second when an interval has no encoder data."""
    dead_reckoning_yaw_accel_rad_s2: float = 2.0
    """σ of the yaw-rate change per second when an interval has no encoder data."""
    max_wheel_speed_m_s: float = 2.0
    """Encoder readings implying a faster wheel are glitches (counter reset, wrap): gated."""

    # --- initial uncertainty ---
    initial_position_sigma_m: float = 0.05
    initial_yaw_sigma_rad: float = 0.05

    # --- gates (Mahalanobis distance, in sigmas; 0 disables a gate) ---
    beacon_gate_sigma: float = 4.0
    gyro_gate_sigma: float = 6.0
    heading_gate_sigma: float = 4.0
    reacquire_s: float = 3.0
    """Beacon fixes gated without a break for this long mean the estimate is wrong, not the
    beacon: the position is reset where the recent gated fixes agree (counted as
    ``reacquired``)."""
    consensus_fixes: int = 3
    consensus_window: int = 5
    consensus_m: float = 0.10
    """A fix places the robot (the filter's start, a reacquisition) only where
    ``consensus_fixes`` of the last ``consensus_window`` fixes lie within ``consensus_m`` of
    their median: one multipath outlier (0.5–2 m off) never does."""

    # --- timing and health ---
    wheel_timeout_s: float = 0.2
    imu_timeout_s: float = 0.2
    beacon_timeout_s: float = 1.0
    lost_position_sigma_m: float = 0.25
    """Health is ``lost`` when the 1σ position uncertainty (worst axis) exceeds this."""
    max_time_jump_s: float = 2.0
    """A measurement this much newer than the filter's time is refused (a bad timestamp must
    not throw the filter into the future); a second one close to it confirms a real gap (all
    sensors silent), which is then crossed (counted as ``time_jumps``)."""
    max_dead_reckoning_s: float = 10.0
    """A confirmed gap up to this long is dead reckoned; a longer one restarts the filter there
    with the speeds zeroed and the position uncertain (health ``lost`` until the beacon)."""
    history_s: float = 0.5
    """How far back a delayed beacon fix can be fused at its own time (≥ beacon latency)."""

    def __post_init__(self) -> None:
        positive = [
            "metres_per_count", "track_width_m", "track_slip_factor", "wheel_speed_sigma_m_s",
            "wheel_yaw_rate_sigma_rad_s", "standstill_speed_sigma_m_s",
            "standstill_yaw_rate_sigma_rad_s", "gyro_sigma_rad_s", "odometry_scale_sigma",
            "gyro_bias_sigma_rad_s",
            "heading_sigma_rad", "beacon_sigma_m", "initial_position_sigma_m",
            "initial_yaw_sigma_rad", "wheel_timeout_s", "imu_timeout_s", "beacon_timeout_s",
            "lost_position_sigma_m", "history_s", "max_time_jump_s",
            "max_dead_reckoning_s", "max_wheel_speed_m_s",
            "dead_reckoning_accel_m_s2", "dead_reckoning_yaw_accel_rad_s2", "reacquire_s",
            "consensus_m",
        ]
        non_negative = [
            "wheel_speed_slip_fraction", "wheel_turn_slip_fraction",
            "gyro_bias_walk_rad_s_sqrt_s", "pose_walk_m_sqrt_s", "odometry_scale_walk_sqrt_s",
            "yaw_walk_rad_sqrt_s",
            "beacon_gate_sigma", "gyro_gate_sigma", "heading_gate_sigma",
        ]
        for key in positive:
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError("<EkfConfig>", key, f"must be a number > 0, got {value!r}")
        for key in non_negative:
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError("<EkfConfig>", key, f"must be a number ≥ 0, got {value!r}")
        for key in ("consensus_fixes", "consensus_window"):
            value = getattr(self, key)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ConfigError("<EkfConfig>", key, f"must be a whole number ≥ 1, got {value!r}")
        if self.consensus_fixes > self.consensus_window:
            raise ConfigError("<EkfConfig>", "consensus_fixes",
                              f"must be ≤ consensus_window ({self.consensus_window}), got "
                              f"{self.consensus_fixes}")
        arm = self.beacon_lever_arm_m
        if not (len(arm) == 2 and all(isinstance(a, int | float) and abs(a) < 2 for a in arm)):
            raise ConfigError("<EkfConfig>", "beacon_lever_arm_m",
                              f"must be [x_m, y_m] within ±2 m, got {arm!r}")
        if not isinstance(self.heading_mode, HeadingMode):
            raise ConfigError("<EkfConfig>", "heading_mode",
                              f"must be one of {[m.value for m in HeadingMode]}")

    @property
    def effective_track_m(self) -> float:
        return self.track_width_m * self.track_slip_factor

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], path: str = "<config>",
                     prefix: str = "ekf") -> EkfConfig:
        """Build from a TOML table; an unknown key or a bad value names ``path`` and the key."""
        fields = {f.name for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in table.items():
            full = f"{prefix}.{key}" if prefix else key
            if key not in fields:
                raise ConfigError(path, full, f"unknown key; allowed: {', '.join(sorted(fields))}")
            if key == "heading_mode":
                try:
                    value = HeadingMode(value)
                except ValueError:
                    raise ConfigError(path, full, f"must be one of "
                                      f"{[m.value for m in HeadingMode]}, got {value!r}") from None
            elif key == "beacon_lever_arm_m":
                if not isinstance(value, list | tuple):
                    raise ConfigError(path, full, f"must be [x_m, y_m], got {value!r}")
                value = tuple(value)
            elif isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(path, full, f"must be a number, got {value!r}")
            kwargs[key] = value
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(path, f"{prefix}.{exc.key}" if prefix else exc.key,
                              str(exc).split(": ", 2)[-1]) from None
