"""USB unplug and replug: typed errors, a rate-limited reconnect, truthful counters."""

import asyncio

import pytest

from drivers.roboclaw.errors import RoboclawError, RoboclawPortLost


async def test_unplug_replug_recovers(rig):
    client, sim = rig.client, rig.sim
    await client.set_speeds(1000, 1000)
    await sim.unplug()
    with pytest.raises(RoboclawPortLost):
        await client.read_encoders()
    assert client.stats.port_lost == 1 and not client.is_open
    with pytest.raises(RoboclawPortLost):  # device still gone: reopen fails, counted
        await client.reconnect()
    assert client.stats.reconnect_failures >= 1
    with pytest.raises(RoboclawPortLost, match="next reconnect attempt"):
        await client.read_encoders()  # rate-limited: no open() attempt at all
    failures = client.stats.reconnect_failures
    await sim.replug()
    await asyncio.sleep(client.reconnect_interval_s)
    enc = await client.read_encoders()  # reconnects on its own
    assert enc.m1_counts > 0
    assert client.stats.reconnects == 1 and client.stats.reconnect_failures == failures
    assert sim.motors[0].commanded_qpps == 1000  # the controller kept its command


async def test_device_task_loop_rides_through_unplug(rig):
    client, sim = rig.client, rig.sim
    errors, readings = [], 0

    async def device_task():
        nonlocal readings
        while True:
            try:
                await client.read_encoders()
                readings += 1
            except RoboclawError as exc:
                errors.append(type(exc))
            await asyncio.sleep(0.01)

    task = asyncio.create_task(device_task())
    await asyncio.sleep(0.1)
    await sim.unplug(duration_s=0.4)
    before = readings
    await asyncio.sleep(client.reconnect_interval_s + 0.3)  # the next allowed attempt, and some
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    s = client.stats
    assert readings > before, f"no reading after replug: {s}"
    assert set(errors) == {RoboclawPortLost}, s
    assert s.reconnects == 1 and s.port_lost == 1, s
    assert s.transactions == s.ok + s.failed + s.cancelled and s.failed == len(errors)
    # The rate limit held: at most one open() per interval while the device was away.
    assert s.reconnect_failures <= 0.4 / client.reconnect_interval_s + 1


async def test_closed_client_refuses(rig):
    await rig.client.close()
    with pytest.raises(RoboclawPortLost, match="closed"):
        await rig.client.read_encoders()
