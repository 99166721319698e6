"""Accuracy and cost of the pose EKF on a synthetic 4×2 m zig-zag with ground truth.

``python -m tools.bench.estimator [--json] [--quick] [--seed S]``. Sensors as in
:mod:`tools.bench.synthetic`: beacon 2 cm σ per axis at 16 Hz, 60 ms latency plus jitter,
device clock offset and 40 ppm drift (aligned by :class:`DeviceClockAligner`), lever arm
(0.10, 0.05) m; encoders quantised, per-wheel diameter errors, 3 % scrub on turns; gyro 0.01 rad/s
noise with a 0.01 rad/s bias. The estimator starts 2.5 cm / 1.1° off the true pose (as when set
from a plan), and errors are scored from the moment the robot starts moving (after the 2 s
standstill), every 20 ms.

Without ``--quick``, and where the simulator's physical plant (``raptor.sim.plant``) is
installed, the same zig-zag is also driven open loop through it (25 % turn scrub, 1 % rolling
slip, slip noise, walls; the EKF's track factor calibrated to it) and scored as ``plant_*``.

Baselines measured in the same run: the raw beacon (each fix against the true antenna position
at its emission time — noise only, no latency: the best the beacon alone can do), the same
estimator without the beacon (odometry + gyro), the same estimator taking each fix as taken at its
arrival (no clock alignment, no replay), and the clean run against which the outage and outlier
runs are compared.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

from raptor.estimation import DeviceClockAligner, EkfConfig, Health
from tools.bench import Result
from tools.bench.synthetic import SimConfig, Streams, generate, run_estimator, zigzag_truth

START_ERROR = (0.02, -0.015, 0.02)
OUTAGE_S = 5.0
OUTLIER_FRACTION = 0.05


def _config(sim: SimConfig) -> EkfConfig:
    return EkfConfig(beacon_lever_arm_m=sim.lever_arm_m, metres_per_count=sim.metres_per_count,
                     track_width_m=sim.track_m)


class _ArrivalTime:
    """The naive alternative to clock alignment: a fix is taken to be as old as its arrival."""

    def to_host(self, device_t_s: float, rx_t_s: float) -> float:
        return rx_t_s


def _run(streams: Streams, sim: SimConfig, aligner=None, **kw):
    aligner = aligner or DeviceClockAligner(latency_s=sim.beacon_latency_s)
    return run_estimator(streams, _config(sim), start_error=START_ERROR, aligner=aligner, **kw)


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def _beacon_errors(streams: Streams, sim: SimConfig) -> np.ndarray:
    lx, ly = sim.lever_arm_m
    fixes = [f for f in streams.beacon if f.t_true_s >= sim.start_pause_s]
    t = np.array([f.t_true_s for f in fixes])
    x, y, yaw = streams.truth.at(t)
    ax = x + lx * np.cos(yaw) - ly * np.sin(yaw)
    ay = y + lx * np.sin(yaw) + ly * np.cos(yaw)
    return np.hypot(np.array([f.x_m for f in fixes]) - ax, np.array([f.y_m for f in fixes]) - ay)


def _plant_figures(sim: SimConfig) -> dict:
    """The same zig-zag driven open loop through the simulator's physical plant, if present."""
    try:
        from raptor.bed import rectangle
        from raptor.sim.plant import SkidSteerPlant
    except ImportError:
        return {}
    plan = zigzag_truth(sim)
    plant = SkidSteerPlant(rectangle(*sim.bed_m), (float(plan.x_m[0]), float(plan.y_m[0]), 0.0),
                           seed=sim.seed)
    streams = generate(dataclasses.replace(
        sim, plant_track_factor=1.0 + plant.body.turn_slip), plant=plant)
    cfg = dataclasses.replace(_config(sim), track_slip_factor=1.0 + plant.body.turn_slip)
    kw = {"start_error": START_ERROR}
    fused = run_estimator(streams, cfg, aligner=DeviceClockAligner(sim.beacon_latency_s), **kw)
    odom = run_estimator(streams, cfg, use_beacon=False, **kw)
    moving = fused.t_s >= sim.start_pause_s
    return {
        "plant_fused_rms_m": fused.rms_m(moving),
        "plant_fused_max_m": float(fused.position_error_m[moving].max()),
        "plant_odom_rms_m": odom.rms_m(moving),
        "plant_heading_rms_deg": math.degrees(_rms(fused.heading_error_rad[moving])),
        "plant_within_3sigma_fraction": float(np.mean(
            fused.position_error_m[moving] < 3.0 * fused.sigma_m[moving])),
        "plant_collisions": plant.collisions,
    }


def measure(quick: bool = False, seed: int = 1) -> dict:
    """Every figure of the benchmark as one flat dict."""
    sim = SimConfig(seed=seed, n_rows=2 if quick else 4)
    streams = generate(sim)
    fused = _run(streams, sim, timer=time.perf_counter)
    odom = _run(streams, sim, use_beacon=False)
    naive = _run(streams, sim, aligner=_ArrivalTime())
    moving = fused.t_s >= sim.start_pause_s

    rows = zigzag_truth(sim).rows
    row = rows[len(rows) // 2]
    mid = 0.5 * (row[0] + row[1])
    outage_window = (mid - 0.5 * OUTAGE_S, mid + 0.5 * OUTAGE_S)
    outage = _run(generate(dataclasses.replace(sim, outage_s=outage_window)), sim)
    during = (outage.t_s >= outage_window[0]) & (outage.t_s < outage_window[1] + 1.0)

    noisy = generate(dataclasses.replace(sim, outlier_fraction=OUTLIER_FRACTION))
    outl = _run(noisy, sim)
    injected = [ok for fix, ok in outl.beacon_accepted if fix.outlier]
    good_rejected = sum(not ok for fix, ok in outl.beacon_accepted if not fix.outlier)

    beacon_err = _beacon_errors(streams, sim)
    fused_rms = fused.rms_m(moving)
    wheel_us = np.array(fused.wheel_step_s) * 1e6
    beacon_us = np.array(fused.beacon_step_s) * 1e6
    return {
        "seed": seed,
        "duration_s": float(streams.truth.t_s[-1]),
        "fused_rms_m": fused_rms,
        "fused_max_m": float(fused.position_error_m[moving].max()),
        "beacon_rms_m": _rms(beacon_err),
        "beacon_max_m": float(beacon_err.max()),
        "arrival_stamped_rms_m": naive.rms_m(moving),
        "arrival_stamped_max_m": float(naive.position_error_m[moving].max()),
        "odom_rms_m": odom.rms_m(moving),
        "odom_max_m": float(odom.position_error_m[moving].max()),
        "heading_rms_deg": math.degrees(_rms(fused.heading_error_rad[moving])),
        "heading_max_deg": math.degrees(float(np.abs(fused.heading_error_rad[moving]).max())),
        "odom_heading_rms_deg": math.degrees(_rms(odom.heading_error_rad[moving])),
        "odom_heading_max_deg": math.degrees(float(np.abs(odom.heading_error_rad[moving]).max())),
        "within_3sigma_fraction": float(np.mean(
            fused.position_error_m[moving] < 3.0 * fused.sigma_m[moving])),
        "outage_s": OUTAGE_S,
        "outage_max_m": float(outage.position_error_m[during].max()),
        "outage_sigma_max_m": float(outage.sigma_m[during].max()),
        "outage_beacon_timeouts": outage.stats["beacon"]["timeouts"],
        "outlier_rms_m": outl.rms_m(moving),
        "outlier_rms_change": abs(outl.rms_m(moving) / fused_rms - 1.0),
        "outliers_injected": len(injected),
        "outliers_rejected": sum(not ok for ok in injected),
        "outliers_counted_gated": outl.stats["beacon"]["gated"],
        "good_fixes_rejected": good_rejected,
        "step_us_median": float(np.median(wheel_us)),
        "step_us_p90": float(np.percentile(wheel_us, 90)),
        "beacon_step_us_median": float(np.median(beacon_us)),
        "beacon_step_us_p90": float(np.percentile(beacon_us, 90)),
        "final_health": fused.stats["health"],
        "health_ok": fused.stats["health"] == Health.OK.value,
    } | ({} if quick else _plant_figures(sim))


def run(quick: bool) -> list[Result]:
    return results(measure(quick=quick))


def results(f: dict) -> list[Result]:
    """The figures of :func:`measure` as bench-runner rows with baselines and targets."""
    b = "estimator"
    return [
        Result(b, "fused position RMS", f["fused_rms_m"] * 100, "cm", "raw beacon RMS",
               f["beacon_rms_m"] * 100, "< 0.5× beacon and ≤ 1.5 cm",
               f["fused_rms_m"] < 0.5 * f["beacon_rms_m"] and f["fused_rms_m"] <= 0.015),
        Result(b, "fused position max", f["fused_max_m"] * 100, "cm", "raw beacon max",
               f["beacon_max_m"] * 100),
        Result(b, "fused RMS, fixes stamped at arrival", f["arrival_stamped_rms_m"] * 100, "cm",
               "fused RMS (aligned, replayed)", f["fused_rms_m"] * 100),
        Result(b, "odometry+gyro position RMS", f["odom_rms_m"] * 100, "cm", "fused RMS",
               f["fused_rms_m"] * 100),
        Result(b, "fused heading RMS", f["heading_rms_deg"], "deg", "odometry+gyro heading RMS",
               f["odom_heading_rms_deg"], "≤ 1°", f["heading_rms_deg"] <= 1.0),
        Result(b, f"max error, {OUTAGE_S:g} s beacon outage", f["outage_max_m"] * 100, "cm",
               "fused max", f["fused_max_m"] * 100, "≤ 5 cm", f["outage_max_m"] <= 0.05),
        Result(b, "RMS change with 5 % outliers", f["outlier_rms_change"] * 100, "%", "", None,
               "< 10 %, all counted",
               f["outlier_rms_change"] < 0.10
               and f["outliers_rejected"] == f["outliers_injected"]
               and f["outliers_counted_gated"] >= f["outliers_injected"]),
        *([Result(b, "fused RMS on the sim's physical plant", f["plant_fused_rms_m"] * 100, "cm",
                  "plant, odometry+gyro RMS", f["plant_odom_rms_m"] * 100, "≤ 1.5 cm",
                  f["plant_fused_rms_m"] <= 0.015)] if "plant_fused_rms_m" in f else []),
        Result(b, "predict+update step median", f["step_us_median"], "µs",
               "beacon update with replay", f["beacon_step_us_median"], "≤ 200 µs (under load)",
               f["step_us_median"] <= 200.0),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.estimator", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="two rows instead of four")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    figures = measure(quick=args.quick, seed=args.seed)
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            print(f"{key:28s} {value:.4g}" if isinstance(value, float) else f"{key:28s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
