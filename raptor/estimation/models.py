"""The skid-steer motion model and the measurement models of the pose EKF, with their Jacobians.

State vector (column, shape (7, 1)), indices in :data:`IX` … :data:`IK`::

    [x_m, y_m, yaw_rad, v_m_s, omega_rad_s, gyro_bias_rad_s, odometry_scale]

``odometry_scale`` is ground travel per encoder-measured travel (≈ 1 − rolling slip, times the
error of ``metres_per_count``): slip is systematic, so it is estimated, not only tolerated.

Prediction covers one encoder interval of length ``dt``. Its control input is the interval's
mean forward speed and yaw rate from the skid-steer model (:func:`skid_steer_speeds`), so ``v``
and ``omega`` are *set* by the control (plus noise whose size reflects quantisation and slip);
``yaw`` integrates the interval's ``omega``; the position integrates ``v`` along the mid-interval
heading. Because the noise enters through ``v`` and ``omega`` (see :func:`noise_jacobian`), the
prediction correlates ``omega`` with ``yaw`` and the position: a gyro reading at the end of the
interval then corrects the interval's heading change, and the gyro bias is learned where the
wheels are trustworthy (straight driving, standing still).

All functions are pure and work on plain floats / numpy arrays so tests can compare the analytic
Jacobians with numeric ones.
"""

from __future__ import annotations

import math

import numpy as np

IX, IY, IYAW, IV, IW, IB, IK = range(7)
DIM_X = 7


def wrap_angle(a_rad: float) -> float:
    """``a_rad`` wrapped to [-π, π)."""
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi


def wrap_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Residual of two 1-element angle columns, wrapped (filterpy's ``residual=`` hook)."""
    return np.array([[wrap_angle(float(a[0, 0]) - float(b[0, 0]))]])


def skid_steer_speeds(
    delta_counts: tuple[int, int, int, int],
    dt_s: float,
    metres_per_count: float,
    effective_track_m: float,
) -> tuple[float, float]:
    """Mean forward speed and yaw rate over an interval from the four encoder count changes.

    ``delta_counts`` is (front-left, front-right, back-left, back-right), forward positive. Each
    side's travel is the mean of its two wheels; a skid-steer base turns as if its track were
    ``effective_track_m`` wide (wider than the geometric track because the wheels scrub).
    """
    fl, fr, bl, br = delta_counts
    left_m = 0.5 * (fl + bl) * metres_per_count
    right_m = 0.5 * (fr + br) * metres_per_count
    return 0.5 * (left_m + right_m) / dt_s, (right_m - left_m) / (effective_track_m * dt_s)


def predict_state(x: np.ndarray, v_m_s: float, omega_rad_s: float, dt_s: float) -> np.ndarray:
    """State after one interval driven by the control (``v_m_s``, ``omega_rad_s``)."""
    yaw = float(x[IYAW, 0])
    heading = yaw + 0.5 * omega_rad_s * dt_s
    out = x.copy()
    out[IX, 0] += v_m_s * dt_s * math.cos(heading)
    out[IY, 0] += v_m_s * dt_s * math.sin(heading)
    out[IYAW, 0] = wrap_angle(yaw + omega_rad_s * dt_s)
    out[IV, 0] = v_m_s
    out[IW, 0] = omega_rad_s
    return out


_EYE = np.eye(DIM_X)


def predict_jacobian(x: np.ndarray, v_m_s: float, omega_rad_s: float, dt_s: float) -> np.ndarray:
    """∂ predict_state / ∂ x (``v`` and ``omega`` rows are zero: the control replaces them)."""
    heading = float(x[IYAW, 0]) + 0.5 * omega_rad_s * dt_s
    f = _EYE.copy()  # np.eye builds it in Python: a copy is several times cheaper
    f[IX, IYAW] = -v_m_s * dt_s * math.sin(heading)
    f[IY, IYAW] = v_m_s * dt_s * math.cos(heading)
    f[IV, IV] = 0.0
    f[IW, IW] = 0.0
    return f


def noise_jacobian(x: np.ndarray, v_m_s: float, omega_rad_s: float, dt_s: float) -> np.ndarray:
    """∂ predict_state / ∂ (v_m_s, omega_rad_s): how control noise enters the state (6×2)."""
    heading = float(x[IYAW, 0]) + 0.5 * omega_rad_s * dt_s
    c, s = math.cos(heading), math.sin(heading)
    g = np.zeros((DIM_X, 2))
    g[IX, 0] = dt_s * c
    g[IY, 0] = dt_s * s
    g[IV, 0] = 1.0
    g[IX, 1] = -v_m_s * dt_s * s * 0.5 * dt_s
    g[IY, 1] = v_m_s * dt_s * c * 0.5 * dt_s
    g[IYAW, 1] = dt_s
    g[IW, 1] = 1.0
    return g


def wheel_predict_state(x: np.ndarray, v_enc_m_s: float, omega_rad_s: float,
                        dt_s: float) -> np.ndarray:
    """:func:`predict_state` with the encoder speed scaled by the state's odometry scale."""
    return predict_state(x, float(x[IK, 0]) * v_enc_m_s, omega_rad_s, dt_s)


def wheel_predict_jacobian(x: np.ndarray, v_enc_m_s: float, omega_rad_s: float,
                           dt_s: float, g: np.ndarray | None = None) -> np.ndarray:
    """∂ wheel_predict_state / ∂ x: :func:`predict_jacobian` plus the odometry-scale column.

    ``g``: :func:`noise_jacobian` at the scaled speed, if the caller has it already."""
    v = float(x[IK, 0]) * v_enc_m_s
    f = predict_jacobian(x, v, omega_rad_s, dt_s)
    if g is None:
        g = noise_jacobian(x, v, omega_rad_s, dt_s)
    f[:, IK] += g[:, 0] * v_enc_m_s
    return f


def beacon_h(x: np.ndarray, lever_x_m: float, lever_y_m: float, back_s: float) -> np.ndarray:
    """Beacon position (2×1) predicted from the state ``back_s`` seconds before the state's time.

    The beacon sits at (``lever_x_m``, ``lever_y_m``) in the robot frame. A fix taken ``back_s``
    before the interval's end is compared with the state moved back along the interval's constant
    (v, ω) — exact within one encoder interval, and valid for small negative ``back_s`` too.
    """
    px, py, yaw, v, w = (float(x[i, 0]) for i in (IX, IY, IYAW, IV, IW))
    mid = yaw - 0.5 * w * back_s
    yaw_m = yaw - w * back_s
    c, s = math.cos(yaw_m), math.sin(yaw_m)
    return np.array([
        [px - v * back_s * math.cos(mid) + lever_x_m * c - lever_y_m * s],
        [py - v * back_s * math.sin(mid) + lever_x_m * s + lever_y_m * c],
    ])


def centre_from_beacon(beacon_x_m: float, beacon_y_m: float, yaw_rad: float,
                       lever_x_m: float, lever_y_m: float) -> tuple[float, float]:
    """The robot's centre under a beacon fix at heading ``yaw_rad``: the inverse of the lever
    arm of :func:`beacon_h` (standing still). A fix gives no heading, so the caller says which."""
    x = beacon_x_m - (math.cos(yaw_rad) * lever_x_m - math.sin(yaw_rad) * lever_y_m)
    y = beacon_y_m - (math.sin(yaw_rad) * lever_x_m + math.cos(yaw_rad) * lever_y_m)
    return x, y


def beacon_of_centre(x_m: float, y_m: float, yaw_rad: float,
                     lever_x_m: float, lever_y_m: float) -> tuple[float, float]:
    """Where the beacon antenna is when the centre is at (``x_m``, ``y_m``), heading
    ``yaw_rad`` (standing still)."""
    return (x_m + math.cos(yaw_rad) * lever_x_m - math.sin(yaw_rad) * lever_y_m,
            y_m + math.sin(yaw_rad) * lever_x_m + math.cos(yaw_rad) * lever_y_m)


def beacon_jacobian(x: np.ndarray, lever_x_m: float, lever_y_m: float, back_s: float) -> np.ndarray:
    """∂ beacon_h / ∂ x (2×6)."""
    yaw, v, w = (float(x[i, 0]) for i in (IYAW, IV, IW))
    mid = yaw - 0.5 * w * back_s
    yaw_m = yaw - w * back_s
    cm, sm = math.cos(mid), math.sin(mid)
    c, s = math.cos(yaw_m), math.sin(yaw_m)
    lx_d = -lever_x_m * s - lever_y_m * c
    ly_d = lever_x_m * c - lever_y_m * s
    h = np.zeros((2, DIM_X))
    h[0, IX] = 1.0
    h[1, IY] = 1.0
    h[0, IYAW] = v * back_s * sm + lx_d
    h[1, IYAW] = -v * back_s * cm + ly_d
    h[0, IV] = -back_s * cm
    h[1, IV] = -back_s * sm
    h[0, IW] = -v * back_s * sm * 0.5 * back_s - lx_d * back_s
    h[1, IW] = v * back_s * cm * 0.5 * back_s - ly_d * back_s
    return h


_GYRO_H = np.zeros((1, DIM_X))
_GYRO_H[0, IW] = 1.0
_GYRO_H[0, IB] = 1.0


def gyro_h(x: np.ndarray) -> np.ndarray:
    """The gyro reads the yaw rate plus its bias (1×1)."""
    return np.array([[float(x[IW, 0]) + float(x[IB, 0])]])


def gyro_jacobian(x: np.ndarray) -> np.ndarray:
    return _GYRO_H


def heading_h(x: np.ndarray, back_s: float = 0.0) -> np.ndarray:
    """Heading ``back_s`` seconds before the state's time (1×1, wrapped)."""
    return np.array([[wrap_angle(float(x[IYAW, 0]) - float(x[IW, 0]) * back_s)]])


def heading_jacobian(x: np.ndarray, back_s: float = 0.0) -> np.ndarray:
    h = np.zeros((1, DIM_X))
    h[0, IYAW] = 1.0
    h[0, IW] = -back_s
    return h


def dead_reckoning_jacobian(x: np.ndarray, dt_s: float,
                            g: np.ndarray | None = None) -> np.ndarray:
    """∂ predict_state / ∂ x when an interval has no encoder data and the control is the state's
    own (v, omega): the constant-velocity model. ``g``: :func:`noise_jacobian` at the state's
    own (v, omega) over ``dt_s``, if the caller has it already."""
    v, w = float(x[IV, 0]), float(x[IW, 0])
    f = predict_jacobian(x, v, w, dt_s)
    if g is None:
        g = noise_jacobian(x, v, w, dt_s)
    f[:, IV] += g[:, 0]
    f[:, IW] += g[:, 1]
    return f
