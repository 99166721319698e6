"""From a body command (v, ω) to QPPS set-points for the four motors, and encoder counts back.

Skid-steer kinematics: ``v_left = v − ω·track/2``, ``v_right = v + ω·track/2``. The command is
first limited — |v|, |ω| to their maxima, dv/dt and dω/dt to the acceleration limits (so a step
in the mission's command becomes a ramp) — then both wheel speeds are scaled down together when
one would exceed the wheel-speed limit, which keeps the curvature (the path) and gives up speed.
Wheel speed becomes QPPS through the wheel's circumference and the encoder's counts per wheel
revolution, with each channel's configured side and sign.

The mixer remembers the last command it let through; :meth:`Mixer.reset` forgets it (after the
motors were cut, the next ramp starts from rest).
"""

from __future__ import annotations

from dataclasses import dataclass

from raptor.config import GeometryConfig, LimitsConfig, RoboclawConfig, Side
from raptor.mission.controller import STILL, Command


@dataclass(frozen=True)
class WheelSpeeds:
    left_m_s: float
    right_m_s: float


def _clamp(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


class Mixer:
    def __init__(self, geometry: GeometryConfig, limits: LimitsConfig) -> None:
        self.geometry, self.limits = geometry, limits
        self.counts_per_m = geometry.counts_per_m
        self.last = STILL

    def reset(self) -> None:
        self.last = STILL

    def limit(self, cmd: Command, dt_s: float) -> Command:
        """Clamp speeds and ramp toward ``cmd`` within the acceleration limits."""
        lim = self.limits
        v = _clamp(cmd.v_m_s, lim.max_speed_m_s)
        w = _clamp(cmd.omega_rad_s, lim.max_omega_rad_s)
        v = self.last.v_m_s + _clamp(v - self.last.v_m_s, lim.max_accel_m_s2 * dt_s)
        w = self.last.omega_rad_s + _clamp(w - self.last.omega_rad_s, lim.max_alpha_rad_s2 * dt_s)
        wheels = self.wheels(Command(v, w))
        peak = max(abs(wheels.left_m_s), abs(wheels.right_m_s))
        if peak > lim.max_wheel_speed_m_s:
            scale = lim.max_wheel_speed_m_s / peak
            v, w = v * scale, w * scale
        self.last = Command(v, w)
        return self.last

    def wheels(self, cmd: Command) -> WheelSpeeds:
        half = cmd.omega_rad_s * self.geometry.track_m / 2.0
        return WheelSpeeds(cmd.v_m_s - half, cmd.v_m_s + half)

    def qpps(self, wheels: WheelSpeeds, rc: RoboclawConfig) -> tuple[int, int]:
        """(m1, m2) QPPS for one controller."""
        def one(side: Side, sign: int) -> int:
            speed = wheels.left_m_s if side is Side.LEFT else wheels.right_m_s
            return round(sign * speed * self.counts_per_m)

        return one(rc.m1.side, rc.m1.sign), one(rc.m2.side, rc.m2.sign)

    def accel_qpps2(self) -> int:
        """The controllers' own ramp in QPPS/s: a backstop 1.5 × above the steepest wheel
        acceleration :meth:`limit` lets through, so it never adds lag to the ramp."""
        lim = self.limits
        wheel_accel = lim.max_accel_m_s2 + lim.max_alpha_rad_s2 * self.geometry.track_m / 2.0
        return max(1, round(1.5 * wheel_accel * self.counts_per_m))

    def wheel_counts(self, rc: RoboclawConfig, m1_counts: int, m2_counts: int) -> \
            tuple[int, int]:
        """(left, right) counts of one controller, signed so that forward is positive."""
        by_side = {rc.m1.side: rc.m1.sign * m1_counts, rc.m2.side: rc.m2.sign * m2_counts}
        return by_side[Side.LEFT], by_side[Side.RIGHT]
