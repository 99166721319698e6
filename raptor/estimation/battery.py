"""A 3S LiPo's state of charge and remaining energy from its voltage under a known load.

Why: the robot must know, before a mission and during it, whether the battery holds what the
plan still needs (issue 15 §4); the only battery sensor is the RoboClaws' main-battery voltage
(command 24), and the load is known (the energy meter's battery-side power). This module is
also the single source of the cell curve and pack parameters: the simulator's battery
(``raptor/sim/battery.py``) imports :data:`CELL_OCV_SOC`, :data:`CELL_OCV_V` and
:class:`LipoPack` from here, so the robot estimates the battery the simulator simulates.

The model: each cell's open-circuit voltage is a piecewise-linear curve of its state of charge
(:data:`CELL_OCV_V` at :data:`CELL_OCV_SOC`; a typical LiPo rest curve: 4.20 V full, a plateau
near 3.8 V, the knee below 3.6 V at 10 %), in series ``cells`` times, behind the pack's internal
resistance: ``V = cells · ocv(soc) − I · R``. The charge is ``capacity_ah``; the energy between
two states is ``capacity · ∫ V dsoc`` — exact on the piecewise-linear curve — less ``I²R`` at
the given load. Usable energy stops at ``cutoff_soc`` (below it a LiPo is damaged and its
voltage collapses).

:class:`BatteryEstimator` fuses coulomb counting with the voltage: the charge drawn (the load
current integrated) moves the state of charge, and the state read from the voltage (``V + I·R``
through the inverse curve) pulls it back with time constant ``tau_s`` — so a sag under a
current step does not look like a discharge, and a wrong initial guess is corrected within a
few ``tau_s``. It starts from the voltage alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: state of charge of the points of the cell's open-circuit-voltage curve
CELL_OCV_SOC: tuple[float, ...] = (0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80,
                                   0.90, 1.0)
#: a LiPo cell's open-circuit voltage at those states of charge, V (rest; the typical cell
#: curve the simulator's plant has used since it was written, ``raptor/sim/plant.py``)
CELL_OCV_V: tuple[float, ...] = (3.27, 3.50, 3.61, 3.69, 3.73, 3.77, 3.80, 3.84, 3.89, 3.97,
                                 4.08, 4.20)

_SOC = np.array(CELL_OCV_SOC)
_OCV = np.array(CELL_OCV_V)
#: ∫₀^soc ocv(s) ds at every curve point (trapezoids: exact for the piecewise-linear curve)
_OCV_INT = np.concatenate([[0.0], np.cumsum(0.5 * (_OCV[1:] + _OCV[:-1]) * np.diff(_SOC))])


def cell_ocv_v(soc: float) -> float:
    """The cell's open-circuit voltage at ``soc`` (clamped to [0, 1])."""
    return float(np.interp(min(max(soc, 0.0), 1.0), _SOC, _OCV))


def cell_soc(ocv_v: float) -> float:
    """The state of charge whose open-circuit voltage is ``ocv_v`` (clamped to [0, 1])."""
    return float(np.interp(ocv_v, _OCV, _SOC))


def _ocv_integral(soc: float) -> float:
    s = min(max(soc, 0.0), 1.0)
    k = min(int(np.searchsorted(_SOC, s, side="right")) - 1, len(_SOC) - 2)
    v0, v1 = _OCV[k], cell_ocv_v(s)
    return float(_OCV_INT[k] + 0.5 * (v0 + v1) * (s - _SOC[k]))


@dataclass(frozen=True)
class LipoPack:
    """A LiPo pack: ``cells`` in series, ``capacity_ah``, internal resistance (whole pack)."""

    cells: int = 3
    capacity_ah: float = 2.8
    resistance_ohm: float = 0.06       # pack and wiring (the simulator's BatteryConfig)
    cutoff_soc: float = 0.05           # usable energy ends here: 3.50 V a cell at rest, the
                                       # runtime's battery_cutoff_v 10.5 V

    def __post_init__(self) -> None:
        if self.cells < 1 or not self.capacity_ah > 0 or not self.resistance_ohm >= 0:
            raise ValueError(f"battery: cells ≥ 1, capacity_ah > 0 and resistance_ohm ≥ 0, "
                             f"got {self}")
        if not 0.0 <= self.cutoff_soc < 1.0:
            raise ValueError(f"battery: cutoff_soc must be in [0, 1), got {self.cutoff_soc}")

    @property
    def capacity_c(self) -> float:
        return self.capacity_ah * 3600.0

    def ocv_v(self, soc: float) -> float:
        """The pack's open-circuit voltage."""
        return self.cells * cell_ocv_v(soc)

    def terminal_v(self, soc: float, current_a: float) -> float:
        """The voltage at the terminals delivering ``current_a`` (negative: charging)."""
        return self.ocv_v(soc) - current_a * self.resistance_ohm

    def soc_from_voltage(self, terminal_v: float, current_a: float) -> float:
        """The state of charge the voltage says, given the load current."""
        return cell_soc((terminal_v + current_a * self.resistance_ohm) / self.cells)

    def energy_j(self, soc_from: float, soc_to: float, load_a: float = 0.0) -> float:
        """Energy delivered at the terminals discharging from ``soc_from`` down to ``soc_to``
        at a steady ``load_a`` (I²R lost inside); 0 if ``soc_to ≥ soc_from``."""
        if soc_to >= soc_from:
            return 0.0
        ds = soc_from - soc_to
        ocv = self.cells * (_ocv_integral(soc_from) - _ocv_integral(soc_to)) * self.capacity_c
        return max(ocv - load_a * self.resistance_ohm * ds * self.capacity_c, 0.0)

    def remaining_j(self, soc: float, load_a: float = 0.0) -> float:
        """Usable energy left at ``soc`` down to :attr:`cutoff_soc`."""
        return self.energy_j(soc, self.cutoff_soc, load_a)

    @property
    def full_j(self) -> float:
        return self.remaining_j(1.0)


#: the robot's battery (2800 mAh; 3S as the simulator assumes)
DEFAULT_PACK = LipoPack()


@dataclass(frozen=True)
class BatteryState:
    t_s: float
    soc: float                 # fused state of charge
    soc_voltage: float         # what this reading's voltage alone says
    terminal_v: float
    current_a: float
    remaining_j: float         # usable, down to the pack's cutoff, at this load


class BatteryEstimator:
    """See the module docstring. Feed ``update`` every reading (monotonic ``t_s``)."""

    def __init__(self, pack: LipoPack = DEFAULT_PACK, tau_s: float = 60.0) -> None:
        if not tau_s > 0:
            raise ValueError(f"battery: tau_s must be > 0, got {tau_s}")
        self.pack, self.tau_s = pack, tau_s
        self.state: BatteryState | None = None

    def reset(self) -> None:
        """Forget the state (a battery swap): the next reading starts from its voltage."""
        self.state = None

    def update(self, t_s: float, terminal_v: float, current_a: float) -> BatteryState:
        if not (math.isfinite(terminal_v) and math.isfinite(current_a)):
            raise ValueError(f"battery: non-finite reading {terminal_v!r} V, {current_a!r} A")
        from_v = self.pack.soc_from_voltage(terminal_v, current_a)
        prev = self.state
        if prev is None:
            soc = from_v
        else:
            dt = max(t_s - prev.t_s, 0.0)
            mean_a = 0.5 * (prev.current_a + current_a)
            soc = prev.soc - mean_a * dt / self.pack.capacity_c
            soc += (from_v - soc) * (1.0 - math.exp(-dt / self.tau_s))
            soc = min(max(soc, 0.0), 1.0)
        self.state = BatteryState(t_s, soc, from_v, terminal_v, current_a,
                                  self.pack.remaining_j(soc, max(current_a, 0.0)))
        return self.state


def battery_current_a(motor_w: float, p0_w: float, terminal_v: float) -> float:
    """The battery's current from the energy meter's battery-side motor power and the
    constant draw: ``(P_motor + P0) / V``."""
    if not terminal_v > 0:
        raise ValueError(f"battery: voltage must be > 0, got {terminal_v}")
    return (motor_w + p0_w) / terminal_v
