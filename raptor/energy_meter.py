"""The energy meter: battery-side energy from the RoboClaws' readings, attributed to motions.

Why: the plan's energy is a prediction (:mod:`raptor.energy`); the robot must measure what each
motion really costs to check it, to fit the model (``raptor energy fit``) and to know what the
battery has left. A RoboClaw reports *motor* current (command 49, two i16 in 10 mA units,
signed), its PWM duty (command 48, two i16, ±32767 = ±100 %) and its main battery voltage
(command 24, u16 in 0.1 V). The H-bridge draws on average duty × motor current from the
battery, so a controller's battery-side motor power is ``V · Σᵢ dᵢ·Iᵢ`` (negative terms are
regeneration, counted as such). The electronics the RoboClaws do not see (Pi, beacon, camera,
the controllers' logic) draw a constant ``p0_w``, added over time.

Contract (pure, no clock of its own, every time is the caller's loop time in seconds):

* :meth:`EnergyMeter.currents`, :meth:`EnergyMeter.duty`, :meth:`EnergyMeter.battery` feed
  one controller's replies as they arrive (any order, any rate). A currents reading is the
  sample instant: its power is computed with that controller's latest duty and voltage (held
  since they were read), and the power between two consecutive samples of one controller is
  integrated trapezoidally. Samples further apart than ``max_gap_s`` (a controller not
  answering) are not bridged: the gap is counted in :attr:`MotionEnergy.unmeasured_s`.
* :meth:`EnergyMeter.set_motion` says which motion (a :class:`MotionTag`, or ``None`` between
  missions) runs from ``t_s`` on; :meth:`EnergyMeter.set_held` that the mission is under way
  but driving no plan motion (paused, backing off, stopping, awaiting a replan): that energy is
  the mission's (:attr:`EnergySummary.held_j`, in ``energy_j``) but no motion's. A trapezoid
  that spans a change is split at the change by the same linear interpolation, so the
  attribution adds up exactly to the integral. A motion is known by ``(tag.plan,
  tag.index)``: the motions of a plan replanned mid-mission (``plan`` 1, 2, …) are counted
  apart from those of the plans before it.
* :meth:`EnergyMeter.advance` moves time on (the constant draw accrues to the current motion);
  :meth:`set_motion` advances first. A tick calls ``advance(t)`` once.
* :meth:`EnergyMeter.motions` / :meth:`EnergyMeter.summary` give the totals per motion and
  for the mission, energy per metre of row and per radian of turn.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from raptor.energy import MotionLimits, predict
from raptor.plan import MotionRole, Plan, Straight

#: command 49 units: 10 mA
CURRENT_A_PER_UNIT = 0.01
#: command 48 full scale
DUTY_FULL_SCALE = 32767
#: command 24 units: 0.1 V
VOLTAGE_V_PER_UNIT = 0.1


@dataclass(frozen=True)
class MotionTag:
    """Which plan motion energy goes to, with what it drives (for J/m and J/rad)."""

    index: int
    role: MotionRole
    cell: int | None = None
    row: int | None = None
    length_m: float = 0.0     # straight driving the motion makes (its aligning drive included)
    turn_rad: float = 0.0     # in-place turning it makes (|angle|, the implicit turns included)
    plan: int = 0             # which plan of the mission: 0, then 1, 2, … after each replan


def tags_for_plan(plan: Plan, limits: MotionLimits | None = None, *,
                  plan_no: int = 0) -> tuple[MotionTag, ...]:
    """One tag per plan motion, its lengths and turns as the mission drives it
    (:func:`raptor.energy.predict`); ``plan_no``: the mission's plan (0, then one more per
    replan)."""
    out = []
    for m, cost in zip(plan.motions, predict(plan, limits or MotionLimits()).motions, strict=True):
        row = m.row if isinstance(m, Straight) else None
        out.append(MotionTag(cost.index, m.role, m.cell, row, cost.length_m, cost.turn_rad,
                             plan_no))
    return tuple(out)


#: the meter's key of the energy a mission spends driving no motion (:meth:`EnergyMeter.set_held`)
HELD = "held"
#: a motion ``(plan, index)``, :data:`HELD`, or None (between missions)
Key = tuple[int, int] | str | None


@dataclass(frozen=True)
class MotionEnergy:
    """Measured energy of one motion (or of the time between missions, ``tag`` None)."""

    tag: MotionTag | None
    motor_j: float = 0.0        # battery side, both controllers, regeneration subtracted
    p0_j: float = 0.0           # the constant draw over its duration
    duration_s: float = 0.0
    unmeasured_s: float = 0.0   # controller-seconds of gaps not bridged (max_gap_s)

    @property
    def energy_j(self) -> float:
        return self.motor_j + self.p0_j


@dataclass(frozen=True)
class EnergySummary:
    """A mission's totals (the motions with a tag) and the rates the planner's model predicts."""

    energy_j: float
    motor_j: float
    p0_j: float
    duration_s: float
    by_role_j: dict[MotionRole, float]
    row_j_per_m: float | None        # rows' energy / rows' length
    turn_j_per_rad: float | None     # turns' and scans' energy / their angle
    unmeasured_s: float
    idle_j: float                    # between missions (tag None), not in energy_j
    held_j: float = 0.0              # the mission paused, backing off, stopping: in energy_j

    @property
    def energy_wh(self) -> float:
        return self.energy_j / 3600.0


@dataclass
class _Controller:
    duty: tuple[float, float] | None = None
    volts: float | None = None
    last_t_s: float | None = None
    last_w: float = 0.0
    samples: int = 0


@dataclass
class _Acc:
    tag: MotionTag | None
    motor_j: float = 0.0
    p0_j: float = 0.0
    duration_s: float = 0.0
    unmeasured_s: float = 0.0

    def frozen(self) -> MotionEnergy:
        return MotionEnergy(self.tag, self.motor_j, self.p0_j, self.duration_s,
                            self.unmeasured_s)


@dataclass
class EnergyMeter:
    """See the module docstring. ``controllers`` names them (e.g. ``("front", "rear")``)."""

    controllers: Sequence[str]
    p0_w: float = 5.0
    max_gap_s: float = 1.5
    _ctl: dict[str, _Controller] = field(init=False)
    _acc: dict[Key, _Acc] = field(init=False)
    _changes: list[tuple[float, Key]] = field(init=False)   # (t_s, motion key)
    _t_s: float | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        if not self.controllers or len(set(self.controllers)) != len(self.controllers):
            raise ValueError("EnergyMeter: controllers must be distinct names, at least one")
        if not (math.isfinite(self.p0_w) and self.p0_w >= 0 and self.max_gap_s > 0):
            raise ValueError("EnergyMeter: p0_w must be ≥ 0 and max_gap_s > 0")
        self._ctl = {name: _Controller() for name in self.controllers}
        self._acc = {None: _Acc(None), HELD: _Acc(None)}
        self._changes = [(-math.inf, None)]

    # ---- readings ------------------------------------------------------------------------

    def duty(self, controller: str, t_s: float, m1: int, m2: int) -> None:
        """Command 48's reply (raw i16, ±32767)."""
        self._c(controller).duty = (m1 / DUTY_FULL_SCALE, m2 / DUTY_FULL_SCALE)

    def battery(self, controller: str, t_s: float, tenths_v: int) -> None:
        """Command 24's reply (raw u16, 0.1 V)."""
        self._c(controller).volts = tenths_v * VOLTAGE_V_PER_UNIT

    def currents(self, controller: str, t_s: float, m1: int, m2: int) -> None:
        """Command 49's reply (raw i16, 10 mA, signed): the sample instant. Ignored until the
        controller's duty and voltage have been read once."""
        c = self._c(controller)
        if c.duty is None or c.volts is None:
            return
        w = c.volts * (c.duty[0] * m1 + c.duty[1] * m2) * CURRENT_A_PER_UNIT
        if c.last_t_s is not None and t_s > c.last_t_s:
            if t_s - c.last_t_s <= self.max_gap_s:
                self._integrate(c.last_t_s, c.last_w, t_s, w)
            else:
                self._unmeasured(c.last_t_s, t_s)
        if c.last_t_s is None or t_s >= c.last_t_s:
            c.last_t_s, c.last_w = t_s, w
            c.samples += 1
        self._prune()

    # ---- time and attribution --------------------------------------------------------------

    def advance(self, t_s: float) -> None:
        """Time moves on to ``t_s``: the constant draw accrues to the current motion."""
        if self._t_s is not None and t_s > self._t_s:
            acc = self._acc[self._changes[-1][1]]
            acc.p0_j += self.p0_w * (t_s - self._t_s)
            acc.duration_s += t_s - self._t_s
        if self._t_s is None or t_s > self._t_s:
            self._t_s = t_s

    def set_motion(self, t_s: float, tag: MotionTag | None) -> None:
        """``tag`` runs from ``t_s`` on (None: no motion, between missions)."""
        self.advance(t_s)
        key: Key = None if tag is None else (tag.plan, tag.index)
        if key not in self._acc:
            self._acc[key] = _Acc(tag)
        elif tag is not None:
            self._acc[key].tag = tag
        self._change(t_s, key)

    def set_held(self, t_s: float) -> None:
        """From ``t_s`` on the mission drives no motion (paused, backing off, stopping)."""
        self.advance(t_s)
        self._change(t_s, HELD)

    def _change(self, t_s: float, key: Key) -> None:
        if self._changes[-1][1] != key:
            self._changes.append((t_s, key))

    # ---- results --------------------------------------------------------------------------

    def motions(self) -> tuple[MotionEnergy, ...]:
        """Per motion, in (plan, index) order (held and between missions left out)."""
        keys = sorted(k for k in self._acc if isinstance(k, tuple))
        return tuple(self._acc[k].frozen() for k in keys)

    def motion(self, index: int, plan: int = 0) -> MotionEnergy | None:
        acc = self._acc.get((plan, index))
        return None if acc is None else acc.frozen()

    @property
    def idle(self) -> MotionEnergy:
        return self._acc[None].frozen()

    @property
    def held(self) -> MotionEnergy:
        return self._acc[HELD].frozen()

    def summary(self) -> EnergySummary:
        return summarise(self.motions(), self.idle.energy_j, self.held)

    def samples(self, controller: str) -> int:
        return self._c(controller).samples

    @property
    def motor_power_w(self) -> float:
        """Battery-side motor power now: the sum of each controller's last sample (for the
        battery's current, :func:`raptor.estimation.battery.battery_current_a`)."""
        return sum(c.last_w for c in self._ctl.values() if c.last_t_s is not None)

    # ---- internals ------------------------------------------------------------------------

    def _c(self, name: str) -> _Controller:
        try:
            return self._ctl[name]
        except KeyError:
            raise ValueError(f"EnergyMeter: unknown controller {name!r}") from None

    def _pieces(self, t0: float, t1: float) -> Iterable[tuple[float, float, Key]]:
        """(start, end, motion key) of the attribution intervals covering [t0, t1]."""
        ch = self._changes
        k = len(ch) - 1
        while k > 0 and ch[k][0] > t0:
            k -= 1
        while k < len(ch):
            start = max(t0, ch[k][0])
            end = min(t1, ch[k + 1][0]) if k + 1 < len(ch) else t1
            if end > start:
                yield start, end, ch[k][1]
            if k + 1 >= len(ch) or ch[k + 1][0] >= t1:
                break
            k += 1

    def _integrate(self, t0: float, w0: float, t1: float, w1: float) -> None:
        slope = (w1 - w0) / (t1 - t0)
        for a, b, key in self._pieces(t0, t1):
            wa, wb = w0 + slope * (a - t0), w0 + slope * (b - t0)
            self._acc[key].motor_j += 0.5 * (wa + wb) * (b - a)

    def _unmeasured(self, t0: float, t1: float) -> None:
        for a, b, key in self._pieces(t0, t1):
            self._acc[key].unmeasured_s += b - a

    def _prune(self) -> None:
        """Forget motion changes older than every controller's last sample."""
        oldest = min((c.last_t_s for c in self._ctl.values() if c.last_t_s is not None),
                     default=None)
        if oldest is None or any(c.last_t_s is None for c in self._ctl.values()):
            return
        k = 0
        while k + 1 < len(self._changes) and self._changes[k + 1][0] <= oldest:
            k += 1
        if k:
            del self._changes[:k]


def summarise(motions: Iterable[MotionEnergy], idle_j: float = 0.0,
              held: MotionEnergy | None = None) -> EnergySummary:
    """Totals and rates of per-motion energies (see :class:`EnergySummary`); ``held``: the
    mission's energy while it drove no motion, in the totals, not in the roles and rates."""
    ms = [m for m in motions if m.tag is not None]
    h = held if held is not None else MotionEnergy(None)
    by_role: dict[MotionRole, float] = {}
    for m in ms:
        assert m.tag is not None
        by_role[m.tag.role] = by_role.get(m.tag.role, 0.0) + m.energy_j
    rows = [m for m in ms if m.tag is not None and m.tag.role is MotionRole.ROW]
    turns = [m for m in ms if m.tag is not None
             and m.tag.role in (MotionRole.TURN, MotionRole.SCAN)]
    row_len = sum(m.tag.length_m for m in rows if m.tag is not None)
    turn_rad = sum(m.tag.turn_rad for m in turns if m.tag is not None)
    return EnergySummary(
        energy_j=sum(m.energy_j for m in ms) + h.energy_j,
        motor_j=sum(m.motor_j for m in ms) + h.motor_j,
        p0_j=sum(m.p0_j for m in ms) + h.p0_j,
        duration_s=sum(m.duration_s for m in ms) + h.duration_s,
        by_role_j=by_role,
        row_j_per_m=sum(m.energy_j for m in rows) / row_len if row_len > 0 else None,
        turn_j_per_rad=sum(m.energy_j for m in turns) / turn_rad if turn_rad > 0 else None,
        unmeasured_s=sum(m.unmeasured_s for m in ms) + h.unmeasured_s, idle_j=idle_j,
        held_j=h.energy_j)

