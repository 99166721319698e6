"""Battery-aware missions and measured energy in the control core (issue 15 §3–4).

The bookkeeping robot of ``tests.runtime.test_core`` is given a battery here: both controllers
report its terminal voltage once a second (command 24) and, every other tick while it drives,
their PWM duty (48) and motor currents (49), the replies the device tasks hand to the core.
The test keeps the pack's true state of charge (coulomb counting what the motors and the
constant draw take) and reports the voltage the pack would show, so the runtime's estimate,
its start check and its stop are exercised on a battery that behaves like one — with every
number decided by the test, deterministic whatever the machine's load.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from raptor.energy import MotionLimits
from raptor.estimation.battery import DEFAULT_PACK
from raptor.link.watch import render_status
from raptor.mission.battery_policy import BatteryPolicyConfig, check_start, energy_left_j
from raptor.mission.journal import Journal
from raptor.mission.machine import State
from raptor.plan import MotionRole
from raptor.runtime.api import CommandError, ErrorCode
from raptor.runtime.core import ControlCore, ControllerInput
from raptor.runtime.devices import WheelReading
from raptor.runtime.energy_watch import EnergySample, SampleKind
from raptor.runtime.measurements import BeaconFix, ImuRate
from raptor.runtime.telemetry import state_dict
from tests.mission.util import two_row_plan
from tests.runtime.test_core import PERIOD_S, Bench

P0_W = 5.0                 # [energy] p0_w of the example config
DUTY = 16384               # half duty
CURRENT = 200              # 2 A per motor: 4 × 0.5 × 2 A × V ≈ 44 W while driving


class BatteryBench(Bench):
    """Bench with a battery; ``soc`` is the pack's true state of charge."""

    def __init__(self, tmp_path: Path, soc: float, journal: Path | None = None) -> None:
        super().__init__(tmp_path, true_yaw=0.0)
        self.journal = Journal(journal or tmp_path / "journal.json", fsync=False)
        self.core = ControlCore(self.cfg, self.journal, plan=two_row_plan())
        self.soc = soc
        self.volts = DEFAULT_PACK.terminal_v(soc, P0_W / 11.1)
        self.outputs: list = []
        self._battery_t = -math.inf
        self._k = 0

    def tick(self) -> None:
        self.t += PERIOD_S
        self._k += 1
        if self.moving:
            self.travelled_m += self.speed_m_s * PERIOD_S
            self.counts = round(self.travelled_m * self.cfg.geometry.counts_per_m)
        motor_w = 2 * self.volts * 2 * (DUTY / 32767) * (CURRENT / 100) if self.moving else 0.0
        amps = (motor_w + P0_W) / self.volts
        self.soc -= amps * PERIOD_S / DEFAULT_PACK.capacity_c
        self.volts = DEFAULT_PACK.terminal_v(self.soc, amps)
        if self.t - self._battery_t >= 1.0:
            self._battery_t = self.t - 0.003
        energy: tuple[EnergySample, ...] = ()
        if self._k % 2 == 0:
            d, c = (DUTY, CURRENT) if self.moving else (0, 0)
            energy = (EnergySample(self.t - 0.006, SampleKind.DUTY, d, d),
                      EnergySample(self.t - 0.004, SampleKind.CURRENTS, c, c))
        taken: list[BeaconFix | ImuRate] = [ImuRate(self.t - 0.005, 0.0, self.t, self.t)]
        if self.t >= self._next_fix_t:
            taken.insert(0, BeaconFix(self.t - 0.01, *self.beacon_xy(), self.t - 0.001))
            self._next_fix_t += 1 / 16
        reading = WheelReading(self.t - 0.002, self.counts, self.counts)
        controllers = [ControllerInput(rc.name, True, reading, 0.0, "", None, math.inf,
                                       round(self.volts, 3), self._battery_t, energy)
                       for rc in self.cfg.devices.roboclaws]
        out = self.core.tick(self.t, late_s=0.0, dt_s=PERIOD_S, wake_s=self.t,
                             measurements=taken, controllers=controllers)
        self.outputs.append(out)
        if out.journal is not None:
            self.journal.write(out.journal)
        self.moving = self.core.mission.state in (State.ROW, State.TRANSITION)

    def until(self, cond, seconds: float) -> None:
        for _ in range(round(seconds / PERIOD_S)):
            self.tick()
            if cond():
                return
        raise AssertionError(f"not reached in {seconds} s: {self.core.mission.state}")


def soc_for(have_j: float) -> float:
    """The state of charge at which the policy has ``have_j`` left (bisection)."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = (lo + hi) / 2
        if energy_left_j(DEFAULT_PACK, mid, BatteryPolicyConfig(), P0_W / 11.0) < have_j:
            lo = mid
        else:
            hi = mid
    return hi


def predicted_j(cfg) -> float:
    return check_start(two_row_plan(), 1e9, limits=MotionLimits.from_config(cfg),
                       model=cfg.energy).predicted_j


def test_a_start_the_battery_cannot_finish_is_refused_with_both_figures(tmp_path):
    b = BatteryBench(tmp_path, soc=0.5)
    pred = predicted_j(b.cfg)
    b.soc = soc_for(0.6 * pred)
    b.volts = DEFAULT_PACK.terminal_v(b.soc, P0_W / 11.0)
    b.run(0.3)
    with pytest.raises(CommandError) as err:
        b.command("start", {})
    assert err.value.code is ErrorCode.INVALID_STATE
    text = str(err.value)
    assert "battery: the plan needs" in text and "predicted + 25%) but only" in text
    assert "is left: 1 of 2 rows would fit" in text or "is left: 0 of 2 rows would fit" in text
    assert b.core.mission.state is State.IDLE


def test_the_battery_stops_after_the_row_and_resumes_from_the_cursor_after_a_restart(tmp_path):
    """Enough for the plan as predicted, but the motors draw far more than the model says: the
    policy decides during row 0, the robot ends the row and waits (paused, the reason published,
    the cursor journaled). A restart with the same flat battery refuses to resume, saying why;
    a restart after a swap resumes from motion 1 with row 0 counted — nothing driven twice."""
    b = BatteryBench(tmp_path, soc=0.5)
    pred = predicted_j(b.cfg)
    b.soc = soc_for(1.3 * pred)
    b.volts = DEFAULT_PACK.terminal_v(b.soc, P0_W / 11.0)
    b.run(1.5)
    b.command("start", {})
    b.until(lambda: b.core.mission.state is State.PAUSED, 30.0)
    m = b.core.mission
    assert m.rows_completed == [0] and m.motion_index == 1
    assert "row 0 complete; battery: " in m.reason and "for a swap" in m.reason
    s = state_dict(b.core, b.t)
    assert s["battery_stop"]["stop_after"] == 0
    published = [e for o in b.outputs for e in o.events]
    assert any(e.status_text.startswith("row: battery: ") for e in published)
    assert b.journal.read().state is State.PAUSED and b.journal.read().resume_index == 1
    # energy was measured per motion: row 0's, with its length, and the mission's total
    energy = b.core.energy.as_dict()
    row0 = next(m for o in b.outputs for m in o.energy if m.tag and m.tag.index == 0)
    assert row0.tag.role is MotionRole.ROW and row0.motor_j > 100 and row0.p0_j > 20
    assert energy["mission_j"] >= row0.energy_j - 0.01 and energy["row_j_per_m"] > 50
    text = render_status("r1", s | {"energy": energy})      # what `raptor ctl status` prints
    assert f"energy  mission {energy['mission_j']:.1f} J" in text
    assert "battery battery: " in text and "for a swap" in text
    flat_soc = b.soc

    # a restart (a new process) on the same battery: the automatic resume is refused
    again = BatteryBench(tmp_path / "again", soc=flat_soc, journal=tmp_path / "journal.json")
    again.start_xy = (0.3 + b.travelled_m, 0.3)
    again.run(1.5)
    assert again.core.mission.state is State.FAULT
    assert again.core.mission.reason.startswith("not started: battery: the plan from motion 1")

    # ... and after a swap: the robot resumes from the cursor, row 0 stays done
    swapped = BatteryBench(tmp_path / "swap", soc=0.9, journal=tmp_path / "journal.json")
    swapped.start_xy = (0.3 + b.travelled_m, 0.3)
    swapped.run(1.5)
    m = swapped.core.mission
    assert m.state not in (State.IDLE, State.FAULT, State.PAUSED), m.reason
    assert m.resume_index == 1 and m.rows_completed == [0] and m.motion_index >= 1


def test_resume_after_a_swap_rearms_the_policy(tmp_path):
    b = BatteryBench(tmp_path, soc=0.5)
    b.soc = soc_for(1.3 * predicted_j(b.cfg))
    b.volts = DEFAULT_PACK.terminal_v(b.soc, P0_W / 11.0)
    b.run(1.5)
    b.command("start", {})
    b.until(lambda: b.core.mission.state is State.PAUSED, 30.0)
    b.soc = 0.9                      # the swap: a full pack
    b.volts = DEFAULT_PACK.terminal_v(b.soc, P0_W / 11.0)
    b.command("resume", {})
    assert b.core.battery_stop is None and "battery_stop" not in state_dict(b.core, b.t)
    b.run(3.0)   # the bookkeeping robot cannot turn: it stays on motion 1, the turn
    m = b.core.mission
    assert m.state is State.TURNING and m.motion_index == 1 and m.rows_completed == [0]
    assert b.core.battery_stop is None           # the full pack: no new stop
    assert b.core.energy.battery.soc > 0.8       # read afresh, not the old pack's coulombs
    by_role = b.core.energy.as_dict()["by_role_j"]
    assert set(by_role) == {"row", "turn"} and by_role["turn"] > 0


def test_the_energy_left_is_computed_once_per_voltage_reading(tmp_path, monkeypatch):
    """The battery policy asks what is left every tick; it changes only with a new voltage
    reading (one a second here), so it is computed once per reading — and is what the pack
    says for that reading's state."""
    import raptor.runtime.energy_watch as ew

    calls = []
    real = ew.energy_left_j
    monkeypatch.setattr(ew, "energy_left_j", lambda *a, **k: calls.append(a) or real(*a, **k))
    b = BatteryBench(tmp_path, soc=0.9)
    b.run(1.5)
    b.command("start", {})
    readings = []
    for _ in range(150):  # 3 s of a mission under way: three or four readings
        b.tick()
        state = b.core.energy.battery
        if not readings or readings[-1] is not state:
            readings.append(state)
        assert b.core.energy.have_j() == real(DEFAULT_PACK, state.soc, BatteryPolicyConfig(),
                                              max(state.current_a, 0.0))
    assert b.core.mission.state in (State.ROW, State.TRANSITION, State.ALIGNING,
                                    State.TURNING)
    assert 3 <= len(readings) <= 5
    assert len(calls) <= len(readings) + 2   # + the start check's
