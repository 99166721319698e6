import math

import pytest

from raptor.mission.controller import Command
from raptor.runtime.mixing import Mixer, WheelSpeeds
from tests.mission.util import example_config

CFG = example_config()
FRONT = CFG.devices.roboclaw_front  # m1 left +1, m2 right -1


def test_skid_steer_mixing():
    mixer = Mixer(CFG.geometry, CFG.limits)
    w = mixer.wheels(Command(0.2, 0.5))
    half = 0.5 * CFG.geometry.track_m / 2
    assert (w.left_m_s, w.right_m_s) == pytest.approx((0.2 - half, 0.2 + half))


def test_qpps_with_side_and_sign():
    mixer = Mixer(CFG.geometry, CFG.limits)
    counts_per_m = CFG.geometry.encoder_counts_per_rev / (math.pi * CFG.geometry.wheel_diameter_m)
    m1, m2 = mixer.qpps(WheelSpeeds(0.1, 0.2), FRONT)
    assert m1 == round(0.1 * counts_per_m)
    assert m2 == -round(0.2 * counts_per_m)
    assert mixer.wheel_counts(FRONT, 1000, -2000) == (1000, 2000)


def test_acceleration_ramp_and_reset():
    mixer = Mixer(CFG.geometry, CFG.limits)
    dt = 0.02
    out = mixer.limit(Command(0.3, 0.0), dt)
    assert out.v_m_s == pytest.approx(CFG.limits.max_accel_m_s2 * dt)
    for _ in range(100):
        out = mixer.limit(Command(0.3, 0.0), dt)
    assert out.v_m_s == pytest.approx(0.3)
    out = mixer.limit(Command(0.0, 5.0), dt)
    assert out.v_m_s == pytest.approx(0.3 - CFG.limits.max_accel_m_s2 * dt)
    assert out.omega_rad_s == pytest.approx(CFG.limits.max_alpha_rad_s2 * dt)
    mixer.reset()
    assert mixer.limit(Command(0.0, 0.0), dt) == Command(0.0, 0.0)


def test_speed_limits_and_wheel_saturation_keep_curvature():
    mixer = Mixer(CFG.geometry, CFG.limits)
    for _ in range(500):
        out = mixer.limit(Command(10.0, 10.0), 0.02)
    w = mixer.wheels(out)
    assert max(abs(w.left_m_s), abs(w.right_m_s)) <= CFG.limits.max_wheel_speed_m_s + 1e-9
    assert out.v_m_s <= CFG.limits.max_speed_m_s
    assert out.omega_rad_s <= CFG.limits.max_omega_rad_s
    # curvature of the clamped command is kept when the wheels saturate
    assert out.omega_rad_s / out.v_m_s == pytest.approx(
        CFG.limits.max_omega_rad_s / CFG.limits.max_speed_m_s, rel=1e-6)


def test_controller_accel_backstop_is_above_the_ramp():
    mixer = Mixer(CFG.geometry, CFG.limits)
    assert mixer.accel_qpps2() > CFG.limits.max_accel_m_s2 * mixer.counts_per_m
