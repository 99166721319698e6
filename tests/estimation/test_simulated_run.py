"""A short synthetic zig-zag through the whole estimator, beacon time alignment included."""

import dataclasses
import math

import numpy as np

from raptor.estimation import DeviceClockAligner, EkfConfig
from raptor.estimation.synthetic import SimConfig, generate, run_estimator

SIM = SimConfig(bed_m=(2.0, 1.2), n_rows=2, seed=7)
CFG = EkfConfig(beacon_lever_arm_m=SIM.lever_arm_m, metres_per_count=SIM.metres_per_count,
                track_width_m=SIM.track_m)


def scored(result):
    return result.t_s >= SIM.start_pause_s


def test_fused_error_stays_within_bounds():
    streams = generate(SIM)
    r = run_estimator(streams, CFG, aligner=DeviceClockAligner(latency_s=SIM.beacon_latency_s))
    m = scored(r)
    assert r.rms_m(m) < 0.015 and r.position_error_m[m].max() < 0.04
    assert math.degrees(np.sqrt(np.mean(r.heading_error_rad[m] ** 2))) < 1.0
    assert r.stats["beacon"]["accepted"] == len(streams.beacon)
    assert r.stats["wheels"]["accepted"] == len(streams.wheels)
    fused_by_now = [s for s in streams.imu if s.t_s <= streams.wheels[-1].t_s]
    assert r.stats["imu"]["accepted"] == len(fused_by_now)  # later ones wait for the encoders
    # honest uncertainty: the error is within 3 σ nearly all the time
    assert np.mean(r.position_error_m[m] < 3 * r.sigma_m[m]) > 0.95


def test_outliers_are_all_rejected_and_counted():
    streams = generate(dataclasses.replace(SIM, outlier_fraction=0.1))
    r = run_estimator(streams, CFG, aligner=DeviceClockAligner(latency_s=SIM.beacon_latency_s))
    outliers = [ok for fix, ok in r.beacon_accepted if fix.outlier]
    assert outliers and not any(outliers)
    assert r.stats["beacon"]["gated"] == len(outliers)
    assert r.rms_m(scored(r)) < 0.015


def test_beacon_corrects_a_wrong_start_that_dead_reckoning_keeps():
    streams = generate(SIM)
    start_error = (0.04, -0.03, 0.03)
    fused = run_estimator(streams, CFG, start_error=start_error)
    odom = run_estimator(streams, CFG, use_beacon=False, start_error=start_error)
    late = fused.t_s > 5.0
    assert fused.rms_m(late) < 0.01 and odom.rms_m(late) > 0.03
