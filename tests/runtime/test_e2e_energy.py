"""Energy and the battery end to end: the real runtime and drivers over null modems (virtual
time) against the simulated world, whose RoboClaws report the plant's duty, currents and battery
voltage."""

from __future__ import annotations

import pytest

from raptor.clock import run as run_on_clock
from raptor.runtime.api import CommandError, ErrorCode
from raptor.sim.battery import BatteryConfig
from tests.mission.util import two_row_plan
from tests.runtime.harness import VIRTUAL, Scenario, wait_until, world_config


def run(coro):
    return run_on_clock(coro, VIRTUAL)


def test_a_mission_measures_its_energy_per_motion_from_the_controllers(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan())

    async def script(sc: Scenario):
        await sc.ready()
        await sc.command("start")
        await wait_until(lambda: sc.state == "done", 60.0, "mission done")
        return (await sc.command("status"))["energy"]

    code, energy = run(sc.run(script))
    assert code == 0
    meter = sc.runtime.core.energy.meter
    motions = meter.motions()
    assert [m.tag.index for m in motions] == list(range(len(two_row_plan().motions)))
    rows = [m for m in motions if m.tag.row is not None]
    assert all(m.motor_j > 0 and m.unmeasured_s == 0 for m in rows)
    driving_s = sum(m.duration_s for m in motions)
    for name in ("roboclaw_front", "roboclaw_back"):
        assert meter.samples(name) >= 10 * driving_s, name     # ≥ 10 Hz while moving
    assert energy["mission_j"] == pytest.approx(sum(m.energy_j for m in motions), abs=0.01)
    assert energy["row_j_per_m"] > 0 and energy["battery"]["soc"] > 0.9


def test_a_start_on_a_flat_battery_is_refused_with_both_figures(tmp_path):
    sc = Scenario(tmp_path, line="nullmodem", plan=two_row_plan(),
                  world=world_config(battery=BatteryConfig(initial_soc=0.08)),
                  overrides={"limits": {"battery_cutoff_v": 9.0}})

    async def script(sc: Scenario):
        await sc.ready()
        await wait_until(lambda: sc.runtime.core.energy.battery is not None, 5.0, "a voltage")
        with pytest.raises(CommandError) as err:
            await sc.command("start")
        return err.value

    code, err = run(sc.run(script))
    assert code == 0 and err.code is ErrorCode.INVALID_STATE
    assert "battery: the plan needs" in str(err) and "but only 0 J is left" in str(err)
    assert sc.state == "idle" and sc.commanded() == [0, 0, 0, 0]
