"""The robot body's plan-view geometry: one source of truth for the planner, the runtime and the
simulator — :class:`BodyGeometry` (the 390 × 350 mm rectangle about the rotation centre, its
turning radius 0.262 m = the half-diagonal), :data:`DEFAULT_CLEARANCE_M` (30 mm, the true
model's ``TrueConfig.clearance_m``) and :data:`DEFAULT_TRACKING_M` (±2 cm, its tracking margin).

It imports nothing of Raptor's, so the bed format (which checks that a body fits) and the
exact checks of :mod:`raptor.geofence` both build on it without importing each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: clearance the body keeps from everything forbidden (``TrueConfig.clearance_m``)
DEFAULT_CLEARANCE_M = 0.03
#: how far off its line the robot may track a row (``TrueConfig.tracking_m``)
DEFAULT_TRACKING_M = 0.02


@dataclass(frozen=True)
class BodyGeometry:
    """The body's outline in the robot frame (X forward, Y left, origin the rotation centre):
    a rectangle from ``-back_m`` to ``front_m`` along X and ±``half_width_m`` across."""

    front_m: float = 0.195
    back_m: float = 0.195
    half_width_m: float = 0.175

    def __post_init__(self) -> None:
        if not (self.front_m + self.back_m > 0 and self.half_width_m > 0
                and self.front_m >= 0 and self.back_m >= 0):
            raise ValueError(f"body must have positive size, got {self}")

    @property
    def length_m(self) -> float:
        return self.front_m + self.back_m

    @property
    def width_m(self) -> float:
        return 2.0 * self.half_width_m

    @property
    def turn_radius_m(self) -> float:
        """Radius of the disc the body sweeps turning in place: its farthest corner."""
        return math.hypot(max(self.front_m, self.back_m), self.half_width_m)

    def corners(self) -> tuple[tuple[float, float], ...]:
        """Counter-clockwise corners in the robot frame."""
        f, b, w = self.front_m, -self.back_m, self.half_width_m
        return ((f, -w), (f, w), (b, w), (b, -w))


#: Raptor's body (``raptor.footprint.sweep.RobotBody``: 390 × 350 mm, centred)
DEFAULT_BODY = BodyGeometry()
