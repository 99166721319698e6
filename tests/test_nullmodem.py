"""The transport contract, checked on both lines a simulated device can use: a real pty
(``PtyDevice`` + ``SerialTransport``) and the in-memory null modem — and the twins serving on
either. The null modem also runs on the virtual loop, where the pty tests cannot."""

import asyncio
from dataclasses import dataclass

import pytest

from drivers.marvelmind import HedgehogPosition
from drivers.marvelmind.reader import MarvelmindReader
from drivers.marvelmind.sim import HedgehogSim
from drivers.nullmodem import NullModem, RandomLineFaults
from drivers.roboclaw.client import RoboclawClient
from drivers.roboclaw.errors import RoboclawPortLost
from drivers.roboclaw.sim import RoboclawSim
from drivers.transport import PortLost, PtyDevice, SerialTransport, Transport
from raptor.clock import ClockKind, ClockSpec
from raptor.clock import run as run_on_clock


@dataclass
class Line:
    device: Transport  # a PtyDevice or a NullModemDevice: has unplug() / replug()
    host: Transport


async def make_line(kind: str, tmp_path) -> Line:
    if kind == "pty":
        dev = PtyDevice("dev", link=tmp_path / "dev0")
        await dev.open()
        return Line(dev, SerialTransport(dev.path, 38400, name="host"))
    modem = NullModem("dev")
    await modem.device.open()
    return Line(modem.device, modem.host)


KINDS = ("pty", "nullmodem")


async def read_exactly(t: Transport, n: int, timeout_s: float = 1.0) -> bytes:
    got = b""
    async with asyncio.timeout(timeout_s):
        while len(got) < n:
            got += await t.read()
    return got


@pytest.mark.parametrize("kind", KINDS)
async def test_round_trip_both_ways(kind, tmp_path):
    line = await make_line(kind, tmp_path)
    await line.host.open()
    await line.host.write(b"\x80\x15")
    assert await read_exactly(line.device, 2) == b"\x80\x15"
    await line.device.write(b"hello")
    assert await read_exactly(line.host, 5) == b"hello"
    await line.host.close()
    await line.device.close()


@pytest.mark.parametrize("kind", KINDS)
async def test_a_cancelled_read_loses_no_byte(kind, tmp_path):
    line = await make_line(kind, tmp_path)
    await line.host.open()
    with pytest.raises(TimeoutError):
        async with asyncio.timeout(0.05):
            await line.host.read()
    await line.device.write(b"abc")
    assert await read_exactly(line.host, 3) == b"abc"
    await line.host.close()
    await line.device.close()


@pytest.mark.parametrize("kind", KINDS)
async def test_receive_stamp_is_the_loop_time_the_read_returned(kind, tmp_path):
    line = await make_line(kind, tmp_path)
    await line.host.open()
    loop = asyncio.get_running_loop()
    await line.device.write(b"x")
    before = loop.time()
    await read_exactly(line.host, 1)
    assert line.host.last_rx_t_s is not None
    assert before <= line.host.last_rx_t_s <= loop.time()
    await line.host.close()
    await line.device.close()


@pytest.mark.parametrize("kind", KINDS)
async def test_unplug_loses_the_port_and_replug_reconnects(kind, tmp_path):
    line = await make_line(kind, tmp_path)
    await line.host.open()
    replugged = []
    line.device.on_replug = lambda: replugged.append(True)
    await line.device.unplug()
    with pytest.raises(PortLost):
        async with asyncio.timeout(1.0):
            await line.host.read()
    with pytest.raises(PortLost):
        await line.host.open()
    await line.device.replug()
    assert replugged == [True]
    await line.host.open()
    await line.host.write(b"x")
    assert await read_exactly(line.device, 1) == b"x"
    await line.host.close()
    await line.device.close()


@pytest.mark.parametrize("kind", KINDS)
async def test_discard_input_drops_what_was_not_read(kind, tmp_path):
    line = await make_line(kind, tmp_path)
    await line.host.open()
    await line.device.write(b"stale")
    await asyncio.sleep(0.05)
    assert line.host.discard_input() == 5
    await line.device.write(b"new")
    assert await read_exactly(line.host, 3) == b"new"
    await line.host.close()
    await line.device.close()


async def test_null_modem_bounds_what_it_buffers():
    modem = NullModem("dev", rx_limit=8)
    await modem.device.open()
    await modem.host.open()
    await modem.device.write(b"0123456789ab")
    assert modem.host.rx_overflow_bytes == 4
    assert await modem.host.read() == b"456789ab"


async def test_null_modem_drops_what_the_device_sends_to_a_closed_port():
    modem = NullModem("dev")
    await modem.device.open()
    await modem.device.write(b"lost")
    assert modem.host.dropped_bytes == 4
    await modem.host.open()
    await modem.device.write(b"kept")
    assert await modem.host.read() == b"kept"


async def test_fault_hook_drops_corrupts_and_delays_in_order():
    loop = asyncio.get_running_loop()
    slow = RandomLineFaults(delay_s=0.05)
    modem = NullModem("dev", faults_to_host=slow)
    await modem.device.open()
    await modem.host.open()
    t0 = loop.time()
    await modem.device.write(b"first")
    slow.delay_s = 0.0
    await modem.device.write(b"second")  # not before the delayed write: a wire keeps order
    assert await read_exactly(modem.host, 11) == b"firstsecond"
    assert loop.time() - t0 >= 0.05
    modem.faults_to_host = RandomLineFaults(drop_rate=0.5, seed=3)
    await modem.device.write(bytes(1000))
    await asyncio.sleep(0)
    n = len(modem.host._rx)
    assert 400 < n < 600 and modem.faults_to_host.dropped == 1000 - n
    modem.host.discard_input()
    modem.faults_to_host = RandomLineFaults(corrupt_rate=0.1, seed=3)
    await modem.device.write(bytes(1000))
    got = await modem.host.read()
    assert len(got) == 1000 and sum(1 for b in got if b) == modem.faults_to_host.corrupted > 50


@pytest.mark.parametrize("kind", KINDS)
async def test_roboclaw_twin_serves_the_client(kind, tmp_path):
    line = await make_line(kind, tmp_path)
    sim = RoboclawSim(line.device)
    client = RoboclawClient(line.host, margin_s=0.1)
    async with asyncio.TaskGroup() as tg:
        task = tg.create_task(sim.serve())
        await client.open()
        assert (await client.read_firmware()).startswith("USB Roboclaw")
        await client.set_speeds(1000, -1000)
        await asyncio.sleep(0.2)
        speeds = await client.read_speeds()
        assert speeds.m1_qpps > 0 > speeds.m2_qpps
        await sim.unplug()
        with pytest.raises(RoboclawPortLost):
            await client.read_firmware()
        await sim.replug()
        await client.reconnect()
        assert (await client.read_firmware()).startswith("USB Roboclaw")
        await client.close()
        task.cancel()
    await line.device.close()


@pytest.mark.parametrize("kind", KINDS)
async def test_hedgehog_twin_streams_to_the_reader(kind, tmp_path):
    line = await make_line(kind, tmp_path)
    sim = HedgehogSim(line.device, seed=1)
    reader = MarvelmindReader(line.host, reconnect_delay_s=0.05)
    fixes = []
    async with asyncio.TaskGroup() as tg:
        rt = tg.create_task(reader.run(lambda f, t: fixes.append((f, t))))
        await asyncio.sleep(0.05)
        st = tg.create_task(sim.serve())
        await asyncio.sleep(1.0)
        st.cancel()
        rt.cancel()
    positions = [f for f, _ in fixes if isinstance(f, HedgehogPosition)]
    assert abs(len(positions) - sim.stats["positions_sent"]) <= 1 and len(positions) >= 12
    assert reader.stats["crc_errors"] == 0
    await line.device.close()


def _virtual_run(seconds: float) -> list[tuple[float, int]]:
    """A client polling the twin's encoders on the virtual loop through the null modem."""

    async def main() -> list[tuple[float, int]]:
        modem = NullModem("rc")
        await modem.device.open()
        sim = RoboclawSim(modem.device, wire_time=True, seed=4)
        sim.faults.drop_rate = 0.05
        client = RoboclawClient(modem.host, margin_s=0.01)
        seen = []
        loop = asyncio.get_running_loop()
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(sim.serve())
            await client.open()
            await client.set_speeds(2000, 2000)
            while loop.time() < seconds:
                enc = await client.read_encoders()
                seen.append((loop.time(), enc.m1_counts))
                await asyncio.sleep(0.02)
            await client.close()
            task.cancel()
        return seen

    return run_on_clock(main(), ClockSpec(ClockKind.VIRTUAL))


def test_twin_and_client_on_the_virtual_loop_are_deterministic_and_fast():
    import time

    t0 = time.monotonic()
    a = _virtual_run(30.0)
    wall_s = time.monotonic() - t0
    b = _virtual_run(30.0)
    assert a == b
    assert len(a) > 1000 and a[-1][1] > a[0][1]
    assert wall_s < 15.0  # 30 s of a 50 Hz client, dropped replies included


async def test_latency_delays_every_write_in_order():
    loop = asyncio.get_running_loop()
    modem = NullModem("dev", latency_s=0.03)
    await modem.device.open()
    await modem.host.open()
    t0 = loop.time()
    await modem.host.write(b"ab")
    await modem.host.write(b"cd")
    assert await read_exactly(modem.device, 4) == b"abcd"
    assert loop.time() - t0 >= 0.03
    with pytest.raises(ValueError):
        NullModem("x", latency_s=-1.0)
