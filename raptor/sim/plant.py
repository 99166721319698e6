"""The physical plant of the simulated robot: a skid-steer body on a bounded bed.

The plant is pure (no I/O, no clock): :meth:`SkidSteerPlant.step` advances it by ``dt_s`` given
the four wheel surface speeds that the simulated motor controllers produce. It models what makes
a real skid-steer robot's odometry wrong:

* **Skid-steer kinematics with slip.** Each side's ground speed is the mean of its two wheels. A
  skid-steer base turns about an instantaneous centre that lies further out than its wheel
  track, so the yaw rate is ``(v_r − v_l) / track_eff`` with
  ``track_eff = track × (1 + turn_slip)``; longitudinal slip (``rolling_slip``) shortens
  straight travel a little, and both get a small random part. Encoders count wheel rotation,
  not ground motion, so this is exactly what the EKF has to correct with the beacon.
* **Walls.** The body is a rectangle (default 390 × 350 mm) that cannot leave the bed; a motion
  that would push any corner outside is refused, the body stays where it was, and the collision is
  counted and reported (it does not pass through).
* **Battery.** A 3S LiPo (default 2800 mAh) discharges with the motor current plus the
  electronics' draw; its terminal voltage follows an open-circuit-voltage curve of the state of
  charge minus the internal-resistance drop.
* **IMU truth.** Yaw rate and body-frame acceleration of the last step, for the simulated IMU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: 3S LiPo open-circuit voltage against state of charge (fraction), from typical cell curves.
_LIPO_SOC = np.array([0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.0])
_LIPO_OCV_V = 3 * np.array(
    [3.27, 3.50, 3.61, 3.69, 3.73, 3.77, 3.80, 3.84, 3.89, 3.97, 4.08, 4.20])


@dataclass(frozen=True)
class BodyConfig:
    length_m: float = 0.390
    width_m: float = 0.350
    track_m: float = 0.300
    turn_slip: float = 0.25
    rolling_slip: float = 0.01
    slip_noise: float = 0.02
    mass_kg: float = 2.5


@dataclass(frozen=True)
class BatteryConfig:
    capacity_mah: float = 2800.0
    internal_resistance_ohm: float = 0.06
    electronics_a: float = 0.45
    initial_soc: float = 1.0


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

    def __init__(self, bed_length_m: float, bed_width_m: float, pose: tuple[float, float, float],
                 body: BodyConfig | None = None, battery: BatteryConfig | None = None,
                 seed: int = 0) -> None:
        self.bed_length_m = bed_length_m
        self.bed_width_m = bed_width_m
        self.body = body or BodyConfig()
        self.battery = battery or BatteryConfig()
        self._rng = np.random.default_rng(seed)
        self.t_s = 0.0
        self.x_m, self.y_m, self.yaw_rad = pose
        self.v_m_s = 0.0
        self.omega_rad_s = 0.0
        self._accel = (0.0, 0.0)
        self.soc = self.battery.initial_soc
        self.current_a = 0.0
        self.collisions = 0
        self.in_contact = False
        if not self.fits(self.x_m, self.y_m, self.yaw_rad):
            raise ValueError(f"start pose {pose} puts the body outside the "
                             f"{bed_length_m} x {bed_width_m} m bed")

    def corners(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """The body's four corners in the bed frame, shape (4, 2)."""
        hl, hw = self.body.length_m / 2, self.body.width_m / 2
        local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        return local @ np.array([[c, s], [-s, c]]) + (x_m, y_m)

    def fits(self, x_m: float, y_m: float, yaw_rad: float) -> bool:
        pts = self.corners(x_m, y_m, yaw_rad)
        return bool(np.all(pts[:, 0] >= 0) and np.all(pts[:, 0] <= self.bed_length_m)
                    and np.all(pts[:, 1] >= 0) and np.all(pts[:, 1] <= self.bed_width_m))

    @property
    def battery_v(self) -> float:
        ocv = float(np.interp(self.soc, _LIPO_SOC, _LIPO_OCV_V))
        return ocv - self.current_a * self.battery.internal_resistance_ohm

    def step(self, dt_s: float, wheel_speeds_m_s: tuple[float, float, float, float],
             motor_current_a: float = 0.0) -> bool:
        """Advance by ``dt_s`` with wheel surface speeds (front-left, front-right, back-left,
        back-right, forward positive). Returns False when a wall stopped the body."""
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
        moved = self.fits(nx, ny, nyaw)
        if moved:
            self._accel = ((v - self.v_m_s) / dt_s if dt_s > 0 else 0.0, v * omega)
            self.x_m, self.y_m, self.yaw_rad = nx, ny, nyaw
            self.v_m_s, self.omega_rad_s = v, omega
        else:
            if not self.in_contact:
                self.collisions += 1
            self._accel = (-self.v_m_s / dt_s if dt_s > 0 else 0.0, 0.0)
            self.v_m_s = self.omega_rad_s = 0.0
        self.in_contact = not moved
        self.current_a = motor_current_a + self.battery.electronics_a
        used_mah = self.current_a * dt_s / 3.6
        self.soc = max(0.0, self.soc - used_mah / self.battery.capacity_mah)
        self.t_s += dt_s
        return moved

    def state(self) -> PlantState:
        return PlantState(self.t_s, self.x_m, self.y_m, self.yaw_rad, self.v_m_s,
                          self.omega_rad_s, self._accel[0], self._accel[1], self.battery_v,
                          self.soc, self.in_contact)
