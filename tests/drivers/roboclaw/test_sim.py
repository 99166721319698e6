"""Simulator behaviour a client relies on: serial timeout, packet timeout, fragments, CLI."""

import asyncio
import os
import signal
import sys

import pytest

from drivers.roboclaw.client import RoboclawClient
from drivers.roboclaw.codec import Cmd, Encoders, encode_request
from drivers.roboclaw.parser import decode_reply
from drivers.roboclaw.sim import RoboclawSim
from drivers.transport import PtyDevice, SerialTransport


async def read_exactly(transport, n, timeout_s=1.0):
    got = b""
    async with asyncio.timeout(timeout_s):
        while len(got) < n:
            got += await transport.read(n - len(got))
    return got


async def test_serial_timeout_expiry_stops_both_motors(rig):
    await rig.client.set_serial_timeout(0.3)
    await rig.client.set_speeds(3000, -3000)
    for _ in range(8):  # traffic keeps the timer alive
        await asyncio.sleep(0.05)
        await rig.client.read_encoders()
    assert rig.sim.stats.serial_timeouts == 0
    assert rig.sim.motors[0].commanded_qpps == 3000
    await asyncio.sleep(0.45)
    assert rig.sim.stats.serial_timeouts == 1 and rig.sim.serial_timeout_expired
    assert [m.commanded_qpps for m in rig.sim.motors] == [0, 0]
    await asyncio.sleep(0.2)
    speeds = await rig.client.read_speeds()
    assert abs(speeds.m1_qpps) < 50 and abs(speeds.m2_qpps) < 50
    await rig.client.set_speeds(100, 100)  # a new packet re-arms the timer
    await asyncio.sleep(0.45)
    assert rig.sim.stats.serial_timeouts == 2


async def test_serial_timeout_zero_disables(rig):
    await rig.client.set_serial_timeout(0.1)
    await rig.client.set_serial_timeout(0)
    await rig.client.set_speeds(500, 500)
    await asyncio.sleep(0.25)
    assert rig.sim.stats.serial_timeouts == 0 and rig.sim.motors[0].commanded_qpps == 500


async def test_serial_timeout_on_motion_commands_only(make_rig):
    rig = await make_rig(sim_kwargs={"timeout_resets_on_any_packet": False})
    await rig.client.set_serial_timeout(0.2)
    await rig.client.set_speeds(1000, 1000)
    for _ in range(5):
        await asyncio.sleep(0.06)
        await rig.client.read_encoders()
    assert rig.sim.stats.serial_timeouts == 1


async def test_fragmented_request_is_reassembled_and_gap_discards(rig):
    raw = rig.client.transport
    wire = encode_request(0x80, Cmd.SPEED_M1M2, 1234, -1234)
    for i in range(len(wire)):  # byte-wise writer, like some vendor libraries
        await raw.write(wire[i : i + 1])
    assert await read_exactly(raw, 1) == b"\xff"
    assert rig.sim.motors[0].commanded_qpps == 1234
    await raw.write(wire[:6])
    await asyncio.sleep(0.05)  # longer than the 10 ms packet timeout
    await raw.write(wire[6:])
    await raw.write(b"\x80\x4e")
    reply = await read_exactly(raw, 10)
    assert isinstance(decode_reply(0x80, Cmd.READ_ENCODERS, reply), Encoders)
    assert rig.sim.stats.ignored.get("packet timeout") == 1


async def test_plant_drives_an_external_clock(rig):
    sim = rig.sim
    sim.external_clock = True
    steps = []
    sim.on_step = steps.append
    await rig.client.set_speeds(1000, 1000)
    before = sim.motors[0].encoder_counts
    await asyncio.sleep(0.1)
    assert sim.motors[0].encoder_counts == before  # nobody stepped it
    for _ in range(100):
        sim.step(0.01)
    assert sim.motors[0].speed_qpps == pytest.approx(1000, abs=1)
    assert 900 < sim.motors[0].encoder_counts - before < 1000
    assert len(steps) == 100


def test_sim_on_a_scaled_clock_times_out_in_loop_time():
    from raptor.clock import ScaledEventLoop  # test-only: the runtime's scaled clock

    async def scenario():
        device = PtyDevice("sim")
        await device.open()
        sim = RoboclawSim(device)
        task = asyncio.create_task(sim.serve())
        client = RoboclawClient(SerialTransport(device.path), margin_s=0.5)
        await client.open()
        await client.set_serial_timeout(2.0)
        await client.set_speeds(1000, 1000)
        await asyncio.sleep(2.5)  # 2.5 s of loop time = 0.25 s of wall time at K = 10
        expired = sim.stats.serial_timeouts
        await client.close()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await device.close()
        return expired

    loop = ScaledEventLoop(10.0)
    try:
        t0 = loop.time()
        assert loop.run_until_complete(scenario()) == 1
        assert loop.time() - t0 >= 2.5
    finally:
        loop.close()


async def test_cli_prints_path_and_stops_on_sigterm(tmp_path):
    link = tmp_path / "rc0"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "drivers.roboclaw.sim", "--address", "0x81", "--link", str(link),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    try:
        line = await asyncio.wait_for(proc.stdout.readline(), 10)
        assert line.decode().strip() == str(link) and os.path.islink(link)
        client = RoboclawClient(SerialTransport(str(link)), address=0x81, margin_s=0.2)
        await client.open()
        assert (await client.read_firmware()).startswith("USB Roboclaw")
        await client.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = await asyncio.wait_for(proc.wait(), 10)
    assert rc == 0, (await proc.stderr.read()).decode()


async def test_cli_rejects_bad_address():
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "drivers.roboclaw.sim", "--address", "0x90",
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    _, err = await asyncio.wait_for(proc.communicate(), 10)
    assert proc.returncode == 2 and b"--address" in err and b"Traceback" not in err


async def test_cli_rejects_an_impossible_link(tmp_path):
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "drivers.roboclaw.sim", "--link", str(tmp_path / "no" / "rc0"),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    _, err = await asyncio.wait_for(proc.communicate(), 10)
    assert proc.returncode == 2 and err.startswith(b"--link") and b"Traceback" not in err
