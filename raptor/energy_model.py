"""The skid-steer energy model's parameters: a settings model of its own (the robot config's
``[energy]`` table reads it), below :mod:`raptor.energy`, which computes with it and with the
mission's motion laws. Defaults are the reference's assumptions until fitted on the robot
(``raptor energy fit``)."""

from __future__ import annotations

import math
from dataclasses import dataclass


def _positive(obj: object, names: tuple[str, ...], allow_zero: tuple[str, ...] = ()) -> None:
    for name in names:
        value = getattr(obj, name)
        ok = value >= 0 if name in allow_zero else value > 0
        if not (math.isfinite(value) and ok):
            raise ValueError(f"{name} must be {'≥' if name in allow_zero else '>'} 0, "
                             f"got {value!r}")


@dataclass(frozen=True)
class EnergyModel:
    """The skid-steer energy model's parameters (defaults: the reference's assumptions)."""

    mass_kg: float = 1.2
    c_rr: float = 0.03           # rolling resistance coefficient
    mu_lat: float = 0.6          # lateral (sliding) friction coefficient of the wheels
    a_m: float = 0.12            # rotation centre to axle, along the body
    c_m: float = 0.15            # half track
    efficiency: float = 0.5      # battery to wheel (motors, gears, H-bridges)
    p0_w: float = 5.0            # constant draw: Pi, beacon, camera, controllers' logic
    g_m_s2: float = 9.81
    settle_s: float = 0.0        # per motion: the plant's lag beyond the motion laws (a time,
                                 # fitted with the rest from recorded missions)

    def __post_init__(self) -> None:
        _positive(self, ("mass_kg", "efficiency", "g_m_s2"))
        _positive(self, ("c_rr", "mu_lat", "a_m", "c_m", "p0_w", "settle_s"),
                  allow_zero=("c_rr", "mu_lat", "a_m", "c_m", "p0_w", "settle_s"))
        if self.efficiency > 1:
            raise ValueError(f"efficiency must be ≤ 1, got {self.efficiency!r}")

    @property
    def straight_j_per_m(self) -> float:
        """Friction energy of driving a metre (speed-independent, Coulomb)."""
        return self.c_rr * self.mass_kg * self.g_m_s2 / self.efficiency

    @property
    def turn_j_per_rad(self) -> float:
        """Friction energy of turning a radian in place."""
        return (self.mass_kg * self.g_m_s2 * (self.mu_lat * self.a_m + self.c_rr * self.c_m)
                / self.efficiency)
