"""``python -m tools.bench.link_burst``: what a burst of queries costs the real runtime's loop.

The simulated world runs in this process; ``raptor run`` (real clock, capture on, link
listening on loopback) is its own process, as on the robot. Once it has a pose, each round
sends ``--burst`` ``cmd/status`` queries at once from a client session, waits for every reply
and then 1 s. Afterwards the capture's ``/tick`` records (each tick's ``late_s``, on the same
monotonic clock as this process) are cut into the 0.5 s after each burst and the same length
of quiet before it. Prints one JSON object: per window kind, ticks, ticks later than 5 / 10 /
20 ms (20 ms = a whole period: a missed tick), and the worst lateness; plus the replies by kind
(``ok`` or ``busy``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

WINDOW_S = 0.5


def _window_stats(ticks: list[tuple[float, float]], windows: list[float]) -> dict[str, Any]:
    lates = [late for t, late in ticks if any(w <= t < w + WINDOW_S for w in windows)]
    return {"ticks": len(lates),
            "late_over_5ms": sum(late > 0.005 for late in lates),
            "late_over_10ms": sum(late > 0.010 for late in lates),
            "late_over_20ms": sum(late > 0.020 for late in lates),
            "max_late_ms": round(max(lates, default=0.0) * 1e3, 2)}


async def _measure(rounds: int, burst: int) -> dict[str, Any]:
    from raptor.capture.reader import read_capture
    from raptor.link import codec
    from raptor.link.client import ask
    from raptor.link.config import Mode, ZenohSettings, open_session_async
    from raptor.link.errors import LinkError, RemoteError
    from raptor.link.keys import RobotKeys
    from raptor.sim.config import dumps_toml, runtime_config
    from raptor.sim.procs import free_port
    from raptor.sim.world import SimWorld, WorldConfig

    keys = RobotKeys("bench-burst")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        cfg = WorldConfig()
        world = SimWorld(cfg, d / "dev")
        await world.open()
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        doc = runtime_config(cfg, world.device_paths, d / "state", robot_name=keys.robot,
                             listen=(endpoint,), capture_dir=d / "captures")
        (d / "raptor.toml").write_text(dumps_toml(doc))
        world_task = asyncio.ensure_future(world.run())
        run = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "raptor", "run", "--config", str(d / "raptor.toml"),
            stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
        session = None
        replies: dict[str, int] = {}
        bursts: list[float] = []
        try:
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 60
            while True:
                try:
                    if session is None:
                        session = await open_session_async(
                            ZenohSettings(mode=Mode.CLIENT, connect=(endpoint,)))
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
                bursts.append(time.monotonic())
                results = await asyncio.gather(
                    *(ask(session, keys.cmd("status"), payload, 5) for _ in range(burst)),
                    return_exceptions=True)
                for r in results:
                    kind = ("ok" if isinstance(r, dict) else
                            r.code if isinstance(r, RemoteError) else type(r).__name__)
                    replies[kind] = replies.get(kind, 0) + 1
                await asyncio.sleep(1.0)
        finally:
            if session is not None:
                session.close()
            if run.returncode is None:
                run.terminate()
                await run.wait()
            world_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await world_task
        cap = read_capture(d / "captures")
    ticks = [(j.obj["start_s"], j.obj["late_s"]) for j in cap.json
             if j.topic == "/tick" and isinstance(j.obj, dict)]
    return {"rounds": rounds, "burst": burst, "replies": replies,
            "after_burst": _window_stats(ticks, bursts),
            "quiet_before": _window_stats(ticks, [b - 0.6 for b in bursts])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench.link_burst")
    p.add_argument("--rounds", type=int, default=10)
    p.add_argument("--burst", type=int, default=100, help="queries sent at once per round")
    args = p.parse_args(argv)
    print(json.dumps(asyncio.run(_measure(args.rounds, args.burst))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
