"""`raptor run` as a process: sd_notify datagrams, SIGTERM, capture, config errors."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from raptor.capture.reader import read_capture
from raptor.clock import ClockSpec
from raptor.clock import run as run_on_clock
from raptor.runtime.notify import Notifier
from raptor.sim.world import SimWorld
from tests.mission.util import two_row_plan
from tests.runtime.harness import (
    ROOT,
    SPEED,
    VIRTUAL,
    Scenario,
    config_doc,
    toml_text,
    wait_until,
    world_config,
)


def _notify_socket(path: Path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.setblocking(False)
    return sock


def _drain(sock: socket.socket, into: list[str]) -> list[str]:
    while True:
        try:
            into.append(sock.recv(4096).decode())
        except BlockingIOError:
            return into


@pytest.mark.slow  # a real process over ptys on the scaled clock, a whole start-up
def test_raptor_run_notifies_stops_on_sigterm_and_records(tmp_path):
    device_dir = tmp_path / "dev"
    doc = config_doc(tmp_path, device_dir)
    doc["capture"].update(enabled=True, directory=str(tmp_path / "captures"))
    config = tmp_path / "raptor.toml"
    config.write_text(toml_text(doc))
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(two_row_plan().to_json()))
    sock = _notify_socket(tmp_path / "notify")
    messages: list[str] = []
    world = SimWorld(world_config(), device_dir)

    async def main() -> tuple[int, list[int], bytes]:
        await world.open()
        world_task = asyncio.create_task(world.run())
        env = os.environ | {"NOTIFY_SOCKET": str(tmp_path / "notify"),
                            "WATCHDOG_USEC": "1000000", "PYTHONPATH": str(ROOT)}
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "raptor", "run", "--config", str(config), "--plan", str(plan),
            "--start", "--speed", str(SPEED), env=env, cwd=str(ROOT),
            stderr=asyncio.subprocess.PIPE)
        try:
            await wait_until(lambda: world.plant.v_m_s > 0.1, 40.0, "the robot driving")
            await asyncio.sleep(1.0)
            _drain(sock, messages)
            proc.send_signal(signal.SIGTERM)
            _, err = await asyncio.wait_for(proc.communicate(), 20.0 * SPEED)
            await asyncio.sleep(0.3)
            commanded = [m.commanded_qpps for s in (world.front, world.back) for m in s.motors]
            return proc.returncode, commanded, err
        finally:
            if proc.returncode is None:
                proc.kill()
            world_task.cancel()
            await asyncio.gather(world_task, return_exceptions=True)

    code, commanded, err = run_on_clock(main(), ClockSpec.from_speed(SPEED))
    _drain(sock, messages)
    assert code == 0, err.decode()[-2000:]
    assert commanded == [0, 0, 0, 0]
    assert abs(world.plant.v_m_s) < 0.01
    # before READY=1 only what start-up waits for; never a watchdog ping before it; then
    # STATUS= and WATCHDOG=1, STOPPING=1
    kinds = [m.split("=")[0] for m in messages]
    ready = kinds.index("READY")
    assert all(m.startswith("STATUS=waiting for ") for m in messages[:ready])
    assert messages[ready].startswith("READY=1\nSTATUS=")
    assert "WATCHDOG" in kinds and "STATUS" in kinds[1:]
    assert any(m.startswith("STATUS=row") for m in messages)
    assert messages[-1].startswith("STOPPING=1")
    assert kinds.index("READY") < kinds.index("WATCHDOG")
    # the capture reads back with every port and the decoded channels
    files = sorted((tmp_path / "captures").glob("*.mcap"))
    assert files
    cap = read_capture(files[0])
    topics = {j.topic for j in cap.json}
    assert {"/tick", "/pose", "/mission/state"} <= topics
    assert {"roboclaw_front", "roboclaw_back", "hedgehog"} <= set(cap.ports)
    # before anything moved: the first packet to each controller sets its serial timeout
    # (command 14), then it is read back (15), then stop (37 with zeros)
    for port in ("roboclaw_front", "roboclaw_back"):
        tx = [r.data for r in cap.port_records(port) if r.kind.value == "tx"]
        tx = [p for i, p in enumerate(tx) if i == 0 or p != tx[i - 1]]  # retries
        assert [p[1] for p in tx[:3]] == [14, 15, 37]
        assert tx[0][2] == 5  # 0.5 s in units of 100 ms
    assert cap.devices["roboclaw_front"]["firmware"].startswith("USB Roboclaw")


def test_watchdog_stops_when_a_device_task_is_wedged(tmp_path):
    sock = _notify_socket(tmp_path / "notify")
    notifier = Notifier({"NOTIFY_SOCKET": str(tmp_path / "notify"), "WATCHDOG_USEC": "400000"})
    sc = Scenario(tmp_path, notifier=notifier, line="nullmodem")
    messages: list[str] = []

    async def script(sc: Scenario):
        await sc.ready()
        await asyncio.sleep(1.0)
        _drain(sock, messages)
        pings_before = sum(m == "WATCHDOG=1" for m in messages)

        async def wedged(*_args, **_kw):
            await asyncio.Event().wait()  # a driver call that never returns

        sc.runtime.roboclaws[0].client.read_encoders = wedged
        await asyncio.sleep(3.0)  # past the stall limit
        _drain(sock, messages)
        messages.clear()
        ticks = sc.runtime.timing.ticks
        await asyncio.sleep(1.0)
        _drain(sock, messages)
        return pings_before, messages, sc.runtime.timing.ticks - ticks

    code, (before, after, ticks) = run_on_clock(sc.run(script), VIRTUAL)
    assert code == 0
    assert before >= 3  # ~ every 0.2 s while all is well
    assert "WATCHDOG=1" not in after  # a wedged driver: no more pings ...
    assert ticks > 40  # ... although the control loop itself still runs


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["geometry"].pop("wheel_diameter_m"), "geometry.wheel_diameter_m"),
    (lambda d: d["control"].__setitem__("rate_hz", "50"), "control.rate_hz"),
    (lambda d: d["limits"].__setitem__("max_sped_m_s", 1.0), "limits.max_sped_m_s"),
    (lambda d: d["devices"]["hedgehog"].__setitem__("path", "/dev/raptor-no-such"),
     "devices.hedgehog.path"),
])
def test_raptor_run_config_errors_are_one_line_exit_2(tmp_path, mutate, key):
    doc = config_doc(tmp_path, tmp_path)
    for name, path in (("roboclaw_front", "/dev/null"), ("roboclaw_back", "/dev/zero"),
                       ("hedgehog", "/dev/full")):
        doc["devices"][name]["path"] = path
    mutate(doc)
    config = tmp_path / "bad.toml"
    config.write_text(toml_text(doc))
    out = subprocess.run([sys.executable, "-m", "raptor", "run", "--config", str(config)],
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{config}: {key}:" in lines[0], out.stderr


def test_raptor_run_usage_errors(tmp_path):
    out = subprocess.run([sys.executable, "-m", "raptor", "run", "--config", "x.toml",
                          "--speed", "0"], capture_output=True, text=True, timeout=60,
                         cwd=str(ROOT))
    assert out.returncode == 2 and "--speed" in out.stderr and "Traceback" not in out.stderr
