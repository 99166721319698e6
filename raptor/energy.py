"""Time and energy of a plan, from the limits the robot drives with and a skid-steer model.

Why: mission time and battery energy are objectives of the planner (issue 14 §3) and checks of
the robot (issue 15 §4) — a plan is flown as it is predicted only if the prediction uses the
runtime's own motion laws. So the time of each motion is that of the laws the mission drives:

* a straight (``raptor.mission.controller.follow_line`` + the mixer's ramp): speed ramps up at
  ``accel_m_s2`` to the row (or transition) speed, and down along ``v = sqrt(2·a·remaining)``;
  the segment is complete ``arrive_m`` before its end (the robot coasts that last bit while the
  next motion starts). Time ``d/v + v/a − sqrt(2·arrive/a)`` (or ``2·sqrt(d/a) − sqrt(2·arrive/a)``
  when the speed is never reached).
* an in-place turn (``turn_in_place`` + the ramp): ``ω = max(ω_min, min(k·e, ω_max,
  sqrt(2·α·e)))`` for the remaining error e, ramped up at α, until e ≤ the heading tolerance —
  integrated at the control rate, tick by tick, as the robot runs it (a table over the angle,
  interpolated, so :func:`turn_cost` is vectorised). The body turns ``track_slip_factor``
  (the estimator's effective / geometric track) slower than the wheels command: skid-steer
  scrub, which the heading loop makes up by turning longer.
* a gap between where a motion ends and the next begins is turned to and driven (as the mission
  machine's *aligning* does) when it is more than the position tolerance.

Energy (the reference skid-steer model, first order, at the battery): a straight costs
``C_rr·m·g/η`` per metre (rolling resistance), an in-place turn ``m·g·(μ_lat·a + C_rr·c)/η`` per
radian (each wheel's contact slides sideways at ω·a and rolls at ω·c), and the electronics draw
``P0`` all the time, so every second of a motion costs ``P0`` joules; ``settle_s`` per motion
(an :class:`EnergyModel` parameter: it is fitted with the others) adds the plant's lag beyond
the laws (its time and P0·settle_s). Kinetic energy (½mv² ≈ 0.02 J)
is neglected. The parameters are *assumptions until fitted on the robot*: mass 1.2 kg,
C_rr 0.03, μ_lat 0.6, a 0.12 m, c 0.15 m, η 0.5, P0 5 W — straights 25.7 J/m and turns
6.8 J/rad at the steady row speed (0.2 m/s) and yaw rate (1 rad/s). They live in the robot
configuration's ``[energy]`` table (:func:`raptor.config.load_config`), so fitted values replace
the defaults.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from raptor.energy_model import EnergyModel, _positive
from raptor.plan import MotionRole, Plan, Rotate, Straight

if TYPE_CHECKING:
    from raptor.config import Config

#: turn table resolution (rad); interpolation error is far below one control tick
_TABLE_STEP_RAD = 0.002
_ANGLE_EPS = 1e-9


@dataclass(frozen=True)
class MotionLimits:
    """What the mission drives with (defaults: ``systemd/raptor.toml``). Build it from a
    runtime config with :meth:`from_config` so a plan's time is that robot's."""

    rate_hz: float = 50.0
    row_speed_m_s: float = 0.2
    transition_speed_m_s: float = 0.2
    accel_m_s2: float = 0.5
    yaw_rate_rad_s: float = 1.0
    yaw_accel_rad_s2: float = 3.0
    turn_gain_1_s: float = 2.5
    turn_min_yaw_rate_rad_s: float = 0.1
    heading_tolerance_rad: float = 0.02
    position_tolerance_m: float = 0.05
    arrive_m: float = 0.01
    track_slip_factor: float = 1.25

    # track_slip_factor: effective / geometric track (``[estimator]``): skid-steer scrub makes
    # the body turn this much slower than the wheels command; the heading loop closes on the
    # estimate, so a turn lasts that much longer. A skid-steer never turns at 1.0 (its wheels
    # slide sideways); 1.25 is the default config's and the simulator's plant's (a 90° turn
    # takes 3.00 s, not the 2.44 s of 1.0: measured 2.96–3.04 s in the B1 demo)

    def __post_init__(self) -> None:
        _positive(self, ("rate_hz", "row_speed_m_s", "transition_speed_m_s", "accel_m_s2",
                         "yaw_rate_rad_s", "yaw_accel_rad_s2", "turn_gain_1_s",
                         "heading_tolerance_rad", "turn_min_yaw_rate_rad_s",
                         "position_tolerance_m", "arrive_m", "track_slip_factor"),
                  allow_zero=("turn_min_yaw_rate_rad_s", "position_tolerance_m", "arrive_m"))

    @classmethod
    def from_config(cls, cfg: Config) -> MotionLimits:
        """The limits of a runtime config: speeds capped by ``max_speed_m_s`` and the wheel
        speed limit (the mixer scales v and ω down together above it), the controller's
        arrival distance and the estimator's ``track_slip_factor``."""
        from raptor.mission.controller import ARRIVE_M

        lim, ctl = cfg.limits, cfg.control
        half_track = cfg.geometry.track_m / 2.0
        v_cap = min(lim.max_speed_m_s, lim.max_wheel_speed_m_s)
        return cls(
            rate_hz=ctl.rate_hz,
            row_speed_m_s=min(ctl.row_speed_m_s, v_cap),
            transition_speed_m_s=min(ctl.transition_speed_m_s, v_cap),
            accel_m_s2=lim.max_accel_m_s2,
            yaw_rate_rad_s=min(lim.max_omega_rad_s, lim.max_wheel_speed_m_s / half_track),
            yaw_accel_rad_s2=lim.max_alpha_rad_s2,
            turn_gain_1_s=ctl.turn_gain,
            turn_min_yaw_rate_rad_s=ctl.turn_min_omega_rad_s,
            heading_tolerance_rad=ctl.heading_tolerance_rad,
            position_tolerance_m=ctl.position_tolerance_m,
            arrive_m=ARRIVE_M,
            track_slip_factor=float(cfg.estimator.track_slip_factor),
        )


# --- the motion laws ---------------------------------------------------------------------------


def straight_time(d_m: np.ndarray | float, speed_m_s: float, limits: MotionLimits
                  ) -> np.ndarray:
    """Seconds a straight of ``d_m`` takes at ``speed_m_s`` (vectorised over ``d_m``)."""
    d = np.asarray(d_m, dtype=float)
    v, a, eps = speed_m_s, limits.accel_m_s2, limits.arrive_m
    tail = math.sqrt(2.0 * eps / a)
    trapezoid = d / v + v / a - tail
    triangle = 2.0 * np.sqrt(np.maximum(d, 0.0) / a) - tail
    t = np.where(d >= v * v / a, trapezoid, triangle)
    return np.where(d > eps, t, 0.0)


@functools.lru_cache(maxsize=16)
def _turn_table(limits: MotionLimits) -> tuple[np.ndarray, np.ndarray]:
    """Turn time over a grid of angles in [0, π], by running the turn law tick by tick."""
    theta = np.arange(0.0, math.pi + _TABLE_STEP_RAD, _TABLE_STEP_RAD)
    dt = 1.0 / limits.rate_hz
    k, w_max, alpha = limits.turn_gain_1_s, limits.yaw_rate_rad_s, limits.yaw_accel_rad_s2
    w_min, tol = limits.turn_min_yaw_rate_rad_s, limits.heading_tolerance_rad
    err = theta.copy()
    omega = np.zeros_like(theta)
    ticks = np.zeros_like(theta)
    active = err > tol
    while active.any():
        e = err[active]
        cmd = np.maximum(np.minimum(np.minimum(k * e, w_max), np.sqrt(2.0 * alpha * e)), w_min)
        w = omega[active] + np.clip(cmd - omega[active], -alpha * dt, alpha * dt)
        omega[active] = w
        err[active] = e - w / limits.track_slip_factor * dt   # past zero: |e| ≤ tol ends it
        ticks[active] += 1
        active = np.abs(err) > tol
        if ticks.max() > 1e6:
            raise ValueError("turn law does not converge with these limits")
    return theta, ticks * dt


def turn_time(theta_rad: np.ndarray | float, limits: MotionLimits) -> np.ndarray:
    """Seconds an in-place turn by ``|theta_rad|`` (≤ π) takes (vectorised)."""
    th = np.abs(np.asarray(theta_rad, dtype=float))
    grid, times = _turn_table(limits)
    t = np.interp(th, grid, times)
    return np.where(th > limits.heading_tolerance_rad, t, 0.0)


def straight_cost(d_m: np.ndarray | float, limits: MotionLimits = MotionLimits(),
                  model: EnergyModel = EnergyModel(), speed_m_s: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(time_s, energy_j) of straights of ``d_m`` (row speed unless ``speed_m_s``)."""
    d = np.asarray(d_m, dtype=float)
    t = straight_time(d, limits.row_speed_m_s if speed_m_s is None else speed_m_s, limits)
    t = np.where(t > 0, t + model.settle_s, 0.0)
    return t, model.straight_j_per_m * np.where(t > 0, d, 0.0) + model.p0_w * t


def turn_cost(theta_rad: np.ndarray | float, limits: MotionLimits = MotionLimits(),
              model: EnergyModel = EnergyModel()) -> tuple[np.ndarray, np.ndarray]:
    """(time_s, energy_j) of in-place turns by ``theta_rad`` (the shorter way, ≤ π)."""
    th = np.abs(np.asarray(theta_rad, dtype=float))
    t = turn_time(th, limits)
    t = np.where(t > 0, t + model.settle_s, 0.0)
    return t, model.turn_j_per_rad * np.where(t > 0, th, 0.0) + model.p0_w * t


# --- a plan -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class MotionCost:
    """One plan motion's share (with the turn and drive the robot makes to reach it)."""

    index: int
    role: MotionRole
    time_s: float
    energy_j: float
    length_m: float
    turn_rad: float


@dataclass(frozen=True)
class Prediction:
    time_s: float
    energy_j: float
    motions: tuple[MotionCost, ...] = field(repr=False)

    @property
    def energy_wh(self) -> float:
        return self.energy_j / 3600.0

    @property
    def path_m(self) -> float:
        return sum(m.length_m for m in self.motions)

    @property
    def turn_rad(self) -> float:
        return sum(m.turn_rad for m in self.motions)

    def by_role(self) -> dict[MotionRole, tuple[float, float]]:
        """(time_s, energy_j) summed per role."""
        out: dict[MotionRole, tuple[float, float]] = {}
        for m in self.motions:
            t, e = out.get(m.role, (0.0, 0.0))
            out[m.role] = (t + m.time_s, e + m.energy_j)
        return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _steps(plan: Plan, limits: MotionLimits
           ) -> list[tuple[list[float], list[tuple[float, float]]]]:
    """Per plan motion, the turns (rad) and drives (length, speed) the mission makes for it:
    the turn to and drive over a gap beyond the position tolerance (the machine's aligning),
    the turn onto a straight's heading, the straight, a rotation's turn."""
    x, y, h = plan.start.x_m, plan.start.y_m, plan.start.yaw_rad
    out: list[tuple[list[float], list[tuple[float, float]]]] = []
    for m in plan.motions:
        turns: list[float] = []
        drives: list[tuple[float, float]] = []
        p = m.at_m if isinstance(m, Rotate) else m.from_m
        gap = math.dist((x, y), p)
        if gap > limits.position_tolerance_m:
            bearing = math.atan2(p[1] - y, p[0] - x)
            turns.append(_wrap(bearing - h))
            drives.append((gap, limits.transition_speed_m_s))
            h = bearing
        x, y = p
        if isinstance(m, Rotate):
            turns.append(_wrap(m.heading_rad - h))
            h = m.heading_rad
        else:
            assert isinstance(m, Straight)
            if m.length_m > _ANGLE_EPS:
                turns.append(_wrap(m.heading_rad - h))
                h = m.heading_rad
            speed = (limits.row_speed_m_s if m.role is MotionRole.ROW
                     else limits.transition_speed_m_s)
            drives.append((m.length_m, speed))
            x, y = m.to_m
        out.append((turns, drives))
    return out


def predict(plan: Plan, limits: MotionLimits = MotionLimits(),
            model: EnergyModel = EnergyModel()) -> Prediction:
    """The plan's time and energy as the mission drives it, motion by motion."""
    costs: list[MotionCost] = []
    for i, (m, (turns, drives)) in enumerate(zip(plan.motions, _steps(plan, limits),
                                                 strict=True)):
        t_turn, e_turn = turn_cost(np.array(turns), limits, model)
        t_s, e_j = float(t_turn.sum()), float(e_turn.sum())
        for d, v in drives:
            t, e = straight_cost(d, limits, model, speed_m_s=v)
            t_s += float(t)
            e_j += float(e)
        turned = float(sum(abs(t) for t in turns if abs(t) > limits.heading_tolerance_rad))
        costs.append(MotionCost(i, m.role, t_s, e_j, sum(d for d, _ in drives), turned))
    return Prediction(sum(c.time_s for c in costs), sum(c.energy_j for c in costs),
                      tuple(costs))


# --- lower bounds --------------------------------------------------------------------------------


@dataclass(frozen=True)
class LowerBound:
    """What any plan of straights and in-place turns needs to see an area (reference §3)."""

    path_m: float        # the tube bound on the path
    energy_j: float      # the least energy over (path, turning) under both bounds
    turn_rad: float      # the turning of that least-energy point


def lower_bound(area_m2: float, footprint_area_m2: float, footprint_width_m: float,
                reach_m: float, pieces: int = 1, limits: MotionLimits = MotionLimits(),
                model: EnergyModel = EnergyModel()) -> LowerBound:
    """Bounds for seeing ``area_m2`` with a footprint of area A_F, widest extent w across the
    row and farthest point r_max (``reach_m``) from the rotation centre, on ``pieces``
    connected admissible pieces.

    Everything seen lies within r_max of the path: ``L ≥ (A − k·π·r_max²) / (2·r_max)``. A
    straight sweeps at most w per metre and a turn ½·r_max² per radian: ``A − A_F ≤ w·L +
    ½·r_max²·Θ``. The energy bound is the least ``e_L·L + e_Θ·Θ`` under both (a two-variable
    LP, solved at its vertices), with e_L, e_Θ the steady costs per metre at the row speed and
    per radian at the yaw rate (ramps only add)."""
    if min(area_m2, footprint_width_m, reach_m) <= 0 or footprint_area_m2 < 0 or pieces < 1:
        raise ValueError("lower_bound: areas, width and reach must be positive, pieces ≥ 1")
    tube = max(0.0, (area_m2 - pieces * math.pi * reach_m ** 2) / (2.0 * reach_m))
    need = max(0.0, area_m2 - footprint_area_m2)
    per_rad = 0.5 * reach_m ** 2
    e_len = model.straight_j_per_m + model.p0_w / limits.row_speed_m_s
    yaw_rate = limits.yaw_rate_rad_s / limits.track_slip_factor
    e_rad = model.turn_j_per_rad + model.p0_w / yaw_rate
    vertices = [(tube, max(0.0, need - footprint_width_m * tube) / per_rad),
                (max(tube, need / footprint_width_m), 0.0)]
    length, theta = min(vertices, key=lambda lt: e_len * lt[0] + e_rad * lt[1])
    return LowerBound(tube, e_len * length + e_rad * theta, theta)
