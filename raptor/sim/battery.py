"""The simulated robot's battery: a 3S LiPo whose voltage sags under load and falls as it
discharges.

Two loads hang on it, as on the robot: the motor controllers' H-bridges (a current, what the
simulated RoboClaws draw: ``Σ duty × motor current``) and the electronics (the Pi, the beacon,
the camera behind their DC-DC converters: a constant *power*, so they draw more current as the
voltage falls). The terminal voltage is the open-circuit voltage of the state of charge minus
the internal-resistance drop, solved exactly for the constant-power part. The state of charge
falls by the charge drawn; :attr:`LipoBattery.energy_j` counts the energy delivered at the
terminals — what a shunt on the main lead would measure, and what the energy model predicts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from raptor.energy import EnergyModel

#: LiPo cell open-circuit voltage against state of charge (fraction), from typical cell curves.
CELL_SOC = np.array([0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.0])
CELL_OCV_V = np.array([3.27, 3.50, 3.61, 3.69, 3.73, 3.77, 3.80, 3.84, 3.89, 3.97, 4.08, 4.20])


@dataclass(frozen=True)
class BatteryConfig:
    """``electronics_w``: the constant draw of everything but the motors (the energy model's
    ``p0_w``, 5 W ≈ 0.45 A at 11.4 V)."""

    capacity_mah: float = 2800.0
    cells: int = 3
    internal_resistance_ohm: float = 0.06
    electronics_w: float = EnergyModel().p0_w
    initial_soc: float = 1.0

    def __post_init__(self) -> None:
        if self.capacity_mah <= 0:
            raise ValueError(f"capacity_mah must be > 0, got {self.capacity_mah}")
        if self.cells < 1:
            raise ValueError(f"cells must be >= 1, got {self.cells}")
        if self.internal_resistance_ohm < 0 or self.electronics_w < 0:
            raise ValueError("internal_resistance_ohm and electronics_w must be >= 0")
        if not 0.0 <= self.initial_soc <= 1.0:
            raise ValueError(f"initial_soc must be in [0, 1], got {self.initial_soc}")


class LipoBattery:
    """State of the pack; :meth:`step` draws from it (see the module docstring)."""

    def __init__(self, config: BatteryConfig | None = None) -> None:
        self.config = config or BatteryConfig()
        self.soc = self.config.initial_soc
        self.current_a = 0.0
        self.terminal_v = self.voltage_under(0.0)
        self.energy_j = 0.0
        self.charge_mah = 0.0

    def swapped(self, config: BatteryConfig | None = None) -> LipoBattery:
        """Another pack in this one's place (a battery swap): ``config`` (default: this pack's
        make, charged full) at its ``initial_soc``. The counts of what was delivered
        (:attr:`energy_j`, :attr:`charge_mah`) go on from this pack's: they are the main
        lead's shunt, not the pack's, so the truth log's energy stays one series."""
        fresh = LipoBattery(config or dataclasses.replace(self.config, initial_soc=1.0))
        fresh.energy_j, fresh.charge_mah = self.energy_j, self.charge_mah
        return fresh

    def ocv_v(self, soc: float | None = None) -> float:
        """Open-circuit voltage of the pack at ``soc`` (default: now)."""
        s = self.soc if soc is None else soc
        return self.config.cells * float(np.interp(s, CELL_SOC, CELL_OCV_V))

    def voltage_under(self, motor_current_a: float) -> float:
        """Terminal voltage with ``motor_current_a`` plus the electronics' constant power drawn:
        the larger root of ``V² − (OCV − R·I_m)·V + R·P0 = 0``; 0 when the pack collapses."""
        r = self.config.internal_resistance_ohm
        b = self.ocv_v() - r * motor_current_a
        disc = b * b - 4.0 * r * self.config.electronics_w
        if b <= 0 or disc < 0:
            return 0.0
        return (b + math.sqrt(disc)) / 2.0

    def step(self, dt_s: float, motor_current_a: float) -> float:
        """Draw ``motor_current_a`` (battery side, negative = regeneration) plus the electronics
        for ``dt_s``; returns the terminal voltage."""
        v = self.voltage_under(motor_current_a)
        electronics_a = self.config.electronics_w / v if v > 0 else 0.0
        self.current_a = motor_current_a + electronics_a
        self.terminal_v = v
        self.energy_j += v * self.current_a * dt_s
        used_mah = self.current_a * dt_s / 3.6
        self.charge_mah += used_mah
        self.soc = min(1.0, max(0.0, self.soc - used_mah / self.config.capacity_mah))
        return v
