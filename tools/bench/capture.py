"""Capture figures: what recording costs the robot, and how fast a capture replays.

* **Recording CPU per control tick** of realistic traffic — 2 RoboClaws × 3 transactions (speed
  set-point + ack, read both encoders, read status: 12 tap calls), the hedgehog at 16 Hz and its
  IMU streams at 100 Hz (one read each 10 ms), one ``/tick`` JSON record — measured as the whole
  process's CPU time (the writer thread included) minus the same traffic into a tap that does
  nothing, divided by the ticks. The writer is made to flush every 12 ticks (0.24 s), as its timer
  does on the robot, so chunks are as small as in a real run. Baseline: the 20 ms tick; the target
  is ≤ 2 % of one core.
* **Bytes per hour** of that traffic on disk (zstd chunks).
* **Replay speed**: a synthetic 120 s capture of the same traffic replayed through the real
  RoboClaw clients and Marvelmind reader on the virtual loop, every tx byte checked; the issue's
  target is ≤ 5 s for a 120 s mission (this measures reading, transports and drivers; the
  runtime's own work comes on top). CPU time is the figure judged, because the wall time on a
  machine shared by several jobs mostly measures the others.
* **Recording overhead of ``raptor run``** (:func:`bench_run_overhead`): the real runtime at
  50 Hz against ``raptor sim`` (real time, driving a zig-zag), its process CPU (every thread)
  from ``/proc/<pid>/stat`` over a window after READY=1, with the capture on and off — the same
  config otherwise — in alternating runs (on, off, on, off…) so that a change of the machine's
  load hits both. The figure is the difference of the medians, in % of one core.
* **Mission replay** (:func:`bench_mission_replay`): ``raptor replay`` — the real runtime on the
  virtual clock, every byte checked — of a 120 s mission recorded for the purpose (the 5-row
  2x2 m plan, hedgehog raw and fused IMU at 100 Hz, by ``tools.make_capture_fixtures``), and of each
  fixture in ``tests/captures/``: wall and CPU time.
"""

from __future__ import annotations

import asyncio
import struct
import tempfile
import time
from pathlib import Path

from drivers.marvelmind.codec import encode_frame
from drivers.marvelmind.reader import MarvelmindReader
from drivers.roboclaw.client import RoboclawClient
from drivers.roboclaw.codec import Cmd, encode_reply, encode_request
from drivers.transport import TapEvent
from raptor.capture.recorder import Recorder, RecorderConfig
from raptor.capture.replay import ReplaySession
from tools.bench import Result, proc_cpu_s, stop_process

TICK_S = 0.02
_RAW_IMU = struct.Struct("<9hB5xIB3x")  # 0x0003, 32 bytes
_FUSED = struct.Struct("<3i4h3h3hBxIB3x")  # 0x0005, 42 bytes
_POS_MM = struct.Struct("<IiiiBBHH")  # 0x0011, 22 bytes
ADDRESSES = {"roboclaw-front": 0x80, "roboclaw-back": 0x81}


def _qpps(k: int, side: int) -> int:
    return 800 + (k % 250) * 4 * side


def _tick_traffic(k: int) -> list[tuple[str, str, float, bytes]]:
    """Every tap call of control tick ``k``: (direction, port, loop time, bytes)."""
    t = k * TICK_S
    out = []
    for i, (port, addr) in enumerate(ADDRESSES.items()):
        t0 = t + 0.0005 + i * 0.004
        enc = (k * 37 + i, k * 41 + i)
        out += [
            ("tx", port, t0, encode_request(addr, Cmd.SPEED_M1M2, _qpps(k, 1), _qpps(k, -1))),
            ("rx", port, t0 + 0.0008, b"\xff"),
            ("tx", port, t0 + 0.0010, encode_request(addr, Cmd.READ_ENCODERS)),
            ("rx", port, t0 + 0.0016, encode_reply(addr, Cmd.READ_ENCODERS, *enc)),
            ("tx", port, t0 + 0.0018, encode_request(addr, Cmd.READ_STATUS)),
            ("rx", port, t0 + 0.0022, encode_reply(addr, Cmd.READ_STATUS, 0)),
        ]
    for j in range(2):  # raw + fused IMU at 100 Hz, one read every 10 ms
        ti = t + 0.003 + j * 0.01
        n = 2 * k + j
        imu = encode_frame(0x47, 0x0003, _RAW_IMU.pack(n % 50, -n % 30, 981, 1, 2, n % 7, 200,
                                                       -100, 300, 0, n * 10, 7))
        fused = encode_frame(0x47, 0x0005, _FUSED.pack(n, -n, 150, 10000, 0, 0, n % 100, 1, 2,
                                                       0, 3, 4, 5, 0, n * 10, 7))
        out.append(("rx", "hedgehog", ti, imu + fused))
    if k % 25 in (0, 3, 6, 9, 12, 16, 19, 22):  # 8 fixes every 0.5 s = 16 Hz
        pos = encode_frame(0x47, 0x0011, _POS_MM.pack(k * 20, 1000 + k, 500 - k, 1500, 0, 7, 0,
                                                      60))
        out.append(("rx", "hedgehog", t + 0.011, pos))
    return out


class _NullTap:
    def on_rx(self, port, data, t_s): pass

    def on_tx(self, port, data, t_s): pass

    def on_event(self, port, event, detail, t_s): pass

    def log_json(self, topic, obj, t_s): pass


def _drive(tap, traffic, ticks: int, flush_every: int, wait=None) -> None:
    for k in range(ticks):
        for direction, port, t, data in traffic[k]:
            (tap.on_tx if direction == "tx" else tap.on_rx)(port, data, t)
        tap.log_json("/tick", {"tick": k, "t_s": k * TICK_S, "late_s": 0.0002, "state": "row",
                               "v_m_s": 0.2, "omega_rad_s": 0.0, "cut": False,
                               "pose": [0.01 * k, 1.0, 0.0]}, k * TICK_S)
        if wait is not None and (k + 1) % flush_every == 0:
            wait()


def bench_recording(ticks: int) -> list[Result]:
    traffic = [_tick_traffic(k) for k in range(ticks)]
    per_tick = sum(len(t) for t in traffic) / ticks + 1
    c0 = time.process_time()
    _drive(_NullTap(), traffic, ticks, 12)
    base_cpu = time.process_time() - c0
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(RecorderConfig(Path(tmp), flush_period_s=1.0))
        rec.start(t_s=0.0)
        for port in ADDRESSES:
            rec.on_event(port, TapEvent.OPEN, "", 0.0)
        pushed = [len(ADDRESSES) + sum(len(t) + 1 for t in traffic[: 12 * (b + 1)])
                  for b in range(ticks // 12)]

        def wait_flushed() -> None:
            target = pushed.pop(0)
            rec.request_flush()
            while rec.stats().records_written < target:
                time.sleep(0.0005)

        c0 = time.process_time()
        _drive(rec, traffic, ticks, 12, wait_flushed)
        rec.close()
        cpu = time.process_time() - c0 - base_cpu
        st = rec.stats()
    assert st.error is None and st.dropped_records == 0, st
    us_per_tick = cpu / ticks * 1e6
    hours = ticks * TICK_S / 3600
    return [
        Result("capture", "recording CPU per 50 Hz tick", us_per_tick, "us",
               "the 20 ms tick", TICK_S * 1e6, "<= 2 % of a core",
               us_per_tick <= 0.02 * TICK_S * 1e6),
        Result("capture", "recording share of one core at 50 Hz", us_per_tick / (TICK_S * 1e4),
               "%", target="<= 2 %", ok=us_per_tick / (TICK_S * 1e4) <= 2.0),
        Result("capture", "records per tick", per_tick, "records"),
        Result("capture", "capture size", st.bytes_written / hours / 1e6, "MB/h"),
    ]


def synthetic_capture(directory: Path, duration_s: float) -> Path:
    """A capture of ``duration_s`` of the benchmark traffic, written without waiting."""
    ticks = round(duration_s / TICK_S)
    rec = Recorder(RecorderConfig(directory, flush_period_s=0.05, max_pending_records=10**7))
    rec.start(t_s=0.0)
    for port in (*ADDRESSES, "hedgehog"):
        rec.on_event(port, TapEvent.OPEN, "", 0.0)
    _drive(rec, [_tick_traffic(k) for k in range(ticks)], ticks, 10**9)
    rec.close()
    return directory


async def _replayed_robot(session: ReplaySession, ticks: int) -> int:
    loop = asyncio.get_running_loop()
    clients = [RoboclawClient(session.transport(p), address=a, name=p)
               for p, a in ADDRESSES.items()]
    reader = MarvelmindReader(session.transport("hedgehog"))
    frames = []
    for c in clients:
        await c.open()
    async with asyncio.TaskGroup() as tg:
        task = tg.create_task(reader.run(lambda f, t: frames.append(t)))
        for k in range(ticks):
            for i, c in enumerate(clients):
                t0 = k * TICK_S + 0.0005 + i * 0.004
                await asyncio.sleep(max(0.0, t0 - loop.time()))
                await c.set_speeds(_qpps(k, 1), _qpps(k, -1))
                await c.read_encoders()
                await c.read_status()
        await asyncio.sleep(0.05)
        task.cancel()
    return len(frames)


def bench_replay(duration_s: float) -> list[Result]:
    with tempfile.TemporaryDirectory() as tmp:
        synthetic_capture(Path(tmp), duration_s)
        w0, c0 = time.perf_counter(), time.process_time()
        session = ReplaySession(tmp)
        load_cpu_s = time.process_time() - c0
        with asyncio.Runner(loop_factory=session.virtual_loop) as runner:
            frames = runner.run(_replayed_robot(session, round(duration_s / TICK_S)))
        wall_s, cpu_s = time.perf_counter() - w0, time.process_time() - c0
    report = session.report()
    assert report.ok, (report.divergence, report.ports)
    assert frames > duration_s * 100
    scale = 120.0 / duration_s
    return [
        Result("capture", "replay CPU time per 120 s of capture", cpu_s * scale, "s",
               "120 s recorded", 120.0, "<= 5 s", cpu_s * scale <= 5.0),
        Result("capture", "replay wall time per 120 s (machine shared)", wall_s * scale, "s",
               "120 s recorded", 120.0),
        Result("capture", "replay: reading the capture, CPU per 120 s", load_cpu_s * scale, "s"),
    ]


ROOT = Path(__file__).resolve().parents[2]


def run_cpu_percent(capture: bool, window_s: float, warmup_s: float = 2.0) -> float:
    """CPU of ``raptor run`` (% of one core) driving a zig-zag on ``raptor sim`` in real time,
    measured from READY=1 + ``warmup_s`` for ``window_s``; the capture on or off."""
    import json
    import os
    import socket
    import subprocess
    import sys

    from tools.bench.runtime import _zigzag

    py = sys.executable
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryDirectory(prefix="raptor-bench-capture-") as tmp:
        out = Path(tmp)
        sim = subprocess.Popen([py, "-m", "raptor", "sim", "--out", str(out), "--bed", "4x2",
                                "--start", "0.3,0.3,0", "--no-link", "--capture"],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                               env=env, cwd=ROOT)
        runtime = None
        try:
            config = None
            for line in sim.stdout:  # type: ignore[union-attr]
                if line.startswith("config "):
                    config = Path(line.split(" ", 1)[1].strip())
                if line.strip() == "ready":
                    break
            if config is None:
                raise RuntimeError("raptor sim did not start")
            text = config.read_text()
            if not capture:  # the same config with the [capture] table switched off
                head, _, tail = text.partition("[capture]")
                text = head + "[capture]" + tail.replace("enabled = true", "enabled = false", 1)
            config.write_text(text)
            plan = out / "plan.json"
            plan.write_text(json.dumps(_zigzag(4.0, 2.0, 0.3, 0.35)))
            notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            notify.bind(str(out / "notify"))
            notify.settimeout(60.0)
            runtime = subprocess.Popen(
                [py, "-m", "raptor", "run", "--config", str(config), "--plan", str(plan),
                 "--start", "--log-level", "warning"], stderr=subprocess.DEVNULL, cwd=ROOT,
                env=env | {"NOTIFY_SOCKET": str(out / "notify")})
            while not notify.recv(4096).startswith(b"READY=1"):
                pass
            time.sleep(warmup_s)
            c0, w0 = sum(proc_cpu_s(runtime.pid)), time.monotonic()
            time.sleep(window_s)
            c1, w1 = sum(proc_cpu_s(runtime.pid)), time.monotonic()
            if runtime.poll() is not None:
                raise RuntimeError(f"raptor run exited ({runtime.returncode}) in the window")
            recorded = any((out / "captures").glob("*.mcap"))
            if recorded != capture:
                raise RuntimeError(f"capture {'on' if capture else 'off'} but files: {recorded}")
        finally:
            for proc in (runtime, sim):
                stop_process(proc, 15)
    return 100.0 * (c1 - c0) / (w1 - w0)


def bench_run_overhead(pairs: int, window_s: float) -> list[Result]:
    import os
    import statistics

    on, off = [], []
    for _ in range(pairs):
        on.append(run_cpu_percent(True, window_s))
        off.append(run_cpu_percent(False, window_s))
    m_on, m_off = statistics.median(on), statistics.median(off)
    overhead = m_on - m_off
    load = os.getloadavg()[0]
    return [
        Result("capture", f"raptor run CPU, capture on (median of {pairs}, {window_s:g} s)",
               m_on, "%", "capture off", m_off),
        Result("capture", f"recording overhead of raptor run at 50 Hz (load {load:.1f})",
               overhead, "% of a core", target="<= 2 %", ok=overhead <= 2.0),
    ]


def _replay_timed(path: Path) -> tuple[float, float, dict]:
    """(wall s, CPU s, report) of ``raptor replay PATH`` run in this process."""
    import contextlib
    import io
    import json

    from raptor.cli import main

    out = io.StringIO()
    w0, c0 = time.perf_counter(), time.process_time()
    with contextlib.redirect_stdout(out):
        code = main(["replay", str(path), "--json"])
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    report = json.loads(out.getvalue())
    if code != 0 or report["divergence"] is not None:
        raise RuntimeError(f"replay of {path} did not reproduce it: {report['divergence']}")
    return wall, cpu, report


def record_mission(directory: Path, duration_s: float = 120.0, speed: float = 4.0) -> Path:
    """A ``duration_s`` capture of the whole 5-row 2x2 m mission (then at rest), with the
    hedgehog's raw and fused IMU at 100 Hz."""
    from raptor import clock
    from tools import make_capture_fixtures as mcf

    # the runtime's start-up (≈1 s of wall time, K loop seconds) comes before its capture
    fx = mcf.Fixture("bench-mission", "bench", rows=None, fused_imu=True,
                     min_duration_s=duration_s + 2.5 * speed)
    for _ in range(3):
        with tempfile.TemporaryDirectory(prefix="raptor-bench-mission-") as tmp:
            facts = clock.run(mcf.record(fx, Path(tmp), speed, 300.0),
                              clock.ClockSpec.from_speed(speed))
            if mcf._as_meant(fx, facts) is None:
                dst = directory / "mission-120s.mcap"
                mcf.repack(Path(tmp) / "captures", dst)
                return dst
    raise RuntimeError("could not record a complete 120 s mission in 3 attempts")


def bench_mission_replay(quick: bool) -> list[Result]:
    from raptor.capture.reader import read_capture

    results = []
    if not quick:
        with tempfile.TemporaryDirectory() as tmp:
            path = record_mission(Path(tmp))
            cap = read_capture(path)
            span_s = (cap.end_ns - cap.start_ns) / 1e9
            wall, cpu, _ = _replay_timed(path)
        results += [
            Result("capture", f"raptor replay of a {span_s:.0f} s mission, wall (loaded)",
                   wall, "s", "recorded", span_s, "<= 5 s", wall <= 5.0),
            Result("capture", f"raptor replay of a {span_s:.0f} s mission, CPU", cpu, "s",
                   "recorded", span_s, "<= 5 s", cpu <= 5.0),
        ]
    spans_s, cpus_s = [], []
    for path in sorted((ROOT / "tests" / "captures").glob("*.mcap")):
        cap = read_capture(path)
        if not any(j.topic == "/tick" for j in cap.json):
            continue  # not a runtime recording (the imported hedgehog stream)
        span_s = (cap.end_ns - cap.start_ns) / 1e9
        wall, cpu, _ = _replay_timed(path)
        spans_s.append(span_s)
        cpus_s.append(cpu)
        results.append(Result("capture", f"raptor replay {path.stem}, wall / CPU {cpu:.2f} s",
                              wall, "s", "recorded", span_s))
    if spans_s:
        # reading and replaying every fixture in this process, scaled to a 120 s mission (a
        # fresh `raptor replay` process adds its imports, ≈1.1 s of CPU idle, half of it
        # scipy.stats under filterpy; docs/capture.md, Replay speed)
        per_120_s = sum(cpus_s) / sum(spans_s) * 120.0
        results.append(Result("capture", "raptor replay CPU per 120 s recorded (fixtures)",
                              per_120_s, "s", "120 s recorded", 120.0, "<= 5 s",
                              per_120_s <= 5.0))
    return results


def run(quick: bool) -> list[Result]:
    return (bench_recording(500 if quick else 3000) + bench_replay(10.0 if quick else 120.0)
            + bench_mission_replay(quick)
            + bench_run_overhead(1 if quick else 3, 10.0 if quick else 30.0))


if __name__ == "__main__":
    import sys

    for r in run(quick="--quick" in sys.argv):
        print(r)
