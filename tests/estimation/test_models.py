"""Motion and measurement models: known values, and analytic Jacobians against numeric ones."""

import math

import numpy as np
import pytest

from raptor.estimation import models as m


def numeric_jacobian(f, x, eps=1e-6):
    fx = f(x)
    jac = np.zeros((fx.shape[0], x.shape[0]))
    for i in range(x.shape[0]):
        dx = np.zeros_like(x)
        dx[i, 0] = eps
        d = f(x + dx) - f(x - dx)
        if fx.shape[0] == m.DIM_X:
            d[m.IYAW, 0] = m.wrap_angle(d[m.IYAW, 0])
        jac[:, i] = d[:, 0] / (2 * eps)
    return jac


def random_states(n=20, seed=3):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x = np.array([[rng.uniform(0, 4)], [rng.uniform(0, 2)], [rng.uniform(-math.pi, math.pi)],
                      [rng.uniform(-0.5, 0.5)], [rng.uniform(-1.5, 1.5)], [rng.normal(0, 0.02)],
                      [rng.uniform(0.95, 1.05)]])
        yield x, rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5), rng.uniform(0.001, 0.05)


def test_skid_steer_speeds_straight_and_in_place_turn():
    mpc, track, dt = 0.001, 0.3, 0.02
    v, w = m.skid_steer_speeds((5, 5, 5, 5), dt, mpc, track)
    assert v == pytest.approx(0.25) and w == pytest.approx(0.0)
    v, w = m.skid_steer_speeds((-3, 3, -3, 3), dt, mpc, track)
    assert v == pytest.approx(0.0) and w == pytest.approx(0.006 / 0.3 / dt)
    # one slipping wheel of a side only moves that side by half its excess
    v, w = m.skid_steer_speeds((5, 5, 7, 5), dt, mpc, track)
    assert v == pytest.approx(0.275) and w == pytest.approx(-0.001 / 0.3 / dt)


def test_predict_state_straight_turn_and_wrap():
    x = np.array([[1.0], [2.0], [math.pi / 2], [0.0], [0.0], [0.01], [1.0]])
    out = m.predict_state(x, 0.5, 0.0, 0.1)
    assert out.shape == (7, 1)
    assert out[m.IX, 0] == pytest.approx(1.0, abs=1e-12) and out[m.IY, 0] == pytest.approx(2.05)
    assert out[m.IV, 0] == 0.5 and out[m.IB, 0] == 0.01
    x[m.IYAW, 0] = math.pi - 0.01
    out = m.predict_state(x, 0.0, 1.0, 0.02)
    assert out[m.IYAW, 0] == pytest.approx(-math.pi + 0.01)
    assert out[m.IX, 0] == 1.0 and out[m.IW, 0] == 1.0


def test_odometry_scale_shortens_the_encoder_travel():
    x = np.array([[0.0], [0.0], [0.0], [0.0], [0.0], [0.0], [0.98]])
    out = m.wheel_predict_state(x, 0.5, 0.0, 0.1)
    assert out[m.IX, 0] == pytest.approx(0.049) and out[m.IV, 0] == pytest.approx(0.49)
    assert out[m.IK, 0] == 0.98


def test_midpoint_integration_follows_a_circle():
    x = np.zeros((7, 1))
    n, v, dt = 500, 0.2, 0.02
    w = 2 * math.pi / (n * dt)
    for i in range(n):
        x = m.predict_state(x, v, w, dt)
        if i == n // 2 - 1:
            assert x[m.IY, 0] == pytest.approx(2 * v / w, rel=1e-4)
    assert math.hypot(x[m.IX, 0], x[m.IY, 0]) < 1e-9
    assert abs(m.wrap_angle(x[m.IYAW, 0])) < 1e-9


@pytest.mark.parametrize("which", ["predict", "wheel_predict", "noise", "dead_reckoning"])
def test_motion_jacobians_match_numeric(which):
    for x, v, w, dt in random_states():
        if which == "predict":
            analytic = m.predict_jacobian(x, v, w, dt)
            numeric = numeric_jacobian(lambda s, v=v, w=w, dt=dt: m.predict_state(s, v, w, dt), x)
        elif which == "wheel_predict":
            analytic = m.wheel_predict_jacobian(x, v, w, dt)
            numeric = numeric_jacobian(
                lambda s, v=v, w=w, dt=dt: m.wheel_predict_state(s, v, w, dt), x)
        elif which == "noise":
            analytic = m.noise_jacobian(x, v, w, dt)
            u0 = np.array([[v], [w]])

            def f(u, x=x, dt=dt):
                return m.predict_state(x, float(u[0, 0]), float(u[1, 0]), dt)

            numeric = numeric_jacobian(f, u0)
        else:
            analytic = m.dead_reckoning_jacobian(x, dt)

            def f(s, dt=dt):
                return m.predict_state(s, float(s[m.IV, 0]), float(s[m.IW, 0]), dt)

            numeric = numeric_jacobian(f, x)
        np.testing.assert_allclose(analytic, numeric, atol=1e-7)


@pytest.mark.parametrize("back_s", [0.0, 0.013, 0.06, -0.015])
def test_beacon_jacobian_matches_numeric(back_s):
    for lever in [(0.0, 0.0), (0.10, 0.05), (-0.2, 0.1)]:
        for x, *_ in random_states(10):
            analytic = m.beacon_jacobian(x, *lever, back_s)
            numeric = numeric_jacobian(lambda s, lever=lever: m.beacon_h(s, *lever, back_s), x)
            np.testing.assert_allclose(analytic, numeric, atol=1e-7)


def test_beacon_h_applies_lever_arm_and_moves_back_in_time():
    x = np.array([[1.0], [1.0], [math.pi / 2], [0.2], [0.0], [0.0], [1.0]])
    h = m.beacon_h(x, 0.1, 0.05, 0.0)
    np.testing.assert_allclose(h[:, 0], [1.0 - 0.05, 1.0 + 0.1], atol=1e-12)
    h = m.beacon_h(x, 0.0, 0.0, 0.06)
    np.testing.assert_allclose(h[:, 0], [1.0, 1.0 - 0.012], atol=1e-12)


def test_gyro_and_heading_models():
    for x, *_ in random_states(5):
        np.testing.assert_allclose(m.gyro_jacobian(x), numeric_jacobian(m.gyro_h, x), atol=1e-8)
        for back in (0.0, 0.015):
            np.testing.assert_allclose(
                m.heading_jacobian(x, back),
                numeric_jacobian(lambda s, back=back: m.heading_h(s, back), x), atol=1e-8)
        assert m.gyro_h(x)[0, 0] == pytest.approx(x[m.IW, 0] + x[m.IB, 0])


@pytest.mark.parametrize("a, expected", [
    (0.0, 0.0), (math.pi + 0.1, -math.pi + 0.1), (-math.pi - 0.1, math.pi - 0.1),
    (3 * math.pi + 0.2, -math.pi + 0.2), (-7.0, -7.0 + 2 * math.pi), (math.pi, -math.pi),
])
def test_wrap_angle(a, expected):
    assert m.wrap_angle(a) == pytest.approx(expected)
    assert -math.pi <= m.wrap_angle(a) < math.pi


def test_wrap_residual_across_the_seam():
    y = m.wrap_residual(np.array([[-math.pi + 0.002]]), np.array([[math.pi - 0.002]]))
    assert y.shape == (1, 1) and y[0, 0] == pytest.approx(0.004)
    y = m.wrap_residual(np.array([[math.pi - 0.002]]), np.array([[-math.pi + 0.002]]))
    assert y[0, 0] == pytest.approx(-0.004)
