"""Zenoh link figures: command round trip, e-stop to zero speed, telemetry, CPU, publish cost.

The robot side runs in its own process (``python -m tools.bench.link robot [SIM_PATH]``): the
real :class:`~raptor.link.robot.ZenohRobotLink` on ``tcp/127.0.0.1:0`` with a small handler
that drives a real :class:`~drivers.roboclaw.client.RoboclawClient` against the RoboClaw
simulator (``python -m drivers.roboclaw.sim``, a third process, over a pty). The benchmark
process is the operator.

* **Command round trip**: ``cmd/status`` through the link (decode, hand over to the loop,
  handler, encode, reply), strictly alternating with a bare Zenoh queryable in the same robot
  process answering from its own thread (the baseline), so machine load hits both alike.
* **E-stop to zero speed**: ``cmd/estop`` → the handler sends speed 0 to both motors and awaits
  the controller's ack → the time at which the ack arrived (CLOCK_MONOTONIC, shared by the
  processes) minus the time the operator sent the query. Before each e-stop the motors are set
  running with ``cmd/start``. (The full runtime adds its own dispatch; this is the link's path.)
* **Telemetry throughput**: the robot publishes poses back to back through ``publish_pose``;
  the operator counts what arrives (congestion control DROP, so losses are counted, not hidden).
* **CPU the link adds**: the robot process runs a 50 Hz loop for a while, once publishing pose
  10 Hz + state, health, telemetry 1 Hz to a connected subscriber and once publishing nothing;
  the difference of process CPU time over wall time.
* **publish cost with a slow subscriber**: in this process, ``publish_pose`` call durations at
  100 Hz while a subscriber's callback takes 200 ms per sample (it never keeps up).
* **What a burst costs the real runtime's loop** (also ``python -m tools.bench.link burst
  [--rounds N] [--burst M]``, one JSON object): once ``raptor run`` has a pose, each round sends
  ``--burst`` ``cmd/status`` queries at once from a client session, waits for every one to end
  and then 1 s. The capture's ``/tick`` records (each tick's ``late_s``, on the monotonic clock
  this process shares) are cut into the 0.5 s after each burst and the same length of quiet
  before it: per window kind, ticks, ticks later than 5 / 10 / 20 ms (20 ms = a whole period: a
  missed tick) and the worst lateness; and the replies by kind (``ok``, ``busy``, or
  ``NoReply``: left in Zenoh's queue beyond both budgets).

The real runtime (the e-stop and burst figures) runs as on the robot: the simulated world in
this process, ``raptor run`` (real clock, link listening on loopback) its own process.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import statistics
import sys
import threading
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

from tools.bench import Result

BENCH = "link"
POSE = {"t_s": 0.0, "x_m": 1.234, "y_m": 0.567, "yaw_rad": 0.1, "v_m_s": 0.2,
        "omega_rad_s": 0.0, "position_sigma_m": 0.012, "health": "ok"}
STATE = {"t_s": 0.0, "state": "row", "reason": "", "plan_id": "0123456789abcdef",
         "motion_index": 3, "n_motions": 20, "row": 1, "n_rows": 5,
         "distance_along_row_m": 1.5, "rows_completed": [0]}
HEALTH = {"t_s": 0.0, "estimator": {"health": "ok", "position_sigma_m": 0.012,
                                    "beacon_age_s": 0.05, "gated": 1, "updates": 1000},
          "devices": {n: {"connected": True, "last_ok_age_s": 0.02, "firmware": "v4.2.8"}
                      for n in ("front", "back", "hedgehog")}, "holds": [], "fault": None}
TELEMETRY = {"t_s": 0.0, "battery_v": {"front": 12.1, "back": 12.0},
             "currents_a": {"front": [0.5, 0.6], "back": [0.5, 0.4]},
             "temperature_c": {"front": 31.0, "back": 30.5},
             "drivers": {n: {"transactions": 10000, "crc_errors": 0, "timeouts": 1,
                             "retries": 1, "reconnects": 0} for n in ("front", "back")},
             "loop": {"rate_hz": 50.0, "period_p50_s": 0.02, "jitter_p50_s": 0.0002,
                      "jitter_p99_s": 0.001, "overruns": 0, "ticks": 100000}}


def _pct(values: list[float], q: float) -> float:
    return statistics.quantiles(values, n=100, method="inclusive")[q - 1] if len(values) > 1 \
        else values[0]


# ---- robot side (its own process) -------------------------------------------------------------

class _BenchHandler:
    def __init__(self, client: Any) -> None:
        self.client = client
        self.state = "idle"

    async def handle_command(self, verb: str, args: dict[str, Any]) -> dict[str, Any]:
        if verb == "start" and self.client is not None:
            await self.client.set_speeds(2000, 2000)
            self.state = "running"
        elif verb == "estop" and self.client is not None:
            await self.client.stop()
            self.state = "estop"
            return {"state": self.state, "reason": "", "zero_at_s": time.monotonic()}
        return {"state": self.state, "reason": ""}


async def _cpu_window(link: Any, seconds: float, publish: bool) -> float:
    """Run a 50 Hz loop for ``seconds``; returns the process CPU time it took."""
    loop = asyncio.get_running_loop()
    c0, t0 = time.process_time(), loop.time()
    tick = 0
    while (now := loop.time()) - t0 < seconds:
        if publish:
            if tick % 5 == 0:
                link.publish_pose({**POSE, "t_s": now})
            if tick % 50 == 0:
                link.publish_state({**STATE, "t_s": now})
                link.publish_health({**HEALTH, "t_s": now})
                link.publish_telemetry({**TELEMETRY, "t_s": now})
        tick += 1
        await asyncio.sleep(max(0.0, t0 + tick * 0.02 - loop.time()))
    return time.process_time() - c0


async def robot_side(sim_path: str | None) -> None:
    import signal

    import zenoh

    from raptor.link.client import hand_over
    from raptor.link.config import Mode, ZenohSettings, listening_locators
    from raptor.link.keys import RobotKeys
    from raptor.link.robot import CommandBudget, ZenohRobotLink

    client = None
    if sim_path:
        from drivers.roboclaw.client import RoboclawClient
        from drivers.transport import SerialTransport
        client = RoboclawClient(SerialTransport(sim_path, 38400))
        await client.open()
    link = ZenohRobotLink(RobotKeys("bench"), ZenohSettings(
        mode=Mode.PEER, listen=("tcp/127.0.0.1:0",), adminspace=True))
    # back-to-back round trips measure latency, not the flood policy (50 commands/s)
    link.budget = CommandBudget(rate_per_s=1e9, burst=1e9)
    loop = asyncio.get_running_loop()
    task = asyncio.create_task(link.run(_BenchHandler(client)))
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, task.cancel)
    await link.ready.wait()
    session = link.session

    def echo(query: zenoh.Query) -> None:
        query.reply(query.key_expr, query.payload.to_bytes() if query.payload else b"")
        query.drop()

    async def flood(query: zenoh.Query, n: int) -> None:
        t0 = time.perf_counter()
        for i in range(n):
            link.publish_pose({**POSE, "t_s": float(i)})
        reply(query, {"publish_s": time.perf_counter() - t0})

    async def cpu(query: zenoh.Query, seconds: float, publish: bool) -> None:
        reply(query, {"cpu_s": await _cpu_window(link, seconds, publish)})

    def reply(query: zenoh.Query, doc: dict[str, Any]) -> None:
        query.reply(query.key_expr, json.dumps(doc).encode())
        query.drop()

    background: set[asyncio.Task] = set()

    def on_loop(query: zenoh.Query, doc: dict[str, Any]) -> None:
        coro = (flood(query, doc["n"]) if doc["op"] == "flood"
                else cpu(query, doc["seconds"], doc["publish"]))
        t = asyncio.ensure_future(coro)
        background.add(t)
        t.add_done_callback(background.discard)

    extra = [session.declare_queryable("bench/echo", echo),
             session.declare_queryable("bench/run", lambda q: hand_over(
                 loop, on_loop, q, json.loads(q.payload.to_bytes())))]
    locator = (await asyncio.to_thread(listening_locators, session))[0]
    print(json.dumps({"locator": locator}), flush=True)
    try:
        await task
    except asyncio.CancelledError:
        pass
    finally:
        for e in extra:
            e.undeclare()
        if client is not None:
            await client.close()


# ---- operator side (the benchmark process) ---------------------------------------------------

async def _get_json(session: Any, key: str, doc: dict[str, Any], timeout_s: float) -> Any:
    replies = await asyncio.to_thread(lambda: [
        r.ok.payload.to_bytes() for r in session.get(key, payload=json.dumps(doc).encode(),
                                                     timeout=timeout_s) if r.ok])
    return json.loads(replies[0])


async def _round_trips(session: Any, n: int) -> tuple[list[float], list[float]]:
    from raptor.link.client import ask
    from raptor.link.keys import RobotKeys

    key = RobotKeys("bench").cmd("status")
    bare, link = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        await asyncio.to_thread(lambda: list(session.get("bench/echo", payload=b"x",
                                                         timeout=2)))
        t1 = time.perf_counter()
        await ask(session, key, b"", 2)
        t2 = time.perf_counter()
        bare.append(t1 - t0)
        link.append(t2 - t1)
    return bare, link


async def _estops(session: Any, n: int) -> list[float]:
    from raptor.link import codec
    from raptor.link.client import ask
    from raptor.link.keys import RobotKeys

    keys = RobotKeys("bench")
    out = []
    for _ in range(n):
        await ask(session, keys.cmd("start"), codec.encode_request("start", {}), 2)
        await asyncio.sleep(0.02)
        t0 = time.monotonic()
        result = await ask(session, keys.cmd("estop"), b"", 2)
        out.append(result["zero_at_s"] - t0)
    return out


async def _throughput(session: Any, n: int) -> tuple[float, float, int]:
    received: list[float] = []
    sub = session.declare_subscriber("raptor/bench/pose",
                                     lambda s: received.append(time.perf_counter()))
    try:
        await asyncio.sleep(0.5)
        reply = await _get_json(session, "bench/run", {"op": "flood", "n": n}, 30)
        await asyncio.sleep(0.5)
    finally:
        sub.undeclare()
    span = received[-1] - received[0] if len(received) > 1 else float("nan")
    return len(received) / span, n / reply["publish_s"], n - len(received)


async def _cpu(session: Any, seconds: float, rounds: int) -> tuple[float, float]:
    """(CPU % with publishing, CPU % without), medians over alternating windows."""
    got = []
    sub = session.declare_subscriber("raptor/bench/*", lambda s: got.append(1))
    try:
        await asyncio.sleep(0.5)
        with_pub, without = [], []
        for _ in range(rounds):
            for publish, out in ((True, with_pub), (False, without)):
                r = await _get_json(session, "bench/run",
                                    {"op": "cpu", "seconds": seconds, "publish": publish},
                                    seconds + 10)
                out.append(100.0 * r["cpu_s"] / seconds)
    finally:
        sub.undeclare()
    return statistics.median(with_pub), statistics.median(without)


def slow_subscriber(locator: str) -> None:
    """A laptop that never keeps up: 200 ms per pose sample (its own process)."""
    import signal

    from raptor.link.config import Mode, ZenohSettings, open_session

    session = open_session(ZenohSettings(mode=Mode.CLIENT, connect=(locator,)))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    sub = session.declare_subscriber("raptor/slow/pose",
                                     lambda s: stop.is_set() or time.sleep(0.2))
    print("ready", flush=True)
    stop.wait()
    sub.undeclare()
    session.close()


async def _publish_cost(n: int, slow_subscriber: bool) -> tuple[float, float, float]:
    """publish_pose call durations (µs p50, p99, max) at 100 Hz, with a subscriber process that
    never keeps up (200 ms per sample), or with none."""
    from raptor.link.config import Mode, ZenohSettings, listening_locators
    from raptor.link.keys import RobotKeys
    from raptor.link.robot import ZenohRobotLink

    link = ZenohRobotLink(RobotKeys("slow"), ZenohSettings(
        mode=Mode.PEER, listen=("tcp/127.0.0.1:0",), adminspace=True))

    class _Idle:
        async def handle_command(self, verb: str, args: dict[str, Any]) -> dict[str, Any]:
            return {"state": "idle"}

    task = asyncio.create_task(link.run(_Idle()))
    viewer = None
    try:
        await link.ready.wait()
        locator = (await asyncio.to_thread(listening_locators, link.session))[0]
        if slow_subscriber:
            viewer = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "tools.bench.link", "slow-sub", locator,
                stdout=asyncio.subprocess.PIPE)
            assert viewer.stdout is not None
            await asyncio.wait_for(viewer.stdout.readline(), 20)
            await asyncio.sleep(0.5)
        durations = []
        for i in range(n):
            t0 = time.perf_counter()
            link.publish_pose({**POSE, "t_s": float(i)})
            durations.append((time.perf_counter() - t0) * 1e6)
            await asyncio.sleep(0.01)
    finally:
        if viewer is not None:
            viewer.terminate()
            await viewer.wait()
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
    return _pct(durations, 50), _pct(durations, 99), max(durations)


async def _presence_loss(how: str) -> float:
    """Seconds from killing (SIGKILL) or freezing (SIGSTOP) a robot process to the DELETE of
    its liveliness token at a watcher."""
    import signal

    import zenoh

    from raptor.link.client import hand_over
    from raptor.link.config import Mode, ZenohSettings, open_session_async

    robot = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "tools.bench.link", "robot", stdout=asyncio.subprocess.PIPE)
    session = None
    try:
        assert robot.stdout is not None
        locator = json.loads(await asyncio.wait_for(robot.stdout.readline(), 20))["locator"]
        session = await open_session_async(ZenohSettings(mode=Mode.CLIENT, connect=(locator,)))
        loop = asyncio.get_running_loop()
        present, gone = asyncio.Event(), asyncio.Event()

        def on_alive(sample: zenoh.Sample) -> None:
            hand_over(loop, (gone if sample.kind == zenoh.SampleKind.DELETE else present).set)
        sub = session.liveliness().declare_subscriber("raptor/bench/alive", on_alive,
                                                      history=True)
        await asyncio.wait_for(present.wait(), 10)
        t0 = time.perf_counter()
        robot.send_signal(signal.SIGKILL if how == "kill" else signal.SIGSTOP)
        await asyncio.wait_for(gone.wait(), 30)
        elapsed = time.perf_counter() - t0
        sub.undeclare()
        return elapsed
    finally:
        if robot.returncode is None:        # before closing: a frozen peer stalls the close
            robot.send_signal(signal.SIGCONT)
            robot.kill()
        await robot.wait()
        if session is not None:
            session.close()


def _moving(world: Any) -> bool:
    from drivers.roboclaw.motor_model import MotorMode

    return any((m.commanded_qpps if m.mode is MotorMode.SPEED else m.duty) != 0
               for sim in (world.front, world.back) for m in sim.motors)


@dataclass
class _RealRuntime:
    world: Any
    session: Any
    capture: Any = None  # the runtime's capture (read once it has exited), when recording


@contextlib.asynccontextmanager
async def _real_runtime(robot: str, capture: bool = False) -> AsyncIterator[_RealRuntime]:
    """The simulated world served in this process and ``raptor run`` as its own process, with
    a client session connected to it. With ``capture`` the runtime records, and its capture is
    read into ``.capture`` once it has exited (before the temporary directory goes)."""
    import tempfile
    from pathlib import Path

    from raptor.capture.reader import read_capture
    from raptor.link.config import Mode, ZenohSettings, open_session_async
    from raptor.link.errors import LinkError
    from raptor.sim.config import dumps_toml, runtime_config
    from raptor.sim.procs import free_port
    from raptor.sim.world import SimWorld, WorldConfig

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        cfg = WorldConfig()
        world = SimWorld(cfg, d / "dev")
        await world.open()
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        captures = d / "captures" if capture else None
        doc = runtime_config(cfg, world.device_paths, d / "state", robot_name=robot,
                             listen=(endpoint,), capture_dir=captures)
        (d / "raptor.toml").write_text(dumps_toml(doc))
        world_task = asyncio.ensure_future(world.run())
        run = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "raptor", "run", "--config", str(d / "raptor.toml"),
            stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
        session = None
        try:
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 60
            while session is None:
                try:
                    session = await open_session_async(ZenohSettings(mode=Mode.CLIENT,
                                                                     connect=(endpoint,)))
                except LinkError:
                    if loop.time() > deadline:
                        raise
                    await asyncio.sleep(0.3)
            rt = _RealRuntime(world, session)
            yield rt
        finally:
            if session is not None:
                session.close()
            if run.returncode is None:
                run.terminate()
                await run.wait()
            world_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await world_task
        if captures is not None:
            rt.capture = read_capture(captures)


async def _runtime_estops(n: int) -> list[float]:
    """E-stop → zero commanded speed at the simulated controllers, through the real runtime.

    The simulated world's motors are watched every 0.5 ms. Each round starts a one-row plan,
    waits until the wheels are commanded to move, sends ``cmd/estop``, and times until every
    motor's commanded speed (or duty) is zero; then ``stop``.
    """
    from raptor.link import codec
    from raptor.link.client import ask
    from raptor.link.errors import LinkError, RemoteError
    from raptor.link.keys import RobotKeys

    keys = RobotKeys("bench-rt")
    plan = {"schema": "raptor.plan/1", "bed": {"length_m": 4.0, "width_m": 2.0},
            "start": {"x_m": 0.25, "y_m": 0.25, "yaw_rad": 0.0},
            "motions": [{"kind": "straight", "from_m": [0.25, 0.25], "to_m": [3.5, 0.25],
                         "row": 0}]}
    async with _real_runtime(keys.robot) as rt:
        world, session = rt.world, rt.session
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 60
        out = []
        start = codec.encode_request("start", {"plan": plan, "resume": False})
        for _ in range(n):
            while True:
                try:
                    await ask(session, keys.cmd("start"), start, 3)
                    break
                except (RemoteError, LinkError):
                    if loop.time() > deadline:
                        raise
                    await asyncio.sleep(0.2)
            until = loop.time() + 10
            while not _moving(world) and loop.time() < until:
                await asyncio.sleep(0.005)
            await asyncio.sleep(0.1)
            if not _moving(world):
                raise RuntimeError("the runtime never commanded the wheels to move")
            t0 = time.monotonic()
            reply = asyncio.ensure_future(ask(session, keys.cmd("estop"), b"", 3))
            while _moving(world):
                await asyncio.sleep(0.0005)
            out.append(time.monotonic() - t0)
            await reply
            await ask(session, keys.cmd("stop"), b"", 3)
            deadline = loop.time() + 30
        return out


#: how long after a burst (and before it, for the quiet baseline) ticks are counted
BURST_WINDOW_S = 0.5


def _window_stats(ticks: list[tuple[float, float]], windows: list[float]) -> dict[str, Any]:
    lates = [late for t, late in ticks if any(w <= t < w + BURST_WINDOW_S for w in windows)]
    return {"ticks": len(lates),
            "late_over_5ms": sum(late > 0.005 for late in lates),
            "late_over_10ms": sum(late > 0.010 for late in lates),
            "late_over_20ms": sum(late > 0.020 for late in lates),
            "max_late_ms": round(max(lates, default=0.0) * 1e3, 2)}


async def bursts(rounds: int, burst: int) -> dict[str, Any]:
    """What ``burst`` queries at once cost the real runtime's loop (see the module doc)."""
    from raptor.link import codec
    from raptor.link.client import ask
    from raptor.link.errors import LinkError, RemoteError
    from raptor.link.keys import RobotKeys

    keys = RobotKeys("bench-burst")
    replies: dict[str, int] = {}
    starts: list[float] = []
    async with _real_runtime(keys.robot, capture=True) as rt:
        session = rt.session
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 60
        while True:
            try:
                status = await ask(session, keys.cmd("status"), b"", 3)
                if status.get("pose") is not None:
                    break
            except LinkError:
                pass
            if loop.time() > deadline:
                raise RuntimeError("the runtime never had a pose")
            await asyncio.sleep(0.3)
        await asyncio.sleep(2.0)
        payload = codec.encode_request("status", {})
        for _ in range(rounds):
            starts.append(time.monotonic())
            results = await asyncio.gather(
                *(ask(session, keys.cmd("status"), payload, 5) for _ in range(burst)),
                return_exceptions=True)
            for r in results:
                kind = ("ok" if isinstance(r, dict) else
                        r.code if isinstance(r, RemoteError) else type(r).__name__)
                replies[kind] = replies.get(kind, 0) + 1
            await asyncio.sleep(1.0)
    ticks = [(j.obj["start_s"], j.obj["late_s"]) for j in rt.capture.json
             if j.topic == "/tick" and isinstance(j.obj, dict)]
    return {"rounds": rounds, "burst": burst, "replies": replies,
            "after_burst": _window_stats(ticks, starts),
            "quiet_before": _window_stats(ticks, [b - BURST_WINDOW_S - 0.1 for b in starts])}


async def _measure(quick: bool) -> list[Result]:
    from raptor.link.config import Mode, ZenohSettings, open_session_async

    sim = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "drivers.roboclaw.sim", stdout=asyncio.subprocess.PIPE)
    robot = None
    try:
        assert sim.stdout is not None
        sim_path = (await asyncio.wait_for(sim.stdout.readline(), 10)).decode().strip()
        robot = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "tools.bench.link", "robot", sim_path,
            stdout=asyncio.subprocess.PIPE)
        assert robot.stdout is not None
        locator = json.loads(await asyncio.wait_for(robot.stdout.readline(), 20))["locator"]
        session = await open_session_async(ZenohSettings(mode=Mode.CLIENT, connect=(locator,)))
        try:
            n = 300 if quick else 2000
            await _round_trips(session, 50)
            bare, wrapped = await _round_trips(session, n)
            estop = await _estops(session, 50 if quick else 300)
            rx_rate, tx_rate, lost = await _throughput(session, 20000 if quick else 100000)
            cpu_with, cpu_without = await _cpu(session, 3.0 if quick else 10.0,
                                               1 if quick else 3)
        finally:
            session.close()
        runtime_estop = await _runtime_estops(10 if quick else 40)
        burst = await bursts(3 if quick else 8, 100)
        killed = [await _presence_loss("kill") for _ in range(2 if quick else 5)]
        frozen = await _presence_loss("freeze")
        n_pub = 300 if quick else 1000
        idle50, idle99, _ = await _publish_cost(n_pub, slow_subscriber=False)
        p50, p99, worst = await _publish_cost(n_pub, slow_subscriber=True)
    finally:
        for proc in (robot, sim):
            if proc is not None and proc.returncode is None:
                proc.terminate()
                await proc.wait()
    ms = 1e3
    return [
        Result(BENCH, "cmd/status round trip p50", statistics.median(wrapped) * ms, "ms",
               "bare zenoh get->queryable p50", statistics.median(bare) * ms),
        Result(BENCH, "cmd/status round trip p99", _pct(wrapped, 99) * ms, "ms",
               "bare zenoh get->queryable p99", _pct(bare, 99) * ms),
        Result(BENCH, "estop -> zero speed acked, link only, p50", statistics.median(estop) * ms,
               "ms"),
        Result(BENCH, "estop -> zero speed acked, link only, p99", _pct(estop, 99) * ms, "ms",
               target="p99 <= 50 ms", ok=_pct(estop, 99) * ms <= 50),
        Result(BENCH, "estop -> zero speed, real runtime, p50", statistics.median(runtime_estop)
               * ms, "ms"),
        Result(BENCH, "estop -> zero speed, real runtime, p99", _pct(runtime_estop, 99) * ms,
               "ms", f"max {max(runtime_estop) * ms:.1f} ms", target="p99 <= 50 ms",
               ok=_pct(runtime_estop, 99) * ms <= 50),
        Result(BENCH, "robot killed -> alive token DELETE seen", statistics.median(killed) * ms,
               "ms"),
        Result(BENCH, "robot frozen (SIGSTOP) -> DELETE seen", frozen, "s",
               "robot lease", 2.0),
        Result(BENCH, "pose telemetry received", rx_rate, "msg/s", "pose rate (10 Hz)", 10.0),
        Result(BENCH, "pose publish_pose calls", tx_rate, "calls/s",
               f"lost {lost} (congestion DROP)"),
        Result(BENCH, "robot CPU with link publishing", cpu_with, "% of a core",
               "same 50 Hz loop, no publishing", cpu_without),
        Result(BENCH, "CPU the link adds", cpu_with - cpu_without, "% of a core",
               target="< 2 %", ok=cpu_with - cpu_without < 2.0),
        Result(BENCH, "publish_pose p50, slow subscriber", p50, "us",
               "no subscriber p50", idle50),
        Result(BENCH, f"publish_pose p99, slow subscriber (max {worst:.0f} us)", p99, "us",
               "no subscriber p99", idle99, target="p99 < 1000 us (never blocks)",
               ok=p99 < 1000),
        *_burst_results(burst),
    ]


def _burst_results(b: dict[str, Any]) -> list[Result]:
    after, quiet = b["after_burst"], b["quiet_before"]
    what = f"{b['rounds']} bursts of {b['burst']} cmd/status"
    return [
        Result(BENCH, f"ticks > 1 period late, 0.5 s after {what}", after["late_over_20ms"],
               "ticks", f"same, 0.5 s before (of {quiet['ticks']})", quiet["late_over_20ms"]),
        Result(BENCH, f"ticks > 5 ms late, 0.5 s after {what}", after["late_over_5ms"],
               "ticks", f"same, 0.5 s before (of {quiet['ticks']})", quiet["late_over_5ms"]),
        Result(BENCH, "worst tick lateness after a burst", after["max_late_ms"], "ms",
               "worst before", quiet["max_late_ms"]),
    ]


def run(quick: bool) -> list[Result]:
    return asyncio.run(_measure(quick))


def _burst_main(argv: list[str]) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m tools.bench.link burst",
                                description="what bursts of queries cost the real runtime's loop")
    p.add_argument("--rounds", type=int, default=10)
    p.add_argument("--burst", type=int, default=100, help="queries sent at once per round")
    args = p.parse_args(argv)
    if args.rounds < 1 or args.burst < 1:
        p.error("--rounds and --burst must be at least 1")
    print(json.dumps(asyncio.run(bursts(args.rounds, args.burst))))
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["robot"]:
        asyncio.run(robot_side(sys.argv[2] if len(sys.argv) > 2 else None))
    elif sys.argv[1:2] == ["slow-sub"]:
        slow_subscriber(sys.argv[2])
    elif sys.argv[1:2] == ["burst"]:
        sys.exit(_burst_main(sys.argv[2:]))
    else:
        for r in run(quick="--quick" in sys.argv):
            print(r)
