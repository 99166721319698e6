"""Regression tests for what the fault campaign found, at the unit seam where each was fixed
(the campaign itself shows them end to end)."""

from __future__ import annotations

import asyncio

from drivers.transport import PtyDevice, SerialTransport


async def test_a_drained_readiness_event_is_not_end_of_file():
    """serial-delay: a late reply made the RoboClaw client discard input while the loop had
    already seen the port readable; the 0-byte read (VMIN = 0) looked like EOF, the port was
    declared lost and the mission paused (13 times on the long bed)."""
    dev = PtyDevice("dev")
    await dev.open()
    port = SerialTransport(dev.path, 38400)
    await port.open()
    try:
        for _ in range(50):
            await dev.write(b"late reply")
            await asyncio.sleep(0)
            port.discard_input()
            await asyncio.sleep(0.001)
            assert port.is_open
        await dev.write(b"ok")
        assert await asyncio.wait_for(port.read(), 1.0) == b"ok"
    finally:
        await port.close()
        await dev.close()


async def test_an_unplugged_pty_is_still_lost():
    from drivers.transport import PortLost

    dev = PtyDevice("dev")
    await dev.open()
    port = SerialTransport(dev.path, 38400)
    await port.open()
    await dev.unplug()
    try:
        await asyncio.wait_for(port.read(), 1.0)
    except PortLost:
        pass
    else:
        raise AssertionError("read after unplug returned data")
    finally:
        await port.close()
