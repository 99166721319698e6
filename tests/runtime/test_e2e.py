"""The runtime end to end: real drivers against the simulated world — over null modems on the
virtual loop (deterministic, immune to a loaded host, with the real robot's timing limits), or
over real ptys on a scaled clock where the pty itself or a wall-clock stall is what is tested.

The pty runs of a whole mission (the termios path end to end, a pty's port loss) are ``slow``:
they take tens of seconds on the scaled clock and need its widened margins (see the harness);
CI runs them in its ``-m slow`` pass."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from drivers.marvelmind.sim import Outage
from drivers.roboclaw import StatusFlag
from raptor.clock import ClockSpec, VirtualEventLoop
from raptor.clock import run as run_on_clock
from raptor.runtime.api import CommandError, ErrorCode
from raptor.runtime.app import Runtime
from raptor.runtime.notify import Notifier
from raptor.sim.world import HedgehogConfig
from tests.mission.util import two_row_plan
from tests.runtime.harness import SPEED, VIRTUAL, Scenario, wait_until, world_config


def run(coro, line: str = "pty"):
    """On the scaled clock over ptys; on the virtual loop over null modems."""
    return run_on_clock(coro, VIRTUAL if line == "nullmodem" else ClockSpec.from_speed(SPEED))


#: the tests that also run over real ptys on a scaled clock (slow: see the module docstring)
LINES = pytest.mark.parametrize("line", [pytest.param("pty", marks=pytest.mark.slow),
                                         "nullmodem"])


@LINES
def test_short_plan_completes(tmp_path, line):
    sc = Scenario(tmp_path, plan=two_row_plan(), line=line)

    async def script(sc: Scenario):
        await sc.ready()
        # the serial timeout was set (command 14) before anything moved
        for dev, sim in zip(sc.runtime.roboclaws, (sc.world.front, sc.world.back), strict=True):
            assert sim.serial_timeout_s == pytest.approx(dev.cfg.serial_timeout_s)
        reply = await sc.command("start")
        assert reply["state"] in ("row", "aligning")
        await wait_until(lambda: sc.state == "done", 60.0, "mission done")
        return sc.runtime.mission.progress()

    code, progress = run(sc.run(script), line)
    assert code == 0
    assert progress.rows_completed == (0, 1)
    states = [tr.state.value for tr in sc.runtime.mission.transitions]
    assert states[-1] == "done" and "turning" in states and "transition" in states
    truth = sc.world.plant
    assert (truth.x_m, truth.y_m) == pytest.approx((0.3, 0.7), abs=0.08)
    assert sc.world.plant.collisions == 0
    assert sc.commanded() == [0, 0, 0, 0]
    assert max(abs(v) for v in sc.world_motor_speeds) < 1.0


def _truth(sc: Scenario) -> tuple[float, float]:
    return sc.world.plant.x_m, sc.world.plant.y_m


def test_pause_holds_position_and_resume_continues_the_row(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan())

    async def script(sc: Scenario):
        await sc.ready()
        await sc.command("start")
        await wait_until(lambda: sc.state == "row" and sc.world.plant.x_m > 0.8, 30.0, "mid row")
        reply = await sc.command("pause")
        assert reply["state"] == "paused"
        await asyncio.sleep(1.0)  # come to rest
        held = _truth(sc)
        await asyncio.sleep(1.5)
        assert math.dist(held, _truth(sc)) < 0.01
        assert sc.commanded() == [0, 0, 0, 0]
        with pytest.raises(CommandError) as info:
            await sc.command("start")
        assert info.value.code is ErrorCode.INVALID_STATE
        reply = await sc.command("resume")
        assert reply["state"] == "row"  # the same row, not from its start
        assert sc.runtime.mission.motion_index == 0
        await wait_until(lambda: sc.state == "done", 60.0, "mission done")
        return sc.runtime.mission.progress()

    code, progress = run(sc.run(script), "nullmodem")
    assert code == 0 and progress.rows_completed == (0, 1)


def test_estop_cuts_the_motors_at_once_and_latches(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(), start=True)

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "row" and sc.world.plant.v_m_s > 0.15, 30.0,
                         "driving")
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        reply = await sc.command("estop")
        assert reply["state"] == "estop" and reply["motors_stopped"] is True
        assert sc.commanded() == [0, 0, 0, 0]  # already when the reply comes
        latency = loop.time() - t0
        await wait_until(lambda: abs(sc.world.plant.v_m_s) < 0.005, 2.0, "at rest")
        with pytest.raises(CommandError) as info:
            await sc.command("resume")
        assert info.value.code is ErrorCode.INVALID_STATE and "latched" in info.value.reason
        await asyncio.sleep(0.5)
        assert sc.commanded() == [0, 0, 0, 0] and sc.state == "estop"
        assert (await sc.command("stop"))["state"] == "idle"
        return latency

    code, latency = run(sc.run(script), "nullmodem")
    assert code == 0 and latency < 0.1


@LINES
def test_controller_vanishing_mid_row_stops_the_motors_and_reconnects(tmp_path, line):
    sc = Scenario(tmp_path, plan=two_row_plan(), start=True, line=line)

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "row" and sc.world.plant.x_m > 0.7, 30.0,
                         "mid row")
        front = sc.runtime.roboclaws[0]
        unplug = asyncio.create_task(sc.world.front.unplug(duration_s=1.5))
        await wait_until(lambda: sc.state == "paused", 1.0, "paused by the hold")
        assert "roboclaw_front" in sc.runtime.mission.reason
        # the back controller is commanded to zero by us, the front one stops by its serial
        # timeout (it cannot hear us)
        await wait_until(lambda: [m.commanded_qpps for m in sc.world.back.motors] == [0, 0],
                         0.2, "back stopped")
        await wait_until(lambda: abs(sc.world.plant.v_m_s) < 0.005, 1.5, "robot at rest")
        assert sc.world.front.stats.serial_timeouts >= 1
        await unplug
        await wait_until(lambda: front.connects == 2, 10.0,
                         lambda: f"front reconnected ({front.last_error}, "
                                 f"{front.client.stats.as_dict()})")
        assert sc.world.front.serial_timeout_s == pytest.approx(front.cfg.serial_timeout_s)
        await wait_until(lambda: sc.state == "row", 2.0, "resumed by itself")
        await wait_until(lambda: sc.state == "done", 60.0, "mission done")
        return front.client.stats.as_dict()

    code, stats = run(sc.run(script), line)
    assert code == 0
    assert stats["port_lost"] >= 1 and stats["reconnects"] >= 1
    assert sc.runtime.mission.rows_completed == [0, 1]


def test_beacon_outage_holds_and_resumes_by_itself(tmp_path):
    world = world_config(hedgehog=HedgehogConfig(outages=(Outage(6.0, 3.0, silent=True),)))
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(), start=True, world=world)

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "paused", 20.0, "paused by the outage")
        assert "no beacon fix" in sc.runtime.mission.reason
        await wait_until(lambda: sc.state not in ("paused",), 10.0, "resumed")
        await wait_until(lambda: sc.state == "done", 60.0, "mission done")

    code, _ = run(sc.run(script), "nullmodem")
    assert code == 0 and sc.runtime.mission.rows_completed == [0, 1]
    reasons = [tr.reason for tr in sc.runtime.mission.transitions]
    assert any("beacon cleared" in r for r in reasons)


def test_controller_fault_and_low_battery_fault_the_mission(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(), start=True,
                  overrides={"control": {"status_period_s": 0.2}})

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "row" and sc.world.plant.x_m > 0.5, 30.0, "row")
        sc.world.front.raise_status(StatusFlag.M1_DRIVER_FAULT)
        await wait_until(lambda: sc.state == "fault", 1.0, "fault")
        assert "roboclaw_front" in sc.runtime.mission.reason
        await wait_until(lambda: sc.commanded() == [0, 0, 0, 0], 0.2, "motors cut")
        await sc.command("stop")
        await asyncio.sleep(0.1)
        assert sc.state == "fault"  # the fault is still there: the latch comes back
        sc.world.front.clear_status(StatusFlag.M1_DRIVER_FAULT)
        await asyncio.sleep(0.5)
        await sc.command("stop")
        assert sc.state == "idle"

    code, _ = run(sc.run(script), "nullmodem")
    assert code == 0


def test_low_battery_faults(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(), start=True,
                  overrides={"limits": {"battery_cutoff_v": 12.7,
                                        "battery_cutoff_delay_s": 0.5},
                             "control": {"status_period_s": 0.2}})

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "fault", 10.0, "battery fault")
        assert "below the cut-off 12.70 V" in sc.runtime.mission.reason
        await wait_until(lambda: sc.commanded() == [0, 0, 0, 0], 0.2, "motors cut")

    code, _ = run(sc.run(script), "nullmodem")
    assert code == 0


def _stall(line: str, seconds: float) -> None:
    """The whole event loop stalls for ``seconds`` of loop time: the scaled clock's blocking
    sleep, or the virtual clock moved on with nothing run."""
    if line == "pty":
        time.sleep(seconds / SPEED)
    else:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualEventLoop)
        loop.stall(seconds)


@LINES
def test_a_stalled_control_loop_faults_and_cuts(tmp_path, line):
    sc = Scenario(tmp_path, plan=two_row_plan(), start=True, line=line)

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "row" and sc.world.plant.v_m_s > 0.15, 30.0,
                         "driving")
        _stall(line, 1.5)
        await wait_until(lambda: sc.state == "fault", 0.5, "overrun fault")
        assert "schedule" in sc.runtime.mission.reason
        await wait_until(lambda: sc.commanded() == [0, 0, 0, 0], 0.2, "motors cut")
        return sc.runtime.timing.overruns

    code, overruns = run(sc.run(script), line)
    assert code == 0 and overruns >= 50


@LINES
def test_a_stalled_loop_at_rest_is_counted_but_not_a_fault(tmp_path, line):
    sc = Scenario(tmp_path, plan=two_row_plan(), start=False, line=line)

    async def script(sc: Scenario):
        await wait_until(lambda: sc.runtime.estimator is not None, 30.0, "first pose")
        _stall(line, 1.5)  # nothing moves: the motors are commanded to zero already
        await asyncio.sleep(0.5)
        assert sc.state == "idle"
        return sc.runtime.timing.overruns

    code, overruns = run(sc.run(script), line)
    assert code == 0 and overruns >= 50


def test_restart_resumes_from_the_journal_after_the_last_completed_row(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(), start=True)

    async def script(sc: Scenario):
        m = sc.runtime.mission
        await wait_until(lambda: m.state.value == "row" and m.motion_index == 4
                         and sc.world.plant.x_m < 1.45, 60.0, "early in row 1")
        first = sc.runtime
        first.request_shutdown("simulated crash")
        assert await sc.runtime_task == 0
        journal = first.journal.read()
        assert journal.rows_completed == (0,) and journal.resume_index == 1
        # the service restarts: a new runtime on the same state directory and plan
        again = Runtime(sc.cfg, plan=two_row_plan(), notifier=Notifier({}),
                        journal_fsync=False, transport_factory=sc.host_end)
        sc.runtime = again
        task = asyncio.create_task(again.run())
        try:
            await wait_until(lambda: again.mission.state.value == "done", 60.0, "done again")
        finally:
            again.request_shutdown("end")
            assert await task == 0
        return again.mission

    _, mission = run(sc.run(script), "nullmodem")
    reasons = [tr.reason for tr in mission.transitions]
    assert reasons[0] == "start, resuming at motion 1"
    assert mission.rows_completed == [0, 1]


def test_stop_brings_the_robot_to_rest(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(), start=True)

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "row" and sc.world.plant.v_m_s > 0.15, 30.0,
                         "driving")
        assert (await sc.command("stop"))["state"] == "stopping"
        await wait_until(lambda: sc.state == "idle", 5.0, "idle")
        assert abs(sc.world.plant.v_m_s) < 0.01
        await wait_until(lambda: sc.runtime.journal.read().state == "idle", 1.0,
                         "journal: idle (not resumed after a restart)")

    code, _ = run(sc.run(script), "nullmodem")
    assert code == 0


def test_an_unhandled_error_stops_the_motors_and_exits_1(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(), start=True)

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "row" and sc.world.plant.v_m_s > 0.15, 30.0,
                         "driving")

        def broken(*_a, **_kw):
            raise ZeroDivisionError("a bug in the mission")

        sc.runtime.mission.step = broken
        await asyncio.wait_for(asyncio.shield(sc.runtime_task), 5.0)

    code, _ = run(sc.run(script), "nullmodem")
    assert code == 1
    assert sc.commanded() == [0, 0, 0, 0]
    assert "ZeroDivisionError" in sc.runtime.exit_reason


def test_fused_heading_is_fed_when_the_estimator_uses_it(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(), start=True,
                  overrides={"estimator": {"heading_mode": "relative"}})

    async def script(sc: Scenario):
        await wait_until(lambda: sc.state == "done", 60.0, "mission done")
        return sc.runtime.estimator.stats

    code, stats = run(sc.run(script), "nullmodem")
    assert code == 0 and sc.runtime.mission.rows_completed == [0, 1]
    assert stats["heading"]["accepted"] > 100
