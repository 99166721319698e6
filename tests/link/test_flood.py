"""A command flood against the real robot link: what it may cost the event loop, and what it
may not take away (the e-stop)."""

from __future__ import annotations

import asyncio
import json
import os
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import raptor
from raptor.link import codec, robot
from raptor.link.client import NoReply, ask
from raptor.link.config import open_session
from raptor.link.errors import RemoteError
from raptor.link.keys import RobotKeys
from tests.link.conftest import client_settings, running_robot

ROOT = Path(__file__).resolve().parents[2]
KEYS = RobotKeys("r1")


async def _flood(locator: str, rate: float, duration_s: float) -> dict:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "tools.faults.flood", "--connect", locator, "--robot",
        KEYS.robot, "--rate", str(rate), "--duration", str(duration_s), cwd=str(ROOT),
        stdout=asyncio.subprocess.PIPE, env={**os.environ, "PYTHONPATH": str(ROOT)})
    out, _ = await proc.communicate()
    assert proc.returncode == 0
    return json.loads(out)


async def test_a_flood_runs_no_python_outside_the_event_loop():
    """Zenoh may call Python from threads of its own; each such call takes the GIL that the
    control loop needs on every wake-up, so under a flood the loop would wait behind them (on a
    busy host, behind a thread the OS has preempted). All the per-query work must happen on the
    loop's own thread, where it is bounded and placed between ticks."""
    loop_thread = threading.get_ident()
    package = str(Path(raptor.__file__).parent)
    counting = [False]
    calls: Counter[str] = Counter()

    def profile(frame, event, arg):
        code = frame.f_code
        if (counting[0] and event == "call" and threading.get_ident() != loop_thread
                and code.co_filename.startswith(package)):
            calls[f"{Path(code.co_filename).name}:{code.co_name}"] += 1

    threading.setprofile(profile)   # every thread started from here on: Zenoh's callback ones
    try:
        async with running_robot() as r:
            counting[0] = True
            summary = await _flood(r.locator, rate=1000.0, duration_s=1.0)
            counting[0] = False
    finally:
        threading.setprofile(None)
    replies = summary["replies"]
    assert replies.get("ok", 0) > 0 and replies.get("bad-request", 0) > 0, summary
    assert replies.get("busy", 0) >= 50, summary
    # beyond both budgets the excess ends unanswered (Zenoh drops the oldest of its queue)
    assert summary["no_reply"] > 0, summary
    assert not calls, f"Python ran outside the event loop during the flood: {dict(calls)}"


async def test_an_estop_gets_through_a_full_command_queue(monkeypatch):
    """The e-stop has its own queue: a flood that overflows the command queue (its oldest
    queries end unanswered) does not push an e-stop out."""
    monkeypatch.setattr(robot, "QUERY_QUEUE", 8)
    async with running_robot() as r:
        session = open_session(client_settings(r.locator))
        try:
            payload = codec.encode_request("status", {})
            await ask(session, KEYS.cmd("status"), payload, 3.0)   # connected, routes known
            statuses = [asyncio.ensure_future(ask(session, KEYS.cmd("status"), payload, 3.0))
                        for _ in range(40)]
            estop = asyncio.ensure_future(ask(session, KEYS.cmd("estop"), b"", 3.0))
            await asyncio.sleep(0)   # every query sent (each task's first step)
            time.sleep(0.5)   # ... and arrived, while the loop takes nothing from the queues
            results = await asyncio.gather(*statuses, return_exceptions=True)
            assert (await estop)["state"] == "estop"
        finally:
            session.close()
    answered = [x for x in results if isinstance(x, dict)]
    dropped = [x for x in results if isinstance(x, NoReply)]
    assert len(answered) <= 8 and len(dropped) >= 32, results
    assert not [x for x in results if isinstance(x, RemoteError)]
    assert r.runtime.state == "estop"


THREADS_SCRIPT = """
import asyncio, json, os, threading
from raptor.link.keys import RobotKeys
from raptor.link.robot import ZenohRobotLink
from tests.link.conftest import robot_settings
from tests.link.mini_runtime import MiniRuntime

async def main():
    link = ZenohRobotLink(RobotKeys("r1"), robot_settings())
    task = asyncio.create_task(link.run(MiniRuntime(link)))
    await asyncio.wait_for(link.ready.wait(), 10)
    python = {t.native_id for t in threading.enumerate()}
    nice = {int(t): os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir("/proc/self/task")}
    print(json.dumps({"loop": nice[threading.get_native_id()],
                      "zenoh": [n for t, n in nice.items() if t not in python]}))
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)

asyncio.run(main())
"""


async def test_zenoh_threads_run_below_the_loop():
    """Zenoh's own threads (receive, route, send: a flood's work) run at the lowest priority;
    the loop's thread keeps its own. In a fresh process, as ``raptor run`` is: Zenoh starts its
    threads once per process, with the first session."""
    if not Path("/proc/self/task").exists():
        return  # per-thread nice values are Linux's
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-c", THREADS_SCRIPT, cwd=str(ROOT), stdout=asyncio.subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    out, _ = await proc.communicate()
    assert proc.returncode == 0
    doc = json.loads(out)
    assert doc["loop"] == os.getpriority(os.PRIO_PROCESS, 0)
    assert len(doc["zenoh"]) >= 3 and set(doc["zenoh"]) == {robot.ZENOH_NICE}, doc
