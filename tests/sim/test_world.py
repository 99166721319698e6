"""The simulated world over real ptys, driven by the real RoboClaw client and Marvelmind reader."""

import asyncio
import json
import math

from drivers.marvelmind.codec import HedgehogPosition
from drivers.marvelmind.reader import MarvelmindReader
from drivers.roboclaw.client import RoboclawClient
from drivers.transport import SerialTransport
from raptor.sim.world import SimWorld, WorldConfig


async def test_commanded_wheels_move_the_body_and_the_beacon_sees_it(tmp_path):
    world = SimWorld(WorldConfig(start=(1.0, 1.0, 0.0)), tmp_path / "dev", tmp_path / "truth.jsonl")
    await world.open()
    fixes: list[HedgehogPosition] = []

    async def drive():
        front = RoboclawClient(SerialTransport(world.device_paths["roboclaw-front"], 38400))
        back = RoboclawClient(SerialTransport(world.device_paths["roboclaw-back"], 38400))
        reader = MarvelmindReader(SerialTransport(world.device_paths["hedgehog"], 115200))
        for c in (front, back):
            await c.open()
        qpps = round(0.2 / (math.pi * 0.065) * 1920)
        async with asyncio.TaskGroup() as tg:
            rt = tg.create_task(reader.run(
                lambda f, _t: fixes.append(f) if isinstance(f, HedgehogPosition) else None))
            for c in (front, back):
                await c.set_speeds(qpps, -qpps)
            await asyncio.sleep(1.0)
            enc = await front.read_encoders()
            for c in (front, back):
                await c.stop()
            await asyncio.sleep(0.3)
            rt.cancel()
        for c in (front, back):
            await c.close()
        return enc

    async with asyncio.TaskGroup() as tg:
        wt = tg.create_task(world.run())
        enc = await drive()
        wt.cancel()

    travelled = world.plant.x_m - 1.0
    assert 0.15 < travelled < 0.21
    assert abs(world.plant.y_m - 1.0) < 0.02
    assert enc.m1_counts > 0 and enc.m2_counts < 0
    valid = [f for f in fixes if f.position_valid]
    assert len(valid) >= 10
    assert abs(valid[-1].x_m - world.plant.x_m) < 0.1
    lines = (tmp_path / "truth.jsonl").read_text().splitlines()
    assert len(lines) > 20
    assert json.loads(lines[-1])["x_m"] > 1.1
