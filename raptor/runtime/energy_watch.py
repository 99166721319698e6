"""Energy measured and battery-aware missions, as the control core runs them each tick.

Why: issue 15 §3–4. The RoboClaw device tasks read motor currents (command 49) and PWM duty
(command 48) fast enough while moving (:mod:`raptor.runtime.devices`), and the battery voltage
(command 24) in their status round; they hand each reply to the core as an
:class:`EnergySample` stamped with its receive time. This module turns them into what the
robot knows about energy:

* the :class:`raptor.energy_meter.EnergyMeter` — battery-side energy per plan motion and for
  the mission (its tags from :func:`raptor.energy_meter.tags_for_plan` with the runtime's
  :meth:`raptor.energy.MotionLimits.from_config`);
* the :class:`raptor.estimation.battery.BatteryEstimator` — the state of charge from each new
  voltage reading under the meter's load, and so what the mission may still spend
  (:func:`raptor.mission.battery_policy.energy_left_j` down to ``battery_cutoff_soc``);
* :func:`raptor.mission.battery_policy.check_start` before a start or a resume (the margin is
  ``[mission] battery_margin``), and the :class:`raptor.mission.battery_policy.BatteryPolicy`
  per plan, whose latched decision the core hands to the machine's ``pause_after``.

Contract: pure (no I/O, no clock); every time is the tick's loop time. The samples of one tick
are fed in receive-time order, so a replay — which reproduces the receive times — computes the
same figures. A battery swap is :meth:`EnergyWatch.rearm`: the estimator forgets the old pack
and the policy its decision.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from raptor.bed import Bed
from raptor.config import Config
from raptor.energy import MotionLimits
from raptor.energy_meter import EnergyMeter, MotionEnergy, MotionTag, tags_for_plan
from raptor.estimation.battery import (
    BatteryEstimator,
    BatteryState,
    LipoPack,
    battery_current_a,
)
from raptor.mission.battery_policy import (
    BatteryDecision,
    BatteryPolicy,
    BatteryPolicyConfig,
    StartCheck,
    check_start,
    energy_left_j,
)
from raptor.plan import Plan, plan_hash


class SampleKind(enum.Enum):
    CURRENTS = "currents"   # command 49: raw i16 per motor, 10 mA
    DUTY = "duty"           # command 48: raw i16 per motor, ±32767


@dataclass(frozen=True)
class EnergySample:
    """One controller's reply as the energy meter takes it (raw units), received at ``t_s``."""

    t_s: float
    kind: SampleKind
    m1: int
    m2: int


def motion_json(m: MotionEnergy) -> dict[str, Any]:
    """One motion's measured energy (the ``/energy`` capture record and telemetry)."""
    tag = m.tag
    return {"index": None if tag is None else tag.index,
            "plan": None if tag is None else tag.plan,
            "role": None if tag is None else tag.role.value,
            "cell": None if tag is None else tag.cell, "row": None if tag is None else tag.row,
            "energy_j": round(m.energy_j, 3), "motor_j": round(m.motor_j, 3),
            "p0_j": round(m.p0_j, 3), "duration_s": round(m.duration_s, 4),
            "unmeasured_s": round(m.unmeasured_s, 4)}


class EnergyWatch:
    """See the module docstring. ``bed``: the robot's bed, for the policy's safe stops and
    hatches (None: a rectangle, no openings)."""

    def __init__(self, config: Config) -> None:
        self.names = tuple(rc.name for rc in config.devices.roboclaws)
        self.p0_w = config.energy.p0_w
        self.model = config.energy
        self.limits = MotionLimits.from_config(config)
        self.margin = config.mission.battery_margin
        self.policy_config = BatteryPolicyConfig(margin=self.margin,
                                                 cutoff_soc=config.mission.battery_cutoff_soc)
        self.meter = EnergyMeter(self.names, self.p0_w)
        self.estimator = BatteryEstimator()
        self.policy: BatteryPolicy | None = None
        self.plan_id: str | None = None
        self._tags: tuple[MotionTag, ...] = ()
        self._plan_no = 0                        # the mission's plan: one more per replan
        self._motion: tuple[int, int] | None = None   # (plan, motion) under way or paused in
        self._held = False
        self._battery_t: dict[str, float] = {}
        self.finished: list[MotionEnergy] = []
        #: :meth:`have_j` and what it was computed from (a new reading makes a new state
        #: object; the policy asks every tick, a voltage is read every second or so)
        self._have: tuple[BatteryState, LipoPack, BatteryPolicyConfig, float] | None = None

    # ---- each tick ------------------------------------------------------------------------

    def feed(self, name: str, samples: Sequence[EnergySample], battery_v: float | None,
             battery_t_s: float | None, t: float) -> None:
        """One controller's new replies up to ``t``: its voltage (when newer than the last
        fed) and its currents and duty samples, in receive order."""
        items: list[tuple[float, int, EnergySample | None]] = [
            (s.t_s, 1, s) for s in samples if s.t_s <= t]
        if (battery_v is not None and battery_t_s is not None and battery_t_s <= t
                and battery_t_s > self._battery_t.get(name, -math.inf)):
            self._battery_t[name] = battery_t_s
            items.append((battery_t_s, 0, None))
        items.sort(key=lambda i: (i[0], i[1]))
        for t_s, _, s in items:
            if s is None:
                assert battery_v is not None
                self.meter.battery(name, t_s, round(battery_v * 10))
                self._battery(t_s, battery_v)
            elif s.kind is SampleKind.DUTY:
                self.meter.duty(name, t_s, s.m1, s.m2)
            else:
                self.meter.currents(name, t_s, s.m1, s.m2)

    def _battery(self, t_s: float, volts: float) -> None:
        state = self.estimator.state
        if (state is not None and t_s < state.t_s) or not volts > 0:
            return
        self.estimator.update(t_s, volts, battery_current_a(self.meter.motor_power_w,
                                                            self.p0_w, volts))

    def motion(self, t: float, index: int | None, *, held: bool = False) -> MotionEnergy | None:
        """The mission drives motion ``index`` (None: no mission) from ``t`` on, or, ``held``,
        is under way driving none (paused, backing off, stopping, awaiting a replan: the
        mission's energy, no motion's) with its cursor at ``index``. Returns the motion that
        just ended, if one did: a motion paused in ends when another, or none, is driven, or
        when the cursor moves on during the hold (a pause after it)."""
        self.meter.advance(t)
        key = None if index is None else (self._plan_no, index)
        if held:
            ended = None
            if self._motion is not None and key != self._motion:
                ended = self.meter.motion(self._motion[1], self._motion[0])
                self._motion = None
            if not self._held:
                self._held = True
                self.meter.set_held(t)
            if ended is not None:
                self.finished.append(ended)
            return ended
        if key == self._motion and not self._held:
            return None
        self._held = False
        tag = self._tags[index] if index is not None and 0 <= index < len(self._tags) else None
        if key == self._motion:                   # driven on after a hold
            self.meter.set_motion(t, tag)
            return None
        ended = None if self._motion is None else self.meter.motion(self._motion[1],
                                                                     self._motion[0])
        self._motion = key
        self.meter.set_motion(t, tag)
        if ended is not None:
            self.finished.append(ended)
        return ended

    # ---- plans and the battery -------------------------------------------------------------

    def start(self, plan: Plan, bed: Bed | None, *, resumed: bool,
              replanned: bool = False) -> None:
        """A plan starts (or resumes): a fresh meter unless it goes on with the same plan, or
        ``replanned`` replaces the mission's plan mid-mission (the meter goes on; the new
        plan's motions are counted apart, :attr:`raptor.energy_meter.MotionTag.plan`)."""
        pid = plan_hash(plan)
        if replanned and self.plan_id is not None:
            self._plan_no += 1
        elif not (resumed and pid == self.plan_id):
            self.meter = EnergyMeter(self.names, self.p0_w)
            self._motion = None
            self._held = False
            self._plan_no = 0
            self.finished = []
        self.plan_id = pid
        self._tags = tags_for_plan(plan, self.limits, plan_no=self._plan_no)
        self.policy = BatteryPolicy(plan, bed, self.policy_config, limits=self.limits,
                                    model=self.model)

    @property
    def battery(self) -> BatteryState | None:
        return self.estimator.state

    def have_j(self) -> float | None:
        """What the battery has for the mission (None before a voltage was read)."""
        state = self.estimator.state
        if state is None:
            return None
        pack, cfg, have = self.estimator.pack, self.policy_config, self._have
        if have is None or have[0] is not state or have[1] is not pack or have[2] is not cfg:
            have = self._have = (state, pack, cfg, energy_left_j(pack, state.soc, cfg,
                                                                 max(state.current_a, 0.0)))
        return have[3]

    def check_start(self, plan: Plan, start_index: int) -> StartCheck | None:
        """The start check (None: no voltage read yet, nothing to check against)."""
        have = self.have_j()
        if have is None:
            return None
        return check_start(plan, have, start_index=start_index, limits=self.limits,
                           model=self.model, margin=self.margin)

    def decide(self, motion_index: int, distance_along_m: float) -> BatteryDecision | None:
        state, have = self.estimator.state, self.have_j()
        if self.policy is None or state is None or have is None:
            return None
        return self.policy.decide(motion_index, distance_along_m, have, state.soc)

    def rearm(self) -> None:
        """A battery swap: a new pack (read afresh from its voltage), no latched decision."""
        self.estimator.reset()
        self._battery_t.clear()
        if self.policy is not None:
            self.policy.rearm()

    # ---- what is published ----------------------------------------------------------------

    def as_dict(self) -> dict[str, Any]:
        """Telemetry's ``energy``: the mission's totals, the current motion, the battery."""
        s = self.meter.summary()
        current = (None if self._motion is None
                   else self.meter.motion(self._motion[1], self._motion[0]))
        state = self.estimator.state
        have = self.have_j()
        return {
            "plan_id": self.plan_id,
            "mission_j": round(s.energy_j, 3), "motor_j": round(s.motor_j, 3),
            "p0_j": round(s.p0_j, 3), "duration_s": round(s.duration_s, 4),
            "idle_j": round(s.idle_j, 3), "held_j": round(s.held_j, 3),
            "unmeasured_s": round(s.unmeasured_s, 4),
            "row_j_per_m": None if s.row_j_per_m is None else round(s.row_j_per_m, 4),
            "turn_j_per_rad": None if s.turn_j_per_rad is None else round(s.turn_j_per_rad, 4),
            "by_role_j": {r.value: round(j, 3) for r, j in
                          sorted(s.by_role_j.items(), key=lambda i: i[0].value)},
            "motion": None if current is None else motion_json(current),
            "last_motion": motion_json(self.finished[-1]) if self.finished else None,
            "battery": None if state is None else {
                "soc": round(state.soc, 4), "terminal_v": round(state.terminal_v, 3),
                "current_a": round(state.current_a, 3),
                "have_j": None if have is None else round(have, 1)},
        }
