import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from raptor.mission.controller import (
    STILL,
    follow_line,
    line_error,
    turn_in_place,
    wrap_angle,
)
from tests.mission.util import KinematicPose, example_config

CFG = example_config()


@given(st.floats(-100, 100))
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_line_error_signs():
    err = line_error((0, 0), (2, 0), 0.5, 0.1, 0.2)
    assert err.along_m == pytest.approx(0.5)
    assert err.cross_track_m == pytest.approx(0.1)  # left of the line is positive
    assert err.heading_error_rad == pytest.approx(0.2)
    assert err.remaining_m == pytest.approx(1.5)
    err = line_error((2, 1), (0, 1), 0.5, 0.9, math.pi)  # driving -X: left is -Y
    assert err.cross_track_m == pytest.approx(0.1)
    assert err.heading_error_rad == pytest.approx(0.0, abs=1e-12)


def test_follow_line_steers_back_toward_the_line():
    left = follow_line(line_error((0, 0), (2, 0), 0.5, 0.1, 0.0), 0.2, CFG.control, CFG.limits)
    right = follow_line(line_error((0, 0), (2, 0), 0.5, -0.1, 0.0), 0.2, CFG.control, CFG.limits)
    assert left.omega_rad_s < 0 < right.omega_rad_s
    assert left.v_m_s == pytest.approx(0.2)


def test_follow_line_converges_and_stops_at_the_end():
    pose = KinematicPose(0.0, 0.15, 0.3)
    dt = 0.02
    max_abs_ct_late = 0.0
    ticks = 0
    for _ in range(2000):
        ticks += 1
        err = line_error((0, 0), (2, 0), pose.x_m, pose.y_m, pose.yaw_rad)
        if err.remaining_m <= 0.01:
            break
        cmd = follow_line(err, 0.2, CFG.control, CFG.limits)
        assert abs(cmd.omega_rad_s) <= CFG.limits.max_omega_rad_s + 1e-12
        pose.apply(cmd, dt)
        if err.along_m > 1.0:
            max_abs_ct_late = max(max_abs_ct_late, abs(err.cross_track_m))
    else:
        pytest.fail("never reached the end")
    assert max_abs_ct_late < 0.01
    assert pose.x_m == pytest.approx(2.0, abs=0.02)
    assert ticks * dt < 2.0 / 0.2 * 1.6  # not crawling


def test_turn_in_place_takes_the_short_way_and_settles():
    cmd = turn_in_place(math.radians(170), math.radians(-170), CFG.control, CFG.limits)
    assert cmd.v_m_s == 0 and cmd.omega_rad_s > 0
    pose = KinematicPose(0, 0, 0.0)
    for _ in range(1000):
        cmd = turn_in_place(pose.yaw_rad, math.pi / 2, CFG.control, CFG.limits)
        if cmd == STILL:
            break
        pose.apply(cmd, 0.02)
    assert abs(wrap_angle(pose.yaw_rad - math.pi / 2)) <= CFG.control.heading_tolerance_rad
