"""Local stand-in for ``raptor.energy`` (branch ``bed``) with the agreed signature.

Deleted when that branch is merged; until then the ceiling planner's time and energy come from
here: trapezoidal speed profiles (the runtime's speeds, accelerations and yaw rate from
``systemd/raptor.toml``), a settling time per motion, and the skid-steer energy model of
issue 14 (straights: rolling resistance; in-place turns: lateral wheel friction; the
electronics' constant draw over the whole time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raptor.plan import Plan, Rotate, Straight


@dataclass(frozen=True)
class MotionLimits:
    row_speed_m_s: float = 0.2
    transition_speed_m_s: float = 0.2
    accel_m_s2: float = 0.5
    yaw_rate_rad_s: float = 1.0
    yaw_accel_rad_s2: float = 3.0
    settle_s: float = 0.3


@dataclass(frozen=True)
class EnergyModel:
    mass_kg: float = 1.2
    c_rr: float = 0.03
    mu_lat: float = 0.6
    a_m: float = 0.12
    c_m: float = 0.15
    efficiency: float = 0.5
    p0_w: float = 5.0
    g: float = 9.81


@dataclass(frozen=True)
class MotionCost:
    index: int
    role: str
    time_s: float
    energy_j: float


@dataclass(frozen=True)
class Prediction:
    time_s: float
    energy_j: float
    motions: tuple[MotionCost, ...]


def _profile(d: np.ndarray, v: float, a: float) -> np.ndarray:
    d = np.abs(np.asarray(d, float))
    full = d >= v * v / a
    return np.where(full, d / v + v / a, 2.0 * np.sqrt(d / a))


def straight_cost(d_m: np.ndarray | float, limits: MotionLimits, model: EnergyModel,
                  speed_m_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(time s, energy J) of straights of length ``d_m`` (vectorised)."""
    v = speed_m_s or limits.row_speed_m_s
    t = _profile(d_m, v, limits.accel_m_s2) + limits.settle_s
    e = model.c_rr * model.mass_kg * model.g / model.efficiency * np.abs(d_m) + model.p0_w * t
    return t, e


def turn_cost(theta_rad: np.ndarray | float, limits: MotionLimits,
              model: EnergyModel) -> tuple[np.ndarray, np.ndarray]:
    """(time s, energy J) of in-place turns by ``theta_rad`` (vectorised)."""
    th = np.abs(np.asarray(theta_rad, float))
    t = _profile(th, limits.yaw_rate_rad_s, limits.yaw_accel_rad_s2) + limits.settle_s
    k = model.mass_kg * model.g * (model.mu_lat * model.a_m + model.c_rr * model.c_m)
    e = k / model.efficiency * th + model.p0_w * t
    return t, e


def predict(plan: Plan, limits: MotionLimits, model: EnergyModel) -> Prediction:
    """Time and energy of every motion of ``plan`` (rotations the shorter way round; a
    straight not along the current heading pays the turn onto it)."""
    h = plan.start.yaw_rad
    out = []
    for i, m in enumerate(plan.motions):
        if isinstance(m, Rotate):
            delta = (m.heading_rad - h + math.pi) % (2 * math.pi) - math.pi
            t, e = turn_cost(delta, limits, model)
            h = m.heading_rad
            out.append(MotionCost(i, "turn", float(t), float(e)))
        elif isinstance(m, Straight):
            tt, ee = 0.0, 0.0
            if m.length_m > 1e-9:
                delta = (m.heading_rad - h + math.pi) % (2 * math.pi) - math.pi
                if abs(delta) > 1e-6:
                    t, e = turn_cost(delta, limits, model)
                    tt, ee = float(t), float(e)
                h = m.heading_rad
            v = limits.row_speed_m_s if m.row is not None else limits.transition_speed_m_s
            t, e = straight_cost(m.length_m, limits, model, v)
            out.append(MotionCost(i, "row" if m.row is not None else "transition",
                                  tt + float(t), ee + float(e)))
    return Prediction(sum(c.time_s for c in out), sum(c.energy_j for c in out), tuple(out))
