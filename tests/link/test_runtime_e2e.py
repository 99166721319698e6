"""End to end with the real runtime: ``raptor sim`` + ``raptor run`` processes, driven over
Zenoh by ``raptor ctl`` and raw queries (what any Zenoh client would send)."""

from __future__ import annotations

import asyncio
import json
import signal
import time

import pytest

from raptor.cli import main
from raptor.link.client import ask
from raptor.link.config import Mode, ZenohSettings, open_session
from raptor.link.errors import RemoteError
from raptor.link.keys import RobotKeys
from raptor.sim.procs import ProcessGroup, free_port
from tests.link.mini_runtime import small_plan

pytestmark = pytest.mark.slow
KEYS = RobotKeys("r1")


@pytest.fixture(scope="module")
def runtime(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ProcessGroup(out / "logs") as procs:
        sim = procs.start("sim", "sim", "--out", str(out / "sim"), "--robot-name", "r1",
                          "--listen", endpoint, stdout_pipe=True)
        lines = procs.wait_line(sim, "ready", 30.0)
        run = procs.start("run", "run", "--config", lines["config"])
        deadline = time.monotonic() + 40
        while main(["ctl", "--connect", endpoint, "--robot", "r1", "--timeout", "1",
                    "status"]) != 0:
            procs.check_alive()
            assert time.monotonic() < deadline, "the runtime never answered status"
            time.sleep(0.3)
        yield endpoint, procs, run


def ctl(endpoint: str, *argv: str) -> int:
    return main(["ctl", "--connect", endpoint, "--robot", "r1", *argv])


def test_commands_and_errors_against_the_runtime(runtime, capsys, tmp_path):
    endpoint = runtime[0]
    capsys.readouterr()
    assert ctl(endpoint, "--json", "status") == 0
    status = json.loads(capsys.readouterr().out)
    assert status["state"] == "idle" and "pose" in status
    big = tmp_path / "big.json"
    big.write_text(json.dumps(small_plan(length_m=6.0)))
    assert ctl(endpoint, "upload", str(big)) == 1
    assert "bad-request" in capsys.readouterr().err
    assert ctl(endpoint, "estop", "--reason", "test") == 0
    assert "ok -> estop (test)" in capsys.readouterr().out
    assert ctl(endpoint, "resume") == 1
    assert "invalid-state" in capsys.readouterr().err
    assert ctl(endpoint, "stop") == 0

    async def raw() -> None:
        session = await asyncio.to_thread(open_session, ZenohSettings(
            mode=Mode.CLIENT, connect=(endpoint,)))
        try:
            for payload in (b"{", b'{"schema": "raptor.link/1", "speed": 3}'):
                with pytest.raises(RemoteError) as info:
                    await ask(session, KEYS.cmd("pause"), payload, 3)
                assert info.value.code == "bad-request"
            assert (await ask(session, KEYS.cmd("status"), b"", 3))["state"] == "idle"
        finally:
            session.close()
    asyncio.run(raw())


def test_watch_sees_the_runtime_publish(runtime, capsys):
    capsys.readouterr()
    assert ctl(runtime[0], "--json", "watch", "--count", "40", "--duration", "15") == 0
    kinds = [json.loads(x).get("kind") for x in capsys.readouterr().out.splitlines()]
    assert "pose" in kinds and "state" in kinds


def test_liveliness_vanishes_when_the_runtime_is_killed(runtime):
    endpoint, _, run = runtime
    session = open_session(ZenohSettings(mode=Mode.CLIENT, connect=(endpoint,)))
    try:
        # the robot listens itself, so killing it closes the endpoint: a watcher connected to
        # it loses the session, which is exactly what the token's DELETE reports
        import threading

        import zenoh
        gone = threading.Event()
        seen = threading.Event()

        def on_alive(sample):
            (gone if sample.kind == zenoh.SampleKind.DELETE else seen).set()
        sub = session.liveliness().declare_subscriber(KEYS.alive, on_alive, history=True)
        assert seen.wait(5)
        run.proc.send_signal(signal.SIGKILL)
        assert gone.wait(5)
        sub.undeclare()
    finally:
        session.close()
