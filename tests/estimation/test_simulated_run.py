"""A short synthetic zig-zag through the whole estimator, beacon time alignment included."""

import dataclasses
import math

import numpy as np
import pytest

from raptor.estimation import DeviceClockAligner, EkfConfig
from tools.bench.synthetic import SimConfig, generate, run_estimator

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


class KinematicPlant:
    """A stand-in with the plant's interface: moves 10 % less than the wheels, turns 20 % less."""

    def __init__(self, pose):
        self.x_m, self.y_m, self.yaw_rad = pose
        self.v_m_s = self.omega_rad_s = 0.0

    def step(self, dt_s, wheels):
        fl, fr, bl, br = wheels
        left, right = (fl + bl) / 2, (fr + br) / 2
        self.v_m_s = 0.9 * (left + right) / 2
        self.omega_rad_s = (right - left) / (SIM.track_m * 1.2)
        mid = self.yaw_rad + 0.5 * self.omega_rad_s * dt_s
        self.x_m += self.v_m_s * dt_s * math.cos(mid)
        self.y_m += self.v_m_s * dt_s * math.sin(mid)
        self.yaw_rad = math.remainder(self.yaw_rad + self.omega_rad_s * dt_s, math.tau)
        return True


def test_generate_through_a_plant_takes_truth_from_it_and_encoders_from_the_wheels():
    plain = generate(SIM)
    plant = KinematicPlant((float(plain.truth.x_m[0]), float(plain.truth.y_m[0]), 0.0))
    sim = dataclasses.replace(SIM, plant_track_factor=1.2)
    driven = generate(sim, plant=plant)
    row_end = int(SIM.start_pause_s * 1000) + 2000
    travelled = driven.truth.x_m[row_end] - driven.truth.x_m[0]
    planned = plain.truth.x_m[row_end] - plain.truth.x_m[0]
    assert travelled == pytest.approx(0.9 * planned, rel=0.01)
    assert driven.truth.x_m[-1] == pytest.approx(plant.x_m, abs=1e-3)
    cfg = dataclasses.replace(CFG, track_slip_factor=1.2)
    r = run_estimator(driven, cfg, aligner=DeviceClockAligner(latency_s=SIM.beacon_latency_s))
    assert r.rms_m(scored(r)) < 0.015
    assert abs(r.heading_error_rad[scored(r)]).max() < math.radians(5)
