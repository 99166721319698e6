"""A synthetic 4×2 m zig-zag with ground truth and the robot's sensor streams (tests, benchmarks).

Until the physical simulator drives the estimator, this is its test bench. The truth is a
zig-zag of rows along X joined by in-place 90° turns and short transitions, driven with
trapezoidal speed profiles and integrated at 1 kHz. The sensors are modelled on the real ones:

* wheels (50 Hz): four cumulative encoder counts, quantised, each wheel with its own small
  diameter error, the wheels over-rotating by ``rolling_slip_fraction`` always and by
  ``turn_slip_fraction`` more while the body turns (skid-steer scrub);
* gyro (100 Hz): true yaw rate + constant bias + white noise;
* beacon (16 Hz): the antenna position (lever arm from the centre) at the emission time plus
  Gaussian noise, stamped with a device clock that has its own offset and drift, arriving
  ``beacon_latency_s`` (plus jitter) later; optional outage window and outliers (multipath).

Everything is drawn from one seeded generator, so a run is reproducible; outliers come from a
second generator so a run with outliers differs from the clean one only in the replaced fixes.

With a ``plant`` (duck-typed like ``raptor.sim.plant.SkidSteerPlant``: ``step(dt_s, wheel
speeds) -> bool`` and ``x_m``/``y_m``/``yaw_rad``/``v_m_s``/``omega_rad_s``), the zig-zag's
speed profile is mixed to wheel surface speeds with ``plant_track_factor`` and driven open loop
through the plant: the truth is what the plant did (its slip, its noise, its walls) and the
encoders count the wheels' rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

TRUTH_RATE_HZ = 1000.0


@dataclass(frozen=True)
class SimConfig:
    seed: int = 1
    bed_m: tuple[float, float] = (4.0, 2.0)
    margin_m: float = 0.3
    n_rows: int = 4
    row_speed_m_s: float = 0.25
    accel_m_s2: float = 0.5
    turn_rate_rad_s: float = 0.8
    turn_accel_rad_s2: float = 2.0
    start_pause_s: float = 2.0
    track_m: float = 0.30
    metres_per_count: float = math.pi * 0.080 / 2048
    wheel_scale_sigma: float = 0.002
    turn_slip_fraction: float = 0.03
    rolling_slip_fraction: float = 0.01
    """The ground moves this much less than the wheels' rotation (encoders over-count)."""
    wheel_rate_hz: float = 50.0
    wheel_jitter_s: float = 0.001
    imu_rate_hz: float = 100.0
    gyro_sigma_rad_s: float = 0.01
    gyro_bias_rad_s: float = 0.01
    beacon_rate_hz: float = 16.0
    beacon_sigma_m: float = 0.02
    beacon_latency_s: float = 0.060
    beacon_jitter_s: float = 0.004
    lever_arm_m: tuple[float, float] = (0.10, 0.05)
    device_clock_offset_s: float = -1234.5
    device_clock_drift_ppm: float = 40.0
    outage_s: tuple[float, float] | None = None
    outlier_fraction: float = 0.0
    outlier_range_m: tuple[float, float] = (0.5, 2.0)
    plant_track_factor: float = 1.25
    """Effective / geometric track the wheel speeds are mixed with when driving a plant."""


@dataclass
class Truth:
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    """Unwrapped heading (interpolates correctly); wrap it for comparisons."""
    v_m_s: np.ndarray
    omega_rad_s: np.ndarray
    rows: list[tuple[float, float]] = field(default_factory=list)
    """(start, end) time of each row."""

    def at(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, unwrapped yaw) interpolated at ``t_s``."""
        return (np.interp(t_s, self.t_s, self.x_m), np.interp(t_s, self.t_s, self.y_m),
                np.interp(t_s, self.t_s, self.yaw_rad))


@dataclass(frozen=True)
class WheelReading:
    t_s: float
    counts: tuple[int, int, int, int]


@dataclass(frozen=True)
class ImuReading:
    t_s: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class BeaconFix:
    rx_t_s: float
    """Host time of arrival."""
    device_t_s: float
    """The device's timestamp of the emission (device clock, ms resolution)."""
    t_true_s: float
    """Host time of the emission (ground truth, for evaluation only)."""
    x_m: float
    y_m: float
    outlier: bool = False


@dataclass
class Streams:
    truth: Truth
    wheels: list[WheelReading]
    imu: list[ImuReading]
    beacon: list[BeaconFix]

    def events(self) -> list[tuple[float, object]]:
        """All readings in order of arrival at the host."""
        ev: list[tuple[float, object]] = [(r.t_s, r) for r in self.wheels]
        ev += [(r.t_s, r) for r in self.imu]
        ev += [(r.rx_t_s, r) for r in self.beacon]
        ev.sort(key=lambda e: e[0])
        return ev


def _trapezoid(distance: float, vmax: float, accel: float, dt: float) -> np.ndarray:
    """Speed samples (sign of ``distance``) covering ``|distance|`` with a trapezoidal profile."""
    d = abs(distance)
    t_acc = vmax / accel
    if accel * t_acc * t_acc >= d:
        t_acc = math.sqrt(d / accel)
        vmax = accel * t_acc
    t_flat = (d - accel * t_acc * t_acc) / vmax
    total = 2 * t_acc + t_flat
    t = (np.arange(math.ceil(total / dt)) + 0.5) * dt
    v = np.minimum.reduce([accel * t, np.full_like(t, vmax), accel * (total - t)]).clip(0.0)
    v *= d / (v.sum() * dt)
    return math.copysign(1.0, distance) * v


def zigzag_truth(cfg: SimConfig) -> Truth:
    """Rows along X at evenly spaced Y, in-place turns and transitions between them."""
    dt = 1.0 / TRUTH_RATE_HZ
    length, width = cfg.bed_m
    x0, x1 = cfg.margin_m, length - cfg.margin_m
    ys = np.linspace(cfg.margin_m, width - cfg.margin_m, cfg.n_rows)
    v_parts = [np.zeros(int(cfg.start_pause_s / dt))]
    w_parts = [np.zeros_like(v_parts[0])]
    row_spans: list[tuple[int, int]] = []

    def straight(d: float) -> None:
        v = _trapezoid(d, cfg.row_speed_m_s, cfg.accel_m_s2, dt)
        v_parts.append(np.abs(v))
        w_parts.append(np.zeros_like(v))

    def turn(a: float) -> None:
        w = _trapezoid(a, cfg.turn_rate_rad_s, cfg.turn_accel_rad_s2, dt)
        v_parts.append(np.zeros_like(w))
        w_parts.append(w)

    for i in range(cfg.n_rows):
        start = sum(len(p) for p in v_parts)
        straight(x1 - x0)
        row_spans.append((start, sum(len(p) for p in v_parts)))
        if i == cfg.n_rows - 1:
            break
        side = 1.0 if i % 2 == 0 else -1.0
        turn(side * math.pi / 2)
        straight(ys[i + 1] - ys[i])
        turn(side * math.pi / 2)
    v_parts.append(np.zeros(int(1.0 / dt)))
    w_parts.append(np.zeros_like(v_parts[-1]))
    v = np.concatenate(v_parts)
    w = np.concatenate(w_parts)
    yaw = np.concatenate([[0.0], np.cumsum(w[:-1] * dt)])
    mid = yaw + 0.5 * w * dt
    x = x0 + np.concatenate([[0.0], np.cumsum((v * np.cos(mid))[:-1] * dt)])
    y = ys[0] + np.concatenate([[0.0], np.cumsum((v * np.sin(mid))[:-1] * dt)])
    t = np.arange(len(v)) * dt
    rows = [(t[a], t[b - 1]) for a, b in row_spans]
    return Truth(t, x, y, yaw, v, w, rows)


def _drive_plant(cfg: SimConfig, plan: Truth, plant) -> tuple[Truth, dict[str, np.ndarray]]:
    """Drive ``plant`` open loop with the wheel speeds of ``plan``; its states are the truth."""
    dt = 1.0 / TRUTH_RATE_HZ
    half = 0.5 * cfg.track_m * cfg.plant_track_factor * plan.omega_rad_s
    left, right = plan.v_m_s - half, plan.v_m_s + half
    n = len(plan.t_s)
    state = np.empty((n, 5))
    for k in range(n):
        state[k] = plant.x_m, plant.y_m, plant.yaw_rad, plant.v_m_s, plant.omega_rad_s
        plant.step(dt, (left[k], right[k], left[k], right[k]))
    travel = {s: np.concatenate([[0.0], np.cumsum(w[:-1] * dt)])
              for s, w in (("l", left), ("r", right))}
    truth = Truth(plan.t_s, state[:, 0], state[:, 1], np.unwrap(state[:, 2]), state[:, 3],
                  state[:, 4], plan.rows)
    return truth, travel


def generate(cfg: SimConfig = SimConfig(), plant=None) -> Streams:
    """The truth and every sensor stream of one run (driven through ``plant`` if given)."""
    rng = np.random.default_rng(cfg.seed)
    truth = zigzag_truth(cfg)
    dt = 1.0 / TRUTH_RATE_HZ
    t_end = float(truth.t_s[-1])
    if plant is None:
        turning = np.abs(truth.omega_rad_s) > 1e-3
        scale = (1.0 + cfg.turn_slip_fraction * turning) / (1.0 - cfg.rolling_slip_fraction)
        half = 0.5 * cfg.track_m * truth.omega_rad_s
        side = {"l": (truth.v_m_s - half) * scale, "r": (truth.v_m_s + half) * scale}
        travel = {k: np.concatenate([[0.0], np.cumsum(s[:-1] * dt)]) for k, s in side.items()}
    else:
        truth, travel = _drive_plant(cfg, truth, plant)
    wheel_scale = 1.0 + rng.normal(0.0, cfg.wheel_scale_sigma, 4)

    n_w = int(t_end * cfg.wheel_rate_hz)
    t_w = np.arange(1, n_w) / cfg.wheel_rate_hz
    t_w = t_w + rng.uniform(-cfg.wheel_jitter_s, cfg.wheel_jitter_s, len(t_w))
    per_wheel = []
    for i, s in enumerate(("l", "r", "l", "r")):
        dist = np.interp(t_w, truth.t_s, travel[s]) * wheel_scale[i]
        per_wheel.append(np.floor(dist / cfg.metres_per_count).astype(int))
    wheels = [WheelReading(float(t), tuple(int(c[k]) for c in per_wheel))
              for k, t in enumerate(t_w)]

    t_i = np.arange(1, int(t_end * cfg.imu_rate_hz)) / cfg.imu_rate_hz
    rate = (np.interp(t_i, truth.t_s, truth.omega_rad_s) + cfg.gyro_bias_rad_s
            + rng.normal(0.0, cfg.gyro_sigma_rad_s, len(t_i)))
    imu = [ImuReading(float(t), float(r)) for t, r in zip(t_i, rate, strict=True)]

    t_b = np.arange(1, int((t_end - 0.2) * cfg.beacon_rate_hz)) / cfg.beacon_rate_hz
    bx, by, byaw = truth.at(t_b)
    lx, ly = cfg.lever_arm_m
    ax = bx + lx * np.cos(byaw) - ly * np.sin(byaw) + rng.normal(0.0, cfg.beacon_sigma_m, len(t_b))
    ay = by + lx * np.sin(byaw) + ly * np.cos(byaw) + rng.normal(0.0, cfg.beacon_sigma_m, len(t_b))
    rx = t_b + cfg.beacon_latency_s + rng.exponential(cfg.beacon_jitter_s, len(t_b))
    dev = np.round((t_b * (1.0 + cfg.device_clock_drift_ppm * 1e-6)
                    + cfg.device_clock_offset_s) * 1000.0) / 1000.0
    orng = np.random.default_rng(cfg.seed + 1_000_003)
    is_out = orng.random(len(t_b)) < cfg.outlier_fraction
    jump = orng.uniform(*cfg.outlier_range_m, len(t_b))
    ang = orng.uniform(-math.pi, math.pi, len(t_b))
    ax = np.where(is_out, ax + jump * np.cos(ang), ax)
    ay = np.where(is_out, ay + jump * np.sin(ang), ay)
    beacon = []
    for k, t in enumerate(t_b):
        if cfg.outage_s is not None and cfg.outage_s[0] <= t < cfg.outage_s[1]:
            continue
        beacon.append(BeaconFix(float(rx[k]), float(dev[k]), float(t), float(ax[k]),
                                float(ay[k]), bool(is_out[k])))
    return Streams(truth, wheels, imu, beacon)


@dataclass
class RunResult:
    """Errors of one estimator run against the truth, sampled after every wheel reading."""

    t_s: np.ndarray
    position_error_m: np.ndarray
    heading_error_rad: np.ndarray
    sigma_m: np.ndarray
    beacon_accepted: list[tuple[BeaconFix, bool]]
    stats: dict
    wheel_step_s: list[float]
    beacon_step_s: list[float]

    def rms_m(self, mask: np.ndarray | None = None) -> float:
        e = self.position_error_m if mask is None else self.position_error_m[mask]
        return float(np.sqrt(np.mean(e * e)))


def run_estimator(streams: Streams, config, *, use_beacon: bool = True, aligner=None,
                  timer=None, start_error: tuple[float, float, float] = (0.0, 0.0, 0.0),
                  ) -> RunResult:
    """Feed every stream to a fresh :class:`PoseEstimator` in arrival order and score it.

    Beacon times go through ``aligner`` (a :class:`DeviceClockAligner`) when given, otherwise
    the true emission time is used. ``timer`` (e.g. ``time.perf_counter``) times each call.
    The estimator starts at the true pose plus ``start_error`` (x_m, y_m, yaw_rad).
    """
    from raptor.estimation.ekf import PoseEstimator
    from raptor.estimation.models import wrap_angle

    truth = streams.truth
    dx, dy, dyaw = start_error
    est = PoseEstimator(config, 0.0, (float(truth.x_m[0]) + dx, float(truth.y_m[0]) + dy,
                                      float(truth.yaw_rad[0]) + dyaw))
    ts, pos, hdg, sig, accepted = [], [], [], [], []
    wheel_step, beacon_step = [], []
    for _, r in streams.events():
        if isinstance(r, WheelReading):
            t0 = timer() if timer else 0.0
            est.on_wheels(r.t_s, r.counts)
            if timer:
                wheel_step.append(timer() - t0)
            e = est.estimate(r.t_s)
            x, y, yaw = truth.at(r.t_s)
            ts.append(r.t_s)
            pos.append(math.hypot(e.x_m - x, e.y_m - y))
            hdg.append(wrap_angle(e.yaw_rad - float(yaw)))
            sig.append(e.position_sigma_m)
        elif isinstance(r, ImuReading):
            est.on_imu(r.t_s, r.yaw_rate_rad_s)
        elif use_beacon:
            t_meas = aligner.to_host(r.device_t_s, r.rx_t_s) if aligner else r.t_true_s
            t0 = timer() if timer else 0.0
            ok = est.on_beacon(t_meas, r.x_m, r.y_m)
            if timer:
                beacon_step.append(timer() - t0)
            accepted.append((r, ok))
    return RunResult(np.array(ts), np.array(pos), np.array(hdg), np.array(sig), accepted,
                     est.stats, wheel_step, beacon_step)
