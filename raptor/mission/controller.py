"""Controllers that turn the pose estimate into a body command (v, ω).

Pure functions of the pose and the target, no state: the mission machine owns progress and the
mixer owns acceleration limits, so a controller can be evaluated at any tick (or in a test)
without history.

* :func:`follow_line` holds a straight segment: a Stanley-style law — the heading it steers to
  is the line's heading minus ``atan(k_ct · e / (v + v_soft))`` (e: cross-track error, left of
  the line positive), and ω is proportional to the error to that heading. Speed slows with the
  remaining distance so the robot arrives at the end without overshooting
  (``v ≤ sqrt(2 · a · remaining)``), and with the heading error (``cos``), never below
  ``min_speed_m_s`` until the end is reached.
* :func:`turn_in_place` rotates to an absolute heading the shorter way round, with the same
  "arrive without overshoot" bound on ω (``ω ≤ sqrt(2 · α · |error|)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from raptor.config import ControlConfig, LimitsConfig

#: a segment counts as reached when less than this remains along it
ARRIVE_M = 0.01


@dataclass(frozen=True)
class Command:
    """A body velocity command in the robot frame: forward speed and yaw rate (CCW)."""

    v_m_s: float
    omega_rad_s: float


STILL = Command(0.0, 0.0)


def wrap_angle(a_rad: float) -> float:
    """The angle in [-π, π)."""
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class LineError:
    """Where the robot is relative to the directed segment from → to."""

    along_m: float  # distance along the segment from its start (negative: behind it)
    cross_track_m: float  # signed distance from the line, left of it positive
    heading_error_rad: float  # robot yaw minus the line's heading, wrapped
    length_m: float

    @property
    def remaining_m(self) -> float:
        return self.length_m - self.along_m


def line_error(from_m: tuple[float, float], to_m: tuple[float, float],
               x_m: float, y_m: float, yaw_rad: float) -> LineError:
    dx, dy = to_m[0] - from_m[0], to_m[1] - from_m[1]
    length = math.hypot(dx, dy)
    if length == 0.0:
        return LineError(0.0, 0.0, 0.0, 0.0)
    ux, uy = dx / length, dy / length
    rx, ry = x_m - from_m[0], y_m - from_m[1]
    return LineError(
        along_m=rx * ux + ry * uy,
        cross_track_m=ux * ry - uy * rx,
        heading_error_rad=wrap_angle(yaw_rad - math.atan2(dy, dx)),
        length_m=length,
    )


def follow_line(err: LineError, speed_m_s: float, control: ControlConfig,
                limits: LimitsConfig) -> Command:
    """The command that holds the line and arrives at its end; see the module docstring."""
    remaining = max(err.remaining_m, 0.0)
    v = min(speed_m_s, limits.max_speed_m_s, math.sqrt(2.0 * limits.max_accel_m_s2 * remaining))
    v *= max(math.cos(err.heading_error_rad), 0.0)
    if remaining > ARRIVE_M:
        v = max(v, min(control.min_speed_m_s, speed_m_s))
    steer = -math.atan2(control.cross_track_gain * err.cross_track_m,
                        abs(v) + control.cross_track_softening_m_s)
    omega = control.heading_gain * wrap_angle(steer - err.heading_error_rad)
    omega = max(-limits.max_omega_rad_s, min(limits.max_omega_rad_s, omega))
    return Command(v, omega)


def heading_error(yaw_rad: float, target_rad: float) -> float:
    """target − yaw, the shorter way round."""
    return wrap_angle(target_rad - yaw_rad)


def turn_in_place(yaw_rad: float, target_rad: float, control: ControlConfig,
                  limits: LimitsConfig, direction: int = 0) -> Command:
    """Zero forward speed and ω toward ``target_rad``; STILL once within tolerance.
    ``direction`` (+1 counter-clockwise, −1 clockwise, 0 the shorter way from here) is the way
    the plan turns: a turn of nearly π would otherwise go whichever way the heading's noise
    makes shorter, and the camera would sweep the other side of the robot than planned. Within
    π/2 of the target it turns the shorter way (it corrects an overshoot)."""
    err = heading_error(yaw_rad, target_rad)
    if direction and err * direction < 0 and abs(err) > math.pi / 2:
        err += math.copysign(2.0 * math.pi, direction)
    if abs(err) <= control.heading_tolerance_rad:
        return STILL
    magnitude = min(control.turn_gain * abs(err), limits.max_omega_rad_s,
                    math.sqrt(2.0 * limits.max_alpha_rad_s2 * abs(err)))
    magnitude = max(magnitude, control.turn_min_omega_rad_s)
    return Command(0.0, math.copysign(magnitude, err))
