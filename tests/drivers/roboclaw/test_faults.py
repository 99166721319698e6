"""Injected faults: the client recovers, only typed errors escape, the counters tell the truth.

Each test fixes the encoder counts of stopped motors first, so every reading the client accepts
can be checked for exactness: a corrupted reply that slipped through would show.
"""

import asyncio

from drivers.roboclaw.codec import Encoders
from drivers.roboclaw.errors import RoboclawError, RoboclawPortLost, RoboclawTimeout
from drivers.roboclaw.sim import SimFaults

EXPECTED = Encoders(123456, -7)


async def prepare(rig):
    await rig.client.set_encoder(1, EXPECTED.m1_counts)
    await rig.client.set_encoder(2, EXPECTED.m2_counts)


async def hammer(client, n):
    """Alternate a read and a write like a control loop; return the typed errors seen."""
    errors = []
    for i in range(n):
        try:
            if i % 2:
                await client.stop()
            else:
                assert await client.read_encoders() == EXPECTED
        except RoboclawError as exc:
            errors.append(exc)
    return errors


def assert_consistent(stats, errors):
    assert stats.transactions == stats.ok + stats.failed
    assert stats.failed == len(errors)
    attempts_failed = stats.crc_errors + stats.bad_acks + stats.timeouts + stats.frame_errors
    # Every failed attempt was either retried or ended a transaction that gave up (3 attempts).
    assert attempts_failed == stats.retries + 3 * stats.failed


async def test_one_percent_byte_corruption(make_rig):
    rig = await make_rig(margin_s=0.1, sim_kwargs={"seed": 1})
    await prepare(rig)
    base = rig.client.stats.snapshot()
    rig.sim.faults = SimFaults(corrupt_rate=0.01)
    errors = await hammer(rig.client, 400)
    s = rig.client.stats
    corrupted = rig.sim.stats.corrupted_replies
    assert corrupted >= 10
    assert s.crc_errors + s.bad_acks == corrupted
    assert s.crc_errors > 0 and s.bad_acks > 0
    assert s.timeouts == base.timeouts == 0
    assert_consistent(s, errors)


async def test_dropped_replies(make_rig):
    rig = await make_rig(margin_s=0.08, sim_kwargs={"seed": 2})
    await prepare(rig)
    rig.sim.faults = SimFaults(drop_rate=0.1)
    errors = await hammer(rig.client, 200)
    s = rig.client.stats
    assert rig.sim.stats.dropped_replies >= 5
    assert s.timeouts == rig.sim.stats.dropped_replies
    assert all(isinstance(e, RoboclawTimeout) for e in errors)
    assert_consistent(s, errors)


async def test_30ms_delays_with_default_margin(make_rig):
    rig = await make_rig(margin_s=0.015, sim_kwargs={"seed": 3})
    await prepare(rig)
    rig.sim.faults = SimFaults(delay_s=0.030, delay_rate=0.2)
    errors = await hammer(rig.client, 100)
    s = rig.client.stats
    delayed = rig.sim.stats.delayed_replies
    assert delayed >= 5
    # Each late reply costs one timeout at most: the retry may consume it (same data, older).
    # A loaded machine can add the odd real timeout of its own, hence the small slack.
    assert 1 <= s.timeouts <= delayed + 2
    assert_consistent(s, errors)
    rig.sim.faults = SimFaults()
    await asyncio.sleep(0.05)
    assert await rig.client.read_encoders() == EXPECTED


async def test_30ms_delays_within_a_wider_margin_cost_nothing(make_rig):
    rig = await make_rig(margin_s=0.08, sim_kwargs={"seed": 4})
    await prepare(rig)
    rig.sim.faults = SimFaults(delay_s=0.030, delay_rate=0.5)
    errors = await hammer(rig.client, 30)
    assert not errors and rig.client.stats.timeouts == 0
    assert rig.sim.stats.delayed_replies >= 5


async def test_everything_at_once_then_recovery(make_rig):
    rig = await make_rig(margin_s=0.03, sim_kwargs={"seed": 5})
    await prepare(rig)
    rig.sim.faults = SimFaults(corrupt_rate=0.01, drop_rate=0.05, delay_s=0.03, delay_rate=0.05)
    errors = []

    async def device_task():
        while True:
            try:
                await rig.client.read_encoders()
                await rig.client.set_speeds(0, 0)
            except RoboclawError as exc:  # anything else fails the test
                errors.append(exc)
            await asyncio.sleep(0.005)

    async with asyncio.TaskGroup() as tg:
        task = tg.create_task(device_task())
        await asyncio.sleep(0.3)
        await rig.sim.unplug(duration_s=0.3)
        await asyncio.sleep(rig.client.reconnect_interval_s + 0.3)
        task.cancel()
    rig.sim.faults = SimFaults()
    await asyncio.sleep(0.05)
    assert await rig.client.read_encoders() == EXPECTED
    s = rig.client.stats
    assert s.port_lost == 1 and s.reconnects == 1
    assert any(isinstance(e, RoboclawPortLost) for e in errors)
    assert s.transactions == s.ok + s.failed + s.cancelled


async def test_queued_move_is_never_resent(make_rig):
    rig = await make_rig(margin_s=0.03)
    rig.sim.faults = SimFaults(drop_rate=1.0)
    try:
        await rig.client.buffered_move(1000, 100, 10**6, 100, 10**6, replace=False)
    except RoboclawTimeout:
        pass
    else:
        raise AssertionError("a dropped ack must surface as a timeout")
    s = rig.client.stats
    assert (s.timeouts, s.retries, s.not_retried) == (1, 0, 1)
    assert rig.sim.stats.requests == 1  # the device saw (and queued) it exactly once
    try:  # a replacing move is a set-point: retried as usual
        await rig.client.buffered_move(1000, 100, 10**6, 100, 10**6, replace=True)
    except RoboclawTimeout:
        pass
    assert rig.client.stats.retries == 2 and rig.sim.stats.requests == 4


async def test_line_noise_before_replies(make_rig):
    rig = await make_rig(margin_s=0.1, sim_kwargs={"seed": 6})
    await prepare(rig)
    rig.sim.faults = SimFaults(garbage_rate=0.05)
    errors = await hammer(rig.client, 200)
    s = rig.client.stats
    bursts = rig.sim.stats.garbage_bursts
    assert bursts >= 3
    # A burst desynchronises that one reply (CRC error or bad ack), except an ack burst that
    # happens to start with FF (then the rest is stray and flushed before the next request).
    assert bursts - 3 <= s.crc_errors + s.bad_acks <= bursts
    assert s.timeouts == 0
    assert_consistent(s, errors)
