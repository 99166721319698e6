"""The mission's measured energy across pauses, back-offs and replans (EnergyWatch).

Both controllers draw a constant, known motor power all the time (20 Hz samples, the same duty,
current and voltage), so every second of the mission — driving, paused, backing off or waiting
for a replan — costs exactly ``motor_w + p0_w``: the mission's energy must be that times the
mission's duration, as the simulated battery counts it.
"""

from __future__ import annotations

import dataclasses

import pytest

from raptor.runtime.energy_watch import EnergySample, EnergyWatch, SampleKind
from tests.mission.util import two_row_plan
from tests.runtime.harness import make_config

DUTY, CURRENT, VOLTS = 32767, 100, 12.0       # full duty, 1 A a motor
MOTOR_W = 2 * VOLTS * 1.0                      # per controller, two motors
DT_S = 0.05


def drive(watch: EnergyWatch, t0: float, t1: float, index: int | None, *,
          held: bool = False) -> list:
    ended, t = [], t0
    while t < t1 - 1e-9:
        t = round(t + DT_S, 6)
        for name in watch.names:
            watch.feed(name, (EnergySample(t, SampleKind.DUTY, DUTY, DUTY),
                              EnergySample(t, SampleKind.CURRENTS, CURRENT, CURRENT)),
                       VOLTS, 0.0, t)
        e = watch.motion(t, index, held=held)
        if e is not None:
            ended.append(e)
    return ended


def test_pauses_back_offs_and_replans_are_the_missions_energy(tmp_path):
    cfg = make_config(tmp_path, tmp_path / "dev")
    watch = EnergyWatch(cfg)
    plan = two_row_plan()
    watch.start(plan, None, resumed=False)
    drive(watch, 0.0, 1.0, None)                     # before the mission: idle
    start = 1.0
    drive(watch, 1.0, 3.0, 0)                        # row 0
    drive(watch, 3.0, 4.0, 0, held=True)             # blocked: backing off, paused
    replanned = dataclasses.replace(plan, motions=plan.motions[1:])
    watch.start(replanned, None, resumed=True, replanned=True)
    ended = drive(watch, 4.0, 5.0, 0)                # the new plan's motion 0
    ended += drive(watch, 5.0, 6.0, 1)
    ended += drive(watch, 6.0, 6.5, 1, held=True)    # an operator's pause
    ended += drive(watch, 6.5, 7.0, 1)
    ended += drive(watch, 7.0, 8.0, None)            # done
    end = 7.0
    s = watch.meter.summary()
    per_s = len(watch.names) * MOTOR_W + cfg.energy.p0_w
    assert s.energy_j == pytest.approx(per_s * (end - start), abs=1e-6)
    assert s.held_j == pytest.approx(per_s * 1.5, abs=1e-6)
    assert s.duration_s == pytest.approx(end - start)
    # the old plan's motion 0 and the new plan's are two motions, in driving order
    assert [(m.tag.plan, m.tag.index) for m in watch.meter.motions()] == [(0, 0), (1, 0), (1, 1)]
    assert [(m.tag.plan, m.tag.index) for m in ended] == [(0, 0), (1, 0), (1, 1)]
    assert [m.duration_s for m in watch.meter.motions()] == pytest.approx([2.0, 1.0, 1.5])
    assert watch.as_dict()["mission_j"] == pytest.approx(per_s * (end - start), abs=1e-3)


def test_a_new_mission_starts_a_fresh_meter(tmp_path):
    watch = EnergyWatch(make_config(tmp_path, tmp_path / "dev"))
    watch.start(two_row_plan(), None, resumed=False)
    drive(watch, 0.0, 1.0, 0)
    watch.start(two_row_plan(3.0), None, resumed=False)
    drive(watch, 1.0, 2.0, 0)
    # only the new mission's motion, from its first tick (1.05 s) on
    assert [m.duration_s for m in watch.meter.motions()] == pytest.approx([0.95])
