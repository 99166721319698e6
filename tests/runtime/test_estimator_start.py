"""A healthy run starts its estimator cleanly: no measurement counted out of order."""

from __future__ import annotations

import asyncio

import pytest

from raptor.clock import ClockSpec
from raptor.clock import run as run_on_clock
from tests.runtime.harness import SPEED, VIRTUAL, Scenario


@pytest.mark.parametrize("line", [pytest.param("pty", marks=pytest.mark.slow), "nullmodem"])
def test_a_healthy_run_counts_nothing_out_of_order(tmp_path, line):
    """Over ptys on the scaled clock (the real receive stamps; slow) and over null modems."""
    sc = Scenario(tmp_path, line=line)

    async def script(sc: Scenario):
        await sc.ready()
        await asyncio.sleep(2.0)
        return sc.runtime.estimator.stats

    clock = VIRTUAL if line == "nullmodem" else ClockSpec.from_speed(SPEED)
    code, stats = run_on_clock(sc.run(script), clock)
    assert code == 0
    for sensor in ("wheels", "imu", "beacon"):
        assert stats[sensor]["out_of_order"] == 0, stats
    assert stats["beacon"]["accepted"] >= 10  # (health may degrade on a starved host)
    # the fix taken just before the start tick and delivered after it, maybe an IMU sample
    assert 1 <= sum(stats[s]["before_start"] for s in ("wheels", "imu", "beacon")) <= 3, stats
