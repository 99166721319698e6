"""A healthy run starts its estimator cleanly: no measurement counted out of order."""

from __future__ import annotations

import asyncio

import pytest

from raptor.clock import ClockSpec
from raptor.clock import run as run_on_clock
from tests.runtime.harness import SPEED, Scenario

pytestmark = pytest.mark.slow


def test_a_healthy_run_counts_nothing_out_of_order(tmp_path):
    sc = Scenario(tmp_path)

    async def script(sc: Scenario):
        await sc.ready()
        await asyncio.sleep(2.0)
        return sc.runtime.estimator.stats

    code, stats = run_on_clock(sc.run(script), ClockSpec.from_speed(SPEED))
    assert code == 0
    for sensor in ("wheels", "imu", "beacon"):
        assert stats[sensor]["out_of_order"] == 0, stats
    assert stats["beacon"]["accepted"] >= 10  # (health may degrade on a starved host)
    # the fix taken just before the start tick and delivered after it, maybe an IMU sample
    assert 1 <= sum(stats[s]["before_start"] for s in ("wheels", "imu", "beacon")) <= 3, stats
