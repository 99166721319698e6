"""The runtime end to end: real drivers over real ptys against the simulated world."""

from __future__ import annotations

import pytest

from raptor.clock import ClockSpec
from raptor.clock import run as run_on_clock
from tests.mission.util import two_row_plan
from tests.runtime.harness import SPEED, Scenario, wait_until

pytestmark = pytest.mark.slow


def run(coro):
    return run_on_clock(coro, ClockSpec.from_speed(SPEED))


def test_short_plan_completes(tmp_path):
    sc = Scenario(tmp_path, plan=two_row_plan())

    async def script(sc: Scenario):
        await sc.ready()
        # the serial timeout was set (command 14) before anything moved
        for dev, sim in zip(sc.runtime.roboclaws, (sc.world.front, sc.world.back), strict=True):
            assert sim.serial_timeout_s == pytest.approx(dev.cfg.serial_timeout_s)
        reply = await sc.command("start")
        assert reply["state"] in ("row", "aligning")
        await wait_until(lambda: sc.state == "done", 60.0, "mission done")
        return sc.runtime.mission.progress()

    code, progress = run(sc.run(script))
    assert code == 0
    assert progress.rows_completed == (0, 1)
    states = [tr.state.value for tr in sc.runtime.mission.transitions]
    assert states[-1] == "done" and "turning" in states and "transition" in states
    truth = sc.world.plant
    assert (truth.x_m, truth.y_m) == pytest.approx((0.3, 0.7), abs=0.08)
    assert sc.world.plant.collisions == 0
    assert sc.commanded() == [0, 0, 0, 0]
    assert max(abs(v) for v in sc.world_motor_speeds) < 1.0
