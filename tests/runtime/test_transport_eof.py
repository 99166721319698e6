"""A tty read that finds nothing is not the end of the file.

pyserial opens ports with VMIN=0/VTIME=0, so a read of a tty with no data returns b"" rather
than EAGAIN. That happens when ``discard_input`` drains the kernel buffer between the loop's
readiness report and the reader callback (after a late reply, say): the transport must not
take it for a lost device. A real hang-up (the other side gone) must still be one.
"""

from __future__ import annotations

import asyncio

from drivers.transport import PtyDevice, SerialTransport


async def test_an_empty_read_without_hangup_keeps_the_port():
    dev = PtyDevice("dev")
    await dev.open()
    port = SerialTransport(dev.slave_path, 38400)
    await port.open()
    try:
        await dev.write(b"\x01\x02")
        await asyncio.sleep(0.05)
        assert port.discard_input() == 2
        port._on_readable()  # the callback the loop had queued before the drain
        assert port.is_open
        await dev.write(b"\x03")
        async with asyncio.timeout(1.0):
            assert await port.read() == b"\x03"
    finally:
        await port.close()
        await dev.close()


async def test_a_hangup_is_still_a_lost_port():
    dev = PtyDevice("dev")
    await dev.open()
    port = SerialTransport(dev.slave_path, 38400)
    await port.open()
    try:
        await dev.close()  # the device side goes away
        async with asyncio.timeout(1.0):
            while port.is_open:
                await asyncio.sleep(0.01)
    finally:
        await port.close()
