import math

import pytest

from raptor.mission.machine import MissionMachine, MissionStateError, State
from tests.mission.util import KinematicPose, example_config, two_row_plan

CFG = example_config()
DT = 0.02


class Run:
    def __init__(self, pose: KinematicPose | None = None, **kw) -> None:
        self.m = MissionMachine(CFG.control, CFG.limits, **kw)
        self.pose = pose or KinematicPose(0.3, 0.3, 0.0)
        self.t = 0.0
        self.m.step(self.t, self.pose)

    def until(self, cond, max_s: float = 120.0) -> None:
        while not cond():
            self.t += DT
            cmd = self.m.step(self.t, self.pose)
            self.pose.apply(cmd, DT)
            assert self.t < max_s, f"timed out in {self.m.state}"

    def steps(self, n: int) -> None:
        for _ in range(n):
            self.t += DT
            self.pose.apply(self.m.step(self.t, self.pose), DT)

    def states(self) -> list[str]:
        return [tr.state.value for tr in self.m.transitions]


def test_runs_the_two_row_plan_to_done():
    r = Run()
    r.m.start(two_row_plan(), r.t)
    r.until(lambda: r.m.state is State.DONE)
    assert r.states() == ["row", "turning", "transition", "turning", "row", "done"]
    assert r.m.rows_completed == [0, 1]
    assert r.m.progress().resume_index == 5
    assert (r.pose.x_m, r.pose.y_m) == pytest.approx((0.3, 0.7), abs=0.03)
    assert all(tr.reason for tr in r.m.transitions)


def test_a_row_split_in_pieces_is_completed_once_by_its_last_piece():
    """A replan around a keep-out keeps a row's pieces under its number: progress counts the
    row once, when its last piece is done (it counted each piece: "rows done 23/21")."""
    from raptor.plan import plan_from_json

    plan = plan_from_json({
        "schema": "raptor.plan/1", "bed": {"length_m": 3.0, "width_m": 1.0},
        "start": {"x_m": 0.3, "y_m": 0.3, "yaw_rad": 0.0},
        "motions": [
            {"kind": "straight", "from_m": [0.3, 0.3], "to_m": [1.0, 0.3], "row": 0},
            {"kind": "straight", "from_m": [1.0, 0.3], "to_m": [1.0, 0.7], "row": None},
            {"kind": "straight", "from_m": [1.0, 0.7], "to_m": [2.0, 0.7], "row": None},
            {"kind": "straight", "from_m": [2.0, 0.7], "to_m": [2.0, 0.3], "row": None},
            {"kind": "straight", "from_m": [2.0, 0.3], "to_m": [2.7, 0.3], "row": 0},
        ]})
    r = Run()
    r.m.start(plan, r.t)
    r.until(lambda: r.m.motion_index >= 1)
    assert r.m.rows_completed == []
    r.until(lambda: r.m.state is State.DONE)
    assert r.m.rows_completed == [0]


def test_pause_holds_and_resume_continues_the_row():
    r = Run()
    r.m.start(two_row_plan(), r.t)
    r.until(lambda: r.pose.x_m > 0.8)
    r.m.pause(r.t)
    assert r.m.state is State.PAUSED and r.m.reason == "operator pause"
    r.steps(5)
    x = r.pose.x_m
    r.steps(50)
    assert r.pose.x_m == x  # held still
    with pytest.raises(MissionStateError):
        r.m.start(two_row_plan(), r.t)
    r.m.resume(r.t)
    assert r.m.state is State.ROW  # on the line: no aligning, no restart of the row
    driven = r.m.progress().distance_along_row_m
    assert driven == pytest.approx(x - 0.3, abs=0.01)
    r.until(lambda: r.m.state is State.DONE)
    assert r.m.rows_completed == [0, 1]


def test_hold_pauses_and_clears_by_itself():
    r = Run()
    r.m.start(two_row_plan(), r.t)
    r.until(lambda: r.pose.x_m > 0.8)
    r.m.set_hold("estimator", "estimator health lost", r.t)
    assert (r.m.state, r.m.reason) == (State.PAUSED, "estimator health lost")
    with pytest.raises(MissionStateError, match="held: estimator health lost"):
        r.m.resume(r.t)
    r.steps(10)
    r.m.set_hold("estimator", None, r.t)
    assert r.m.state is State.ROW and "estimator cleared" in r.m.reason
    r.until(lambda: r.m.state is State.DONE)


def test_hold_without_auto_resume_waits_for_the_operator():
    r = Run(auto_resume=False)
    r.m.start(two_row_plan(), r.t)
    r.steps(20)
    r.m.set_hold("beacon", "no beacon fix for 2.0 s", r.t)
    r.m.set_hold("beacon", None, r.t)
    assert r.m.state is State.PAUSED
    r.m.resume(r.t)
    assert r.m.state is State.ROW


def test_operator_pause_during_a_hold_is_not_auto_resumed():
    r = Run()
    r.m.start(two_row_plan(), r.t)
    r.steps(20)
    r.m.set_hold("beacon", "no beacon", r.t)
    r.m.pause(r.t)
    r.m.set_hold("beacon", None, r.t)
    assert r.m.state is State.PAUSED


def test_hold_raised_while_idle_pauses_a_later_start():
    r = Run()
    r.m.set_hold("device:roboclaw_front", "roboclaw_front not answering", r.t)
    r.m.start(two_row_plan(), r.t)
    r.steps(1)
    assert r.m.state is State.PAUSED and "roboclaw_front" in r.m.reason


def test_estop_latches_until_stop():
    r = Run()
    r.m.start(two_row_plan(), r.t)
    r.steps(30)
    r.m.estop(r.t)
    assert r.m.state is State.ESTOP and r.m.motors_cut
    with pytest.raises(MissionStateError):
        r.m.resume(r.t)
    with pytest.raises(MissionStateError):
        r.m.start(two_row_plan(), r.t)
    r.m.stop(r.t)
    assert r.m.state is State.IDLE and not r.m.motors_cut


def test_fault_latches_and_estop_stays_estop():
    r = Run()
    r.m.fault(r.t, "battery 10.2 V below cut-off 10.5 V")
    assert r.m.state is State.FAULT and r.m.motors_cut
    r.m.estop(r.t)
    r.m.fault(r.t, "another")
    assert r.m.state is State.ESTOP


def test_stop_comes_to_rest_then_idle():
    r = Run()
    r.m.start(two_row_plan(), r.t)
    r.steps(50)
    r.m.stop(r.t)
    assert r.m.state is State.STOPPING
    r.until(lambda: r.m.state is State.IDLE)
    assert r.states()[-2:] == ["stopping", "idle"]


def test_invalid_commands():
    r = Run()
    with pytest.raises(MissionStateError):
        r.m.pause(r.t)
    with pytest.raises(MissionStateError):
        r.m.resume(r.t)
    with pytest.raises(MissionStateError):
        r.m.start(two_row_plan(), r.t, resume_index=99)


def test_a_jump_of_the_estimate_is_not_coverage():
    r = Run()
    r.m.start(two_row_plan(), r.t)
    r.until(lambda: r.pose.x_m > 0.6)
    r.pose.x_m = 1.71  # the estimate jumps to the end of row 0
    r.steps(1)
    assert r.m.rows_completed == []
    assert r.m.state is State.TURNING  # the plan goes on; the row is not counted


def test_resume_index_aligns_to_the_motion_start_first():
    r = Run(KinematicPose(1.0, 0.7, 0.0))  # mid row 1, facing the wrong way
    r.m.start(two_row_plan(), r.t, resume_index=3, rows_completed=(0,))
    assert r.m.state is State.ALIGNING
    r.until(lambda: r.m.state is State.TURNING)
    assert (r.pose.x_m, r.pose.y_m) == pytest.approx((1.7, 0.7), abs=0.06)
    r.until(lambda: r.m.state is State.DONE)
    assert r.m.rows_completed == [0, 1]


def test_start_away_from_the_first_line_aligns():
    r = Run(KinematicPose(0.3, 0.3, math.pi / 2))
    r.m.start(two_row_plan(), r.t)
    assert r.m.state is State.ALIGNING
    r.until(lambda: r.m.state is State.ROW)
    assert abs(r.pose.yaw_rad) < CFG.control.heading_tolerance_rad * 1.5


def test_rolling_to_a_stop_after_a_pause_still_counts_along_the_row():
    r = Run()
    r.m.start(two_row_plan(), r.t)
    r.until(lambda: r.pose.x_m > 0.8)
    r.m.pause(r.t)
    before = r.m.progress().distance_along_row_m
    for _ in range(10):  # the motors' ramp: the robot rolls on 4 cm
        r.t += DT
        r.pose.x_m += 0.004
        r.m.step(r.t, r.pose)
    assert r.m.progress().distance_along_row_m == pytest.approx(before + 0.04, abs=0.005)
    r.m.resume(r.t)
    r.until(lambda: r.m.state is State.DONE)
    assert r.m.rows_completed == [0, 1]


def test_a_turn_of_nearly_pi_goes_the_way_the_plan_turns():
    """A plan's ``Rotate`` turns the shorter way from the plan's heading before it; at nearly π
    the robot's measured heading (here 0.02 rad off, as a driven row leaves it) makes the
    other way shorter, and the camera swept the other side: a 2 × 2 demo saw 95.19 % of its
    99.56 % (the bottom strip between its rows unseen)."""
    from raptor.plan import plan_from_json

    plan = plan_from_json({
        "schema": "raptor.plan/1", "bed": {"length_m": 2.0, "width_m": 2.0},
        "start": {"x_m": 1.0, "y_m": 1.0, "yaw_rad": -math.pi / 2},
        "motions": [
            {"kind": "rotate", "at_m": [1.0, 1.0], "heading_rad": math.pi / 2 + 0.01}]})
    # planned: from −π/2 to π/2 + 0.01 is −π + 0.01 the shorter way (clockwise); the robot
    # stands at −π/2 + 0.02, from where counter-clockwise is shorter
    r = Run(KinematicPose(1.0, 1.0, -math.pi / 2 + 0.02))
    r.m.start(plan, r.t)
    omegas = []
    while r.m.state is not State.DONE:
        r.t += DT
        cmd = r.m.step(r.t, r.pose)
        omegas.append(cmd.omega_rad_s)
        r.pose.apply(cmd, DT)
        assert r.t < 30.0
    assert min(omegas) < 0 and max(omegas) <= 1e-9       # clockwise all the way, as planned
