"""The control core on its own: ticks fed by hand, no devices, no event loop, no clock.

The robot here is a bookkeeping one: its wheels (forward counts at ``speed_m_s``) and its beacon
fixes (16 Hz, moving along ``true_yaw``) are written by the test, so the core's decisions are
deterministic whatever the machine's load.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from raptor.mission.journal import Journal
from raptor.mission.machine import State
from raptor.runtime.api import CommandError, ErrorCode
from raptor.runtime.commands import dispatch
from raptor.runtime.core import ControlCore, ControllerInput
from raptor.runtime.devices import WheelReading
from raptor.runtime.measurements import BeaconFix, ImuRate
from tests.mission.util import two_row_plan
from tests.runtime.harness import make_config

PERIOD_S = 0.02
START_XY = (0.3, 0.3)


class Bench:
    """A core and the robot it thinks it drives; ``run(seconds)`` ticks it."""

    def __init__(self, tmp_path: Path, *, true_yaw: float, speed_m_s: float = 0.2,
                 start_xy: tuple[float, float] = START_XY) -> None:
        self.cfg = make_config(tmp_path, tmp_path / "dev")
        self.core = ControlCore(self.cfg, Journal(tmp_path / "journal.json", fsync=False),
                                plan=two_row_plan())
        self.true_yaw, self.speed_m_s, self.start_xy = true_yaw, speed_m_s, start_xy
        self.moving = False
        self.ready = True           # the controllers configured
        self.t = 100.0
        self.travelled_m = 0.0
        self.counts = 0
        self._next_fix_t = self.t
        self.outlier_fixes: dict[int, tuple[float, float]] = {}
        """Fix number → (dx, dy) added to it: multipath outliers."""
        self._fix_no = 0

    def beacon_xy(self) -> tuple[float, float]:
        return (self.start_xy[0] + self.travelled_m * math.cos(self.true_yaw),
                self.start_xy[1] + self.travelled_m * math.sin(self.true_yaw))

    def tick(self) -> None:
        self.t += PERIOD_S
        if self.moving:
            self.travelled_m += self.speed_m_s * PERIOD_S
            self.counts = round(self.travelled_m * self.cfg.geometry.counts_per_m)
        taken: list[BeaconFix | ImuRate] = [ImuRate(self.t - 0.005, 0.0, self.t, self.t)]
        if self.t >= self._next_fix_t:
            x, y = self.beacon_xy()
            dx, dy = self.outlier_fixes.get(self._fix_no, (0.0, 0.0))
            self._fix_no += 1
            taken.insert(0, BeaconFix(self.t - 0.01, x + dx, y + dy, self.t - 0.001))
            self._next_fix_t += 1 / 16
        reading = WheelReading(self.t - 0.002, self.counts, self.counts)
        controllers = [ControllerInput(rc.name, self.ready, reading, 0.0, "", None, math.inf,
                                       None, None) for rc in self.cfg.devices.roboclaws]
        self.core.tick(self.t, late_s=0.0, dt_s=PERIOD_S, wake_s=self.t, measurements=taken,
                       controllers=controllers)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / PERIOD_S)):
            self.tick()

    def command(self, verb: str, args: dict) -> dict:
        return dispatch(self.core, verb, args, self.t, lambda: {})


def test_the_first_pose_puts_the_centre_under_the_beacon_through_the_lever_arm(tmp_path):
    import dataclasses

    b = Bench(tmp_path, true_yaw=0.0)
    est = dataclasses.replace(b.cfg.estimator, beacon_lever_arm_m=(0.10, 0.05))
    b.core.cfg = dataclasses.replace(b.cfg, estimator=est)
    b.run(0.2)
    e = b.core.estimate
    assert e is not None
    assert (e.x_m, e.y_m) == pytest.approx((START_XY[0] - 0.10, START_XY[1] - 0.05), abs=1e-3)


def test_an_outlier_first_fix_does_not_place_the_robot(tmp_path):
    # the first fix is a 1.5 m multipath outlier, the third 0.8 m: the start waits for fixes
    # that agree, and starts on them
    b = Bench(tmp_path, true_yaw=0.0)
    b.outlier_fixes = {0: (1.5, 0.4), 2: (-0.8, 0.0)}
    b.run(0.5)
    e = b.core.estimate
    assert e is not None
    assert (e.x_m, e.y_m) == pytest.approx(START_XY, abs=0.01)
    assert b.core.estimator.stats["beacon"]["out_of_order"] == 0


def test_a_robot_moved_before_its_controllers_are_ready_starts_where_it_stands(tmp_path):
    """The fixes agree long before a slow controller is ready; the robot is carried meanwhile:
    the estimator starts at the latest agreed position, not the first, and not while carried."""
    b = Bench(tmp_path, true_yaw=0.0)
    b.ready = False
    b.run(1.0)
    assert b.core.estimator is None and b.core.start_fix is not None
    for k in range(10):                       # carried 0.9 m east, 0.3 m north over 0.5 s
        b.start_xy = (0.3 + 0.09 * (k + 1), 0.3 + 0.03 * (k + 1))
        b.run(0.05)
    b.ready = True                            # ready while it is carried: no start yet
    b.start_xy = (1.25, 0.65)
    b.run(0.1)
    assert b.core.estimator is None
    b.run(0.5)
    e = b.core.estimate
    assert e is not None
    assert (e.x_m, e.y_m) == pytest.approx((1.25, 0.65), abs=0.01)


def test_the_start_waits_while_the_fixes_disagree(tmp_path):
    b = Bench(tmp_path, true_yaw=0.0)
    b.outlier_fixes = {k: (0.5 * (k % 3), 0.3 * (k % 2)) for k in range(40)}  # all scattered
    b.run(1.0)
    assert b.core.estimator is None and b.core.estimate is None
    b.outlier_fixes = {}
    b.run(0.5)
    assert b.core.estimate is not None


def test_a_set_pose_the_beacon_contradicts_is_refused_with_the_reason(tmp_path):
    b = Bench(tmp_path, true_yaw=0.0)
    b.run(0.5)
    with pytest.raises(CommandError) as info:
        b.command("set-pose", {"x_m": 1.5, "y_m": 0.7, "yaw_rad": 0.0})
    err = info.value
    assert err.code is ErrorCode.BAD_REQUEST
    assert "the beacon sees the robot at (0.30, 0.30) m" in err.reason, err.reason
    assert "1.26 m from (1.5, 0.7)" in err.reason
    e = b.core.estimator.estimate(b.t)
    assert (e.x_m, e.y_m) == pytest.approx(START_XY, abs=0.01)  # unchanged
    b.command("set-pose", {"x_m": 0.33, "y_m": 0.31, "yaw_rad": 0.0})  # within its noise
    assert b.core.estimator.estimate(b.t).x_m == pytest.approx(0.33, abs=1e-3)


def test_a_heading_the_beacon_track_contradicts_holds_the_mission_until_a_new_pose(tmp_path):
    # told it faces east (the initial yaw, 0), it faces west
    b = Bench(tmp_path, true_yaw=math.pi, start_xy=(1.7, 0.3))
    b.run(0.5)
    assert b.command("start", {})["state"] in ("row", "aligning")
    b.moving = True
    b.run(6.0)
    m = b.core.mission
    assert m.state is State.PAUSED
    reason = m.holds.get("heading")
    assert reason is not None and "disagrees with the beacon's track" in reason, m.holds
    assert m.reason == reason  # the state says why
    b.moving = False
    b.run(1.0)
    x, y = b.beacon_xy()
    b.command("set-pose", {"x_m": x, "y_m": y, "yaw_rad": math.pi})
    assert "heading" not in m.holds


def test_a_heading_the_beacon_track_confirms_raises_no_hold(tmp_path):
    b = Bench(tmp_path, true_yaw=0.0)
    b.run(0.5)
    b.command("start", {})
    b.moving = True
    b.run(6.0)
    assert "heading" not in b.core.mission.holds
    assert b.core.heading_check.checks >= 3  # it did compare
