"""Replay through the real drivers: RoboClaw client + Marvelmind reader against their simulators."""

import asyncio

import pytest

from drivers.marvelmind.codec import HedgehogPosition
from drivers.marvelmind.reader import MarvelmindReader
from drivers.marvelmind.sim import HedgehogSim
from drivers.roboclaw.client import RoboclawClient
from drivers.roboclaw.errors import RoboclawError
from drivers.roboclaw.sim import RoboclawSim
from drivers.transport import PtyDevice, SerialTransport, TappedTransport
from raptor.capture.reader import read_capture
from raptor.capture.recorder import Recorder, RecorderConfig
from raptor.capture.replay import ReplaySession

TICKS = 40


async def robot(front, hedgehog, *, ticks_s=None, log_json=None, gain_qpps_per_m=1000):
    """A miniature runtime: 50 Hz, three RoboClaw transactions a tick, the beacon in a task.

    Recording, it schedules ticks from its clock and logs them on ``/tick``; replaying, it is
    given the recorded schedule ``ticks_s`` (what raptor.runtime must do too).
    """
    loop = asyncio.get_running_loop()
    client = RoboclawClient(front, name="front")
    reader = MarvelmindReader(hedgehog)
    fixes = []

    def on_frame(frame, t_s):
        if isinstance(frame, HedgehogPosition):
            fixes.append((t_s, frame.x_m, frame.y_m))

    await client.open()
    out = [await client.read_firmware()]
    async with asyncio.TaskGroup() as tg:
        reading = tg.create_task(reader.run(on_frame))
        t0 = loop.time()
        for k in range(TICKS):
            t_k = ticks_s[k] if ticks_s is not None else t0 + (k + 1) * 0.02
            await asyncio.sleep(max(0.0, t_k - loop.time()))
            if log_json is not None:
                log_json("/tick", {"tick": k, "t_s": t_k, "late_s": loop.time() - t_k}, t_k)
            x_m = next((x for t, x, _ in reversed(fixes) if t <= t_k), 0.0)
            qpps = round(gain_qpps_per_m * x_m) + 10 * k
            try:
                await client.set_speeds(qpps, -qpps)
                out.append((k, qpps, await client.read_encoders(), await client.read_status()))
            except RoboclawError as exc:
                out.append((k, qpps, type(exc).__name__))
        reading.cancel()
    await client.close()
    stats = reader.stats
    stats.pop("connected")
    return out, [(x, y) for _, x, y in fixes], stats, client.stats.as_dict()


async def record(directory):
    front_dev = PtyDevice("front-sim")
    hedge_dev = PtyDevice("hedgehog-sim")
    await front_dev.open()
    await hedge_dev.open()
    rc_sim = RoboclawSim(front_dev)
    hh_sim = HedgehogSim(hedge_dev, noise_m=0.05, seed=3)
    with Recorder(RecorderConfig(directory)) as rec:
        front = TappedTransport(SerialTransport(front_dev.path, 38400), rec, port="front")
        hedgehog = TappedTransport(SerialTransport(hedge_dev.path, 115200), rec,
                                   port="hedgehog")
        async with asyncio.TaskGroup() as tg:
            sims = [tg.create_task(rc_sim.serve()), tg.create_task(hh_sim.serve())]
            result = await robot(front, hedgehog, log_json=rec.log_json)
            for s in sims:
                s.cancel()
    await front_dev.close()
    await hedge_dev.close()
    return result, read_capture(directory)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return asyncio.run(record(tmp_path_factory.mktemp("drivers")))


def replay(cap, **kw):
    session = ReplaySession(cap)
    with asyncio.Runner(loop_factory=session.virtual_loop) as runner:
        result = runner.run(robot(session.transport("front"), session.transport("hedgehog"),
                                  ticks_s=session.tick_times(), **kw))
    return result, session.report()


def test_real_drivers_replay_byte_exact(recorded):
    (out, fixes, reader_stats, client_stats), cap = recorded
    assert cap.problems == []
    assert out[0].startswith("USB Roboclaw")
    assert sum(1 for o in out[1:] if len(o) == 4) >= TICKS - 2
    assert len(fixes) >= 8 and reader_stats["crc_errors"] == 0
    (r_out, r_fixes, r_reader, r_client), report = replay(cap)
    assert report.divergence is None, report.divergence
    assert r_out == out
    assert r_fixes == fixes
    assert r_reader == reader_stats
    assert r_client == client_stats
    front = report.ports["front"]
    assert front.tx_bytes_matched == front.tx_bytes_recorded > TICKS * 10
    assert front.rx_bytes_served == front.rx_bytes_recorded


def test_real_drivers_replay_detects_changed_commands(recorded):
    _, cap = recorded
    _, report = replay(cap, gain_qpps_per_m=1100)
    d = report.divergence
    # The gain only matters once a fix with x != 0 is in; the first changed speed command is
    # then reported, on the RoboClaw's port.
    assert d is not None and d.port == "front" and d.reason == "tx bytes differ"
    assert d.expected[:2] == d.got[:2] == bytes([0x80, 37])  # address, SPEED_M1M2
