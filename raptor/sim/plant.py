"""The physical plant of the simulated robot: a skid-steer body on a false ceiling.

The plant is pure (no I/O, no clock): :meth:`SkidSteerPlant.step` advances it by ``dt_s`` given
the four wheel surface speeds that the simulated motor controllers produce. It models what makes
a real skid-steer robot's odometry wrong, what it bumps into and what it costs:

* **Skid-steer kinematics with slip.** Each side's ground speed is the mean of its two wheels. A
  skid-steer base turns about an instantaneous centre that lies further out than its wheel
  track, so the yaw rate is ``(v_r − v_l) / track_eff`` with
  ``track_eff = track × (1 + turn_slip)``; longitudinal slip (``rolling_slip``) shortens
  straight travel a little, and both get a small random part. Encoders count wheel rotation,
  not ground motion, so this is exactly what the EKF has to correct with the beacon.
* **The ceiling** (:class:`~raptor.sim.ceiling.Ceiling`, from a :class:`raptor.bed.Bed`). The
  body is a rectangle (default 390 × 350 mm). A step that would make it overlap a wall, an
  obstacle or a rod is not taken: the body slides along the contact instead (the component of
  the motion into it removed, no rotation) or, if that overlaps too, stays; the contact is
  counted once per episode (contacts with the same thing less than 0.25 s apart are one) and
  named (feature index and kind). A wheel that would enter a *step* (world only,
  :mod:`raptor.sim.unmapped`) stops the body where it is, no slide: the wheels spin. When a
  wheel's contact point
  goes over an opening (hatch, void) the robot **falls**: :attr:`SkidSteerPlant.fall` is set
  and the body never moves again.
* **What the wheels must push** (:attr:`SkidSteerPlant.wheel_forces_n`), the reference's
  first-order skid-steer load with equal wheel loads ``N = m·g/4``: rolling resistance
  ``C_rr·N`` against each wheel's rolling, and the lateral scrub of yawing — each contact point
  (at ``±wheel_offset_m`` from the rotation centre) slides sideways at ``ω·a`` against
  ``μ_lat·N``, a moment ``μ_lat·m·g·a`` the wheels overcome by pushing ``±μ_lat·m·g·a / (4c)``
  (c = half track). Coulomb friction is smoothed over 5 mm/s so it has no chatter at rest.
  The world feeds these to the motor models (whose efficiency turns them into current).
* **Battery** (:class:`~raptor.sim.battery.LipoBattery`): a 3S LiPo drawn by the motors'
  H-bridges plus the electronics' constant power.
* **IMU truth.** Yaw rate and body-frame acceleration of the last step, for the simulated IMU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon

from raptor.bed import Bed
from raptor.energy import EnergyModel
from raptor.geofence import DEFAULT_BODY
from raptor.sim.battery import BatteryConfig, LipoBattery
from raptor.sim.ceiling import BodyShape, Ceiling, Fall, Hit

__all__ = ["BatteryConfig", "BodyConfig", "PlantEvent", "PlantState", "SkidSteerPlant"]

#: the energy model's parameters are the simulated body's (one source of truth: a plan's
#: predicted energy and the simulator's measured one differ only by what the model leaves out)
_MODEL = EnergyModel()
#: the speed over which Coulomb friction is smoothed (tanh), m/s
FRICTION_SMOOTHING_M_S = 0.005
#: a contact within this time of the last one is the same collision (a body pressed against
#: something alternates between touching and sliding off it), s
CONTACT_EPISODE_S = 0.25


@dataclass(frozen=True)
class BodyConfig:
    """The simulated body: its size (default :data:`raptor.geofence.DEFAULT_BODY`, centred on
    the rotation centre), slip, and load — ``mass_kg``, ``c_rr``, ``mu_lat``,
    ``wheel_offset_m`` (a), ``motor_efficiency`` and ``track_m`` (2c) default to
    :class:`raptor.energy.EnergyModel`'s."""

    length_m: float = DEFAULT_BODY.length_m
    width_m: float = DEFAULT_BODY.width_m
    track_m: float = 2 * _MODEL.c_m
    turn_slip: float = 0.25
    rolling_slip: float = 0.01
    slip_noise: float = 0.02
    mass_kg: float = _MODEL.mass_kg
    wheel_offset_m: float = _MODEL.a_m
    c_rr: float = _MODEL.c_rr
    mu_lat: float = _MODEL.mu_lat
    motor_efficiency: float = _MODEL.efficiency

    def __post_init__(self) -> None:
        if self.mass_kg <= 0 or self.track_m <= 0 or self.wheel_offset_m < 0:
            raise ValueError("mass_kg and track_m must be > 0, wheel_offset_m >= 0")
        if self.c_rr < 0 or self.mu_lat < 0:
            raise ValueError("c_rr and mu_lat must be >= 0")
        if not 0 < self.motor_efficiency <= 1:
            raise ValueError(f"motor_efficiency must be in (0, 1], got {self.motor_efficiency}")
        if self.wheel_offset_m > self.length_m / 2 or self.track_m > self.width_m:
            raise ValueError("the wheels (wheel_offset_m, track_m) must lie within the body "
                             "(length_m, width_m)")

    @property
    def shape(self) -> BodyShape:
        return BodyShape(self.length_m, self.width_m, self.track_m, self.wheel_offset_m)


@dataclass(frozen=True)
class PlantEvent:
    """A contact (``what`` a :class:`Hit`) or a fall (a :class:`Fall`) at plant time ``t_s``
    with the body's pose then."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    what: Hit | Fall


@dataclass(frozen=True)
class PlantState:
    """The ground truth at one instant, in the bed frame."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    v_m_s: float
    omega_rad_s: float
    accel_x_m_s2: float
    accel_y_m_s2: float
    battery_v: float
    battery_soc: float
    in_contact: bool


class SkidSteerPlant:
    """Ground truth of the simulated robot; see the module docstring."""

    def __init__(self, bed: Bed, pose: tuple[float, float, float],
                 body: BodyConfig | None = None, battery: BatteryConfig | None = None,
                 seed: int = 0, steps: tuple[Polygon, ...] = ()) -> None:
        self.bed = bed
        self.body = body or BodyConfig()
        self.ceiling = Ceiling(bed, self.body.shape, steps)
        self.pack = LipoBattery(battery)
        self._rng = np.random.default_rng(seed)
        self.t_s = 0.0
        self.x_m, self.y_m, self.yaw_rad = pose
        self.v_m_s = 0.0
        self.omega_rad_s = 0.0
        self._accel = (0.0, 0.0)
        self.collisions = 0
        self.in_contact = False
        self.last_hit: Hit | None = None
        self._last_hit_t_s = -math.inf
        self.fall: Fall | None = None
        self.events: list[PlantEvent] = []
        self.wheel_forces_n = (0.0, 0.0, 0.0, 0.0)
        hit = self.ceiling.hit(*pose)
        where = hit or self.ceiling.fall(*pose)
        if where is not None:
            name = "the outline" if where.feature is None else f"feature {where.feature}"
            raise ValueError(f"start pose {pose} puts the body {'into' if hit else 'over'} "
                             f"{name} ({where.kind}) of bed {bed.name!r}: it is outside the "
                             f"free panels")

    @property
    def battery(self) -> BatteryConfig:
        return self.pack.config

    @property
    def battery_v(self) -> float:
        return self.pack.terminal_v

    @property
    def soc(self) -> float:
        return self.pack.soc

    @property
    def current_a(self) -> float:
        """The battery current of the last step (motors plus electronics)."""
        return self.pack.current_a

    def corners(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """The body's four corners in the bed frame, shape (4, 2)."""
        return self.body.shape.corners(x_m, y_m, yaw_rad)

    def step(self, dt_s: float, wheel_speeds_m_s: tuple[float, float, float, float],
             motor_current_a: float = 0.0) -> bool:
        """Advance by ``dt_s`` with wheel surface speeds (front-left, front-right, back-left,
        back-right, forward positive) and the motors' battery-side current. Returns False when
        a contact refused (part of) the motion, or the robot has fallen."""
        self.t_s += dt_s
        self.pack.step(dt_s, motor_current_a)
        if self.fall is not None:
            self.wheel_forces_n = (0.0, 0.0, 0.0, 0.0)
            return False
        fl, fr, bl, br = wheel_speeds_m_s
        v_left, v_right = (fl + bl) / 2, (fr + br) / 2
        body = self.body
        noise = self._rng.normal(0.0, body.slip_noise, 2) if body.slip_noise else (0.0, 0.0)
        v = (v_left + v_right) / 2 * (1 - body.rolling_slip) * (1 + 0.1 * noise[0])
        omega = (v_right - v_left) / (body.track_m * (1 + body.turn_slip * (1 + noise[1])))
        yaw_mid = self.yaw_rad + omega * dt_s / 2
        nx = self.x_m + v * math.cos(yaw_mid) * dt_s
        ny = self.y_m + v * math.sin(yaw_mid) * dt_s
        nyaw = math.remainder(self.yaw_rad + omega * dt_s, math.tau)
        hit = self.ceiling.hit(nx, ny, nyaw)
        if hit is None:
            self._accel = ((v - self.v_m_s) / dt_s if dt_s > 0 else 0.0, v * omega)
            self.x_m, self.y_m, self.yaw_rad = nx, ny, nyaw
            self.v_m_s, self.omega_rad_s = v, omega
        else:
            self._contact(hit, nx - self.x_m, ny - self.y_m, dt_s)
        self.in_contact = hit is not None
        self.fall = self.ceiling.fall(self.x_m, self.y_m, self.yaw_rad)
        if self.fall is not None:
            self.v_m_s = self.omega_rad_s = 0.0
            self.events.append(PlantEvent(self.t_s, self.x_m, self.y_m, self.yaw_rad, self.fall))
        self.wheel_forces_n = self._wheel_forces(wheel_speeds_m_s, self.omega_rad_s)
        return hit is None and self.fall is None

    def _contact(self, hit: Hit, dx_m: float, dy_m: float, dt_s: float) -> None:
        """Slide along what ``hit`` names (no rotation), or stay; count a new contact."""
        last = self.last_hit
        if self.t_s - self._last_hit_t_s > CONTACT_EPISODE_S or last is None or (
                hit.feature, hit.kind) != (last.feature, last.kind):
            self.collisions += 1
            self.events.append(PlantEvent(self.t_s, self.x_m, self.y_m, self.yaw_rad, hit))
        self.last_hit, self._last_hit_t_s = hit, self.t_s
        if hit.kind == "step":   # the wheels spin at the edge: no slide, no motion
            self._accel = (-self.v_m_s / dt_s if dt_s > 0 else 0.0, 0.0)
            self.v_m_s = self.omega_rad_s = 0.0
            return
        n = self.ceiling.contact_normal(self.x_m, self.y_m, self.yaw_rad, hit)
        d = np.array([dx_m, dy_m])
        slide = d - min(0.0, float(d @ n)) * n
        sx, sy = self.x_m + float(slide[0]), self.y_m + float(slide[1])
        v_old = self.v_m_s
        if float(np.hypot(*slide)) > 1e-12 and self.ceiling.hit(sx, sy, self.yaw_rad) is None:
            self.x_m, self.y_m = sx, sy
            heading = np.array([math.cos(self.yaw_rad), math.sin(self.yaw_rad)])
            self.v_m_s = float(slide @ heading) / dt_s if dt_s > 0 else 0.0
        else:
            self.v_m_s = 0.0
        self.omega_rad_s = 0.0
        self._accel = ((self.v_m_s - v_old) / dt_s if dt_s > 0 else 0.0, 0.0)

    def _wheel_forces(self, wheel_speeds_m_s: tuple[float, float, float, float],
                      omega_rad_s: float) -> tuple[float, float, float, float]:
        """Rim force each wheel must push, forward positive (see the module docstring)."""
        body = self.body
        weight_n = body.mass_kg * _MODEL.g_m_s2
        rolling = body.c_rr * weight_n / 4
        a = body.wheel_offset_m
        scrub_nm = body.mu_lat * weight_n * a * math.tanh(omega_rad_s * a / FRICTION_SMOOTHING_M_S)
        lateral = scrub_nm / (2 * body.track_m)
        fl, fr, bl, br = (rolling * math.tanh(v / FRICTION_SMOOTHING_M_S)
                          for v in wheel_speeds_m_s)
        return fl - lateral, fr + lateral, bl - lateral, br + lateral

    def state(self) -> PlantState:
        return PlantState(self.t_s, self.x_m, self.y_m, self.yaw_rad, self.v_m_s,
                          self.omega_rad_s, self._accel[0], self._accel[1], self.battery_v,
                          self.soc, self.in_contact)
