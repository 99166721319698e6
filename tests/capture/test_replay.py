import asyncio
import time

import pytest

from drivers.transport import PortLost, PtyDevice, SerialTransport, TappedTransport
from raptor.capture import format as fmt
from raptor.capture.reader import Capture, read_capture
from raptor.capture.recorder import Recorder, RecorderConfig
from raptor.capture.replay import ReplayError, ReplaySession, ReplayTransport
from tests.capture import toy

TICKS = 50


async def _record_run(directory, *, unplug_at_s=None, replug_at_s=None):
    """A real run over ptys on the real loop, recorded through the tap."""
    rc_dev = PtyDevice("rc-sim", link=directory / "rc")
    bc_dev = PtyDevice("beacon-sim")
    await rc_dev.open()
    await bc_dev.open()
    with Recorder(RecorderConfig(directory / "cap"), runtime_config={"ticks": TICKS}) as rec:
        rc = TappedTransport(SerialTransport(rc_dev.path, 38400), rec, port="rc")
        beacon = TappedTransport(SerialTransport(bc_dev.path, 115200), rec, port="beacon")
        ctrl = toy.ToyController(rc, beacon, TICKS)

        async def faults():
            if unplug_at_s is None:
                return
            await asyncio.sleep(unplug_at_s)
            await rc_dev.unplug()
            await asyncio.sleep(replug_at_s - unplug_at_s)
            await rc_dev.replug()

        async with asyncio.TaskGroup() as tg:
            servers = [tg.create_task(toy.serve_controller(rc_dev)),
                       tg.create_task(toy.serve_beacon(bc_dev))]
            tg.create_task(faults())
            results = await ctrl.run()
            for s in servers:
                s.cancel()
    await rc_dev.close()
    await bc_dev.close()
    return results, read_capture(directory / "cap")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return asyncio.run(_record_run(tmp_path_factory.mktemp("run")))


@pytest.fixture(scope="module")
def recorded_unplug(tmp_path_factory):
    return asyncio.run(_record_run(tmp_path_factory.mktemp("unplug"), unplug_at_s=0.35,
                                   replug_at_s=0.55))


def replay(capture: Capture, gain: int = 3, loop_factory=None):
    session = ReplaySession(capture)
    ctrl = toy.ToyController(session.transport("rc"), session.transport("beacon"), TICKS, gain)
    with asyncio.Runner(loop_factory=loop_factory or session.virtual_loop) as runner:
        runner.run(ctrl.run())
    return ctrl, session.report()


def test_replay_reproduces_the_recorded_run_byte_for_byte(recorded):
    results, cap = recorded
    assert cap.problems == []
    assert sum(1 for r in results if isinstance(r[2], int)) >= TICKS - 3  # a healthy run
    ctrl, report = replay(cap)
    assert report.divergence is None, report.divergence
    assert ctrl.results == results
    rc = report.ports["rc"]
    assert rc.tx_bytes_matched == rc.tx_bytes_recorded == TICKS * 5
    assert rc.rx_bytes_served == rc.rx_bytes_recorded
    assert report.ports["beacon"].rx_bytes_served > 0


def test_replayed_rx_carry_their_recorded_times(recorded):
    _, cap = recorded
    ctrl, _ = replay(cap)
    recorded_rx = [r.t_s for r in cap.port_records("beacon") if r.kind is fmt.Kind.RX]
    stamps = sorted({t for t, _ in ctrl.fixes})
    assert stamps and all(min(abs(s - r) for r in recorded_rx) < 1e-9 for s in stamps)


def test_two_replays_are_identical(recorded):
    _, cap = recorded
    a, ra = replay(cap)
    b, rb = replay(cap)
    assert a.results == b.results
    assert a.fixes == b.fixes
    assert a.tick_times == b.tick_times
    assert ra == rb


def test_changed_control_code_is_reported_as_divergence(recorded):
    results, cap = recorded
    ctrl, report = replay(cap, gain=4)
    d = report.divergence
    assert d is not None and not report.ok
    first_fix_tick = next(k for k, (r, n) in enumerate(zip(results, ctrl.results, strict=True))
                          if r != n)
    assert d.port == "rc" and d.reason == "tx bytes differ"
    assert d.tx_offset // 5 == first_fix_tick  # the first request whose bytes changed
    rec_tx = [r for r in cap.port_records("rc") if r.kind is fmt.Kind.TX]
    assert d.recorded_t_s == rec_tx[first_fix_tick].t_s
    assert d.expected != d.got and len(d.got) == 5
    assert d.expected == rec_tx[first_fix_tick].data  # aligned with the write that differs
    assert d.tx_offset % 5 in (2, 3)  # the first differing byte is in the argument
    assert "rc: tx bytes differ at t=" in str(d) and d.expected.hex(" ") in str(d)


def test_a_single_changed_tx_byte_is_reported_with_time_port_and_bytes(recorded):
    _, cap = recorded

    async def main(session):
        rc = session.transport("rc")
        await rc.open()
        rec_tx = [r for r in cap.port_records("rc") if r.kind is fmt.Kind.TX]
        await rc.write(rec_tx[0].data)
        bad = bytearray(rec_tx[1].data)
        bad[3] ^= 0x01
        await asyncio.sleep(rec_tx[1].t_s - asyncio.get_running_loop().time())
        await rc.write(bytes(bad))
        return rec_tx[1], bytes(bad)

    session = ReplaySession(cap)
    with asyncio.Runner(loop_factory=session.virtual_loop) as r:
        second, bad = r.run(main(session))
    d = session.divergence
    assert (d.port, d.tx_offset, d.reason) == ("rc", 5 + 3, "tx bytes differ")
    assert d.t_s == pytest.approx(second.t_s, abs=1e-6) and d.recorded_t_s == second.t_s
    assert (d.expected, d.got) == (second.data, bad)


def test_rx_is_served_in_order_and_replies_wait_for_their_request(recorded):
    _, cap = recorded

    async def main(session):
        loop = asyncio.get_running_loop()
        rc = session.transport("rc")
        await rc.open()
        rec = cap.port_records("rc")
        first_tx = next(i for i, r in enumerate(rec) if r.kind is fmt.Kind.TX)
        reply = rec[first_tx + 1]
        assert reply.kind is fmt.Kind.RX
        # Nothing arrives while the request is not sent, however long we wait.
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(reply.t_s - loop.time() + 5.0):
                await rc.read()
        t_sent = loop.time()
        await rc.write(rec[first_tx].data)
        got = await rc.read()
        lag = loop.time() - t_sent
        return got, reply, lag, rec[first_tx]

    session = ReplaySession(cap)
    with asyncio.Runner(loop_factory=session.virtual_loop) as r:
        got, reply, lag, tx = r.run(main(session))
    assert got == reply.data
    assert lag == pytest.approx(reply.t_s - tx.t_s, abs=1e-6)  # the recorded request→reply delay

    async def stream(session):
        beacon = session.transport("beacon")
        await beacon.open()
        loop = asyncio.get_running_loop()
        out = []
        while len(out) < 5:
            data = await beacon.read()
            out.append((loop.time(), data))
        return out

    session = ReplaySession(cap)
    with asyncio.Runner(loop_factory=session.virtual_loop) as r:
        got = r.run(stream(session))
    rec_rx = [x for x in cap.port_records("beacon") if x.kind is fmt.Kind.RX][:5]
    assert [d for _, d in got] == [x.data for x in rec_rx]
    assert [t for t, _ in got] == pytest.approx([x.t_s for x in rec_rx], abs=1e-6)  # recorded times


def test_unplug_and_reconnect_are_replayed(recorded_unplug):
    results, cap = recorded_unplug
    kinds = [r.kind for r in cap.port_records("rc")]
    assert fmt.Kind.ERROR in kinds and fmt.Kind.RECONNECT in kinds
    statuses = [r[-1] for r in results]
    assert "lost" in statuses and "absent" in statuses and "reopened" in statuses
    ctrl, report = replay(cap)
    assert report.divergence is None, report.divergence
    assert ctrl.results == results
    assert report.ports["rc"].losses_replayed == 1
    assert report.ports["rc"].opens == 2


def test_replay_also_runs_paced_on_a_real_loop(recorded):
    _, cap = recorded
    rec = cap.port_records("rc")
    rec_tx = [r for r in rec if r.kind is fmt.Kind.TX][:10]
    rec_rx = [r for r in rec if r.kind is fmt.Kind.RX][:10]

    async def main(session):
        loop = asyncio.get_running_loop()
        rc = session.transport("rc")
        await rc.open()
        t0 = loop.time()
        got = []
        for tx in rec_tx:
            await asyncio.sleep(max(0.0, tx.t_s + session.offset_s - loop.time()))
            await rc.write(tx.data)
            buf = b""
            while len(buf) < 4:
                buf += await rc.read()
            got.append(buf)
        return got, loop.time() - t0

    session = ReplaySession(cap)
    got, elapsed_s = asyncio.run(main(session))  # an ordinary loop: replies at recorded pace
    assert got == [r.data for r in rec_rx]
    assert session.divergence is None
    assert elapsed_s == pytest.approx(rec_rx[-1].t_s - rec_tx[0].t_s, abs=0.1)


def test_writes_beyond_the_recording_diverge_and_unknown_ports_are_refused(recorded):
    _, cap = recorded
    with pytest.raises(ReplayError, match="no port 'front'; it has beacon, rc"):
        ReplaySession(cap).transport("front")

    async def main(session):
        rc = session.transport("rc")
        await rc.open()
        for r in cap.port_records("rc"):
            if r.kind is fmt.Kind.TX:
                await rc.write(r.data)
        await rc.write(b"\x01")
        await rc.close()
        with pytest.raises(PortLost, match="not open"):
            await rc.write(b"\x02")
        with pytest.raises(PortLost, match="not open"):
            await session.transport("beacon").read()

    session = ReplaySession(cap)
    with asyncio.Runner(loop_factory=session.virtual_loop) as r:
        r.run(main(session))
    assert session.divergence.reason == "tx after the end of the recorded tx"
    assert session.divergence.got == b"\x01" and session.divergence.expected == b""
    assert session.diverged.is_set()


def test_transport_accepts_a_capture_directly(recorded):
    _, cap = recorded
    t = ReplayTransport(cap, "beacon")
    assert t.name == "beacon" and not t.is_open and t.discard_input() == 0


async def _stalled_run(directory, ticks_s, replay_session=None):
    """A ticker hands a value to a device task that requests it and waits 30 ms for each
    reply; the third request goes unanswered and, while it waits, the loop is starved for
    80 ms (recorded) — a tick came due before that timeout and ran after it, and the next
    request carries the tick's value. Replayed: the same code on the recorded tick times."""
    loop = asyncio.get_running_loop()
    if replay_session is None:
        dev = PtyDevice("stall-sim")
        await dev.open()
        rec = Recorder(RecorderConfig(directory / "cap"), runtime_config={})
        rec.__enter__()
        port = TappedTransport(SerialTransport(dev.path, 38400), rec, port="rc")
    else:
        port = replay_session.transport("rc")
    value = [0]
    sent: list[bytes] = []

    async def serve():
        n = 0
        while True:
            buf = await dev.read(5)
            n += 1
            if n != 3:
                await dev.write(b"\x80" + buf[1:4])

    async def ticker():
        for t in ticks_s:
            await asyncio.sleep(max(0.0, t - loop.time()))
            value[0] += 1
            if replay_session is None:
                rec.log_json("/tick", {"ran_s": loop.time()}, loop.time())

    async def device():
        await port.open()
        for k in range(6):
            packet = toy.request(0x25, value[0] * 16 + k)
            sent.append(packet)
            await port.write(packet)
            if k == 2 and replay_session is None:
                loop.call_later(0.01, time.sleep, 0.08)  # the starved host
            try:
                async with asyncio.timeout(0.03):
                    await port.read(4)
            except TimeoutError:
                pass
        await port.close()

    async with asyncio.TaskGroup() as tg:
        server = tg.create_task(serve()) if replay_session is None else None
        tg.create_task(ticker())
        await tg.create_task(device())
        if server is not None:
            server.cancel()
    if replay_session is None:
        rec.close()
        await dev.close()
    return sent


def test_a_reply_timeout_in_a_starved_recording_replays_as_late_as_it_fired(tmp_path):
    """The tap records when a given-up read was given up; the replay gives it up no earlier,
    so the tick that ran first in the starved recording runs first in the replay too."""
    async def record():
        t0 = asyncio.get_running_loop().time()
        return await _stalled_run(tmp_path, [t0 + 0.005 * (i + 1) for i in range(40)])

    recorded_sent = asyncio.run(record())
    cap = read_capture(tmp_path / "cap")
    assert any(r.kind is fmt.Kind.CANCELLED for r in cap.serial)
    session = ReplaySession(cap)
    ran = [j.obj["ran_s"] for j in cap.json if j.topic == "/tick"]
    with asyncio.Runner(loop_factory=session.virtual_loop) as runner:
        replayed_sent = runner.run(_stalled_run(tmp_path, ran, session))
    assert session.divergence is None, session.divergence
    assert replayed_sent == recorded_sent


def test_a_read_left_waiting_is_woken_by_close_with_port_lost(recorded):
    """A read waiting past the recorded rx (its wake-up is a bare future, not an Event) ends
    with PortLost when the port closes, and a read cancelled meanwhile leaves no stale wake-up
    behind."""
    _, cap = recorded
    n_rx = sum(len(r.data) for r in cap.port_records("beacon") if r.kind is fmt.Kind.RX)

    async def main(session):
        beacon = session.transport("beacon")
        await beacon.open()
        got = 0
        while got < n_rx:
            got += len(await beacon.read())
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(1.0):
                await beacon.read()  # nothing more was recorded
        waiting = asyncio.create_task(beacon.read())
        await asyncio.sleep(5.0)
        assert not waiting.done()
        await beacon.close()
        with pytest.raises(PortLost, match="not open"):
            await waiting
        return got

    session = ReplaySession(cap)
    with asyncio.Runner(loop_factory=session.virtual_loop) as r:
        assert r.run(main(session)) == n_rx


def test_write_due_returns_when_the_recorded_run_wrote_next(recorded):
    """A caller that decides what to write just before writing (the RoboClaw device: a stop
    once shutdown began) waits for the recorded write's moment first, so its decision sees
    what the recorded run's did — also where a starved recording wrote late. A live line's
    ``write_due`` returns at once."""
    _, cap = recorded

    async def main(session):
        loop = asyncio.get_running_loop()
        rc = session.transport("rc")
        await rc.open()
        t_open = loop.time()
        await rc.write_due()
        return t_open, loop.time()

    session = ReplaySession(cap)
    with asyncio.Runner(loop_factory=session.virtual_loop) as r:
        t_open, t_due = r.run(main(session))
    first_tx = next(x for x in cap.port_records("rc") if x.kind is fmt.Kind.TX)
    assert t_due == pytest.approx(first_tx.t_s, abs=1e-9) and t_due > t_open


def test_a_live_line_is_always_due(tmp_path):
    async def main():
        dev = PtyDevice("rc-sim")
        await dev.open()
        line = SerialTransport(dev.path, 38400)
        await line.open()
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await TappedTransport(line, _NullTap()).write_due()
        t1 = loop.time()
        await line.close()
        await dev.close()
        return t1 - t0

    assert asyncio.run(main()) < 0.01


class _NullTap:
    def on_rx(self, port, data, t_s):
        pass

    def on_tx(self, port, data, t_s):
        pass

    def on_event(self, port, event, detail, t_s):
        pass
