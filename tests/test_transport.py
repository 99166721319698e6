import asyncio
import os

import pytest

from drivers.transport import PortLost, PtyDevice, SerialTransport, TapEvent, TappedTransport


class ListTap:
    def __init__(self):
        self.records = []

    def on_rx(self, port, data, t_s):
        self.records.append(("rx", port, data))

    def on_tx(self, port, data, t_s):
        self.records.append(("tx", port, data))

    def on_event(self, port, event, detail, t_s):
        self.records.append((event, port, detail))


async def test_serial_transport_over_pty_round_trip(tmp_path):
    dev = PtyDevice("sim", link=tmp_path / "dev0")
    await dev.open()
    tap = ListTap()
    client = TappedTransport(SerialTransport(dev.path, 38400), tap, port="front")
    await client.open()
    await client.write(b"\x80\x15")
    assert await asyncio.wait_for(dev.read(), 1.0) == b"\x80\x15"
    await dev.write(b"hello")
    got = b""
    while len(got) < 5:
        got += await asyncio.wait_for(client.read(), 1.0)
    assert got == b"hello"
    await client.close()
    await dev.close()
    kinds = [r[0] for r in tap.records]
    assert kinds[0] is TapEvent.OPEN and kinds[-1] is TapEvent.CLOSE
    assert ("tx", "front", b"\x80\x15") in tap.records


async def test_read_is_cancellation_safe(tmp_path):
    dev = PtyDevice("sim")
    await dev.open()
    client = SerialTransport(dev.path)
    await client.open()
    with pytest.raises(TimeoutError):
        async with asyncio.timeout(0.05):
            await client.read()
    await dev.write(b"abc")
    assert await asyncio.wait_for(client.read(), 1.0) == b"abc"
    await client.close()
    await dev.close()


async def test_unplug_raises_port_lost_and_replug_reconnects(tmp_path):
    dev = PtyDevice("sim", link=tmp_path / "dev0")
    await dev.open()
    client = SerialTransport(dev.path)
    await client.open()
    await dev.unplug()
    with pytest.raises(PortLost):
        async with asyncio.timeout(1.0):
            await client.read()
    assert not os.path.exists(dev.path)
    with pytest.raises(PortLost):
        await client.open()
    await dev.replug()
    await client.open()
    await client.write(b"x")
    assert await asyncio.wait_for(dev.read(), 1.0) == b"x"
    await client.close()
    await dev.close()


async def test_discard_input_drops_pending_bytes():
    dev = PtyDevice("sim")
    await dev.open()
    client = SerialTransport(dev.path)
    await client.open()
    await dev.write(b"stale")
    await asyncio.sleep(0.05)
    assert client.discard_input() == 5
    await dev.write(b"new")
    assert await asyncio.wait_for(client.read(), 1.0) == b"new"
    await client.close()
    await dev.close()



async def test_an_empty_wakeup_is_not_a_lost_port():
    """discard_input can take the bytes a pending wake-up was for; the empty read that
    follows must not look like an unplug — but a real hang-up still does."""
    dev = PtyDevice("sim")
    await dev.open()
    client = SerialTransport(dev.path)
    await client.open()
    await dev.write(b"stale")
    await asyncio.sleep(0.02)
    assert client.discard_input() == 5
    client._on_readable()
    assert client.is_open
    await dev.write(b"ok")
    assert await asyncio.wait_for(client.read(), 1.0) == b"ok"
    await dev.unplug()
    client._on_readable()
    assert not client.is_open
    await client.close()
