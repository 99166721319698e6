"""`raptor run` says why a device does not come up: in its log, in health, in `ctl status`.

A real `raptor run` process on a config whose devices cannot be opened: `/dev/null` (not a
serial port), a pty another process holds with an exclusive lock, `/dev/zero`; and a path that
does not exist (refused at load).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest
import serial

from raptor.runtime.devices import Outage
from tests.runtime.harness import ROOT, config_doc, toml_text


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _notify_socket(path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(0.2)
    return sock


def _config(tmp_path, front: str, back: str, hedgehog: str, port: int | None = None):
    doc = config_doc(tmp_path, tmp_path)
    for name, path in (("roboclaw_front", front), ("roboclaw_back", back),
                       ("hedgehog", hedgehog)):
        doc["devices"][name]["path"] = path
    doc["robot"]["name"] = "r-down"
    if port is not None:
        doc["link"].update(enabled=True, mode="peer", listen=[f"tcp/127.0.0.1:{port}"],
                           connect=[])
    path = tmp_path / "raptor.toml"
    path.write_text(toml_text(doc))
    return path


@pytest.mark.slow  # a real process, polled by `raptor ctl` processes until it says
def test_run_logs_publishes_and_shows_why_devices_do_not_come_up(tmp_path):
    master, slave = os.openpty()
    held = serial.Serial(os.ttyname(slave), 38400, timeout=0, exclusive=True)  # another holder
    port = _free_port()
    config = _config(tmp_path, "/dev/null", os.ttyname(slave), "/dev/zero", port)
    sock = _notify_socket(tmp_path / "notify")
    env = os.environ | {"PYTHONPATH": str(ROOT), "NOTIFY_SOCKET": str(tmp_path / "notify")}
    proc = subprocess.Popen([sys.executable, "-m", "raptor", "run", "--config", str(config)],
                            env=env, cwd=str(ROOT), stderr=subprocess.PIPE, text=True)
    try:
        notes: list[str] = []
        deadline = time.monotonic() + 90  # a loaded host imports slowly
        status = None
        while time.monotonic() < deadline:
            try:
                notes.append(sock.recv(4096).decode())
            except TimeoutError:
                pass
            ctl = subprocess.run([sys.executable, "-m", "raptor", "ctl", "--connect",
                                  f"tcp/127.0.0.1:{port}", "--robot", "r-down", "--timeout",
                                  "2", "status"], env=env, cwd=str(ROOT), capture_output=True,
                                 text=True, timeout=30)
            if ctl.returncode == 0 and "device  hedgehog DOWN" in ctl.stdout:
                status = ctl.stdout
                break
            time.sleep(0.3)
        assert status is not None, "ctl status never showed the devices down"
        assert "roboclaw_front DOWN: " in status and "/dev/null" in status
        assert "not a serial port" in status and "Inappropriate ioctl" in status
        assert "roboclaw_back DOWN: " in status and "exclusively lock" in status
        assert "hedgehog DOWN: " in status and "/dev/zero" in status
        time.sleep(1.0)  # retries every 0.25-0.5 s meanwhile: they must not flood the log
        while True:
            try:
                notes.append(sock.recv(4096).decode())
            except TimeoutError:
                break
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        held.close()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, err
    assert "robot r-down starting" in err
    assert "r-down: link up (peer, listening on tcp/127.0.0.1:" in err
    down = [line for line in err.splitlines() if "not up:" in line]
    assert len(down) == 3, err  # each device once, at once: not once per retry
    front = next(line for line in down if "roboclaw_front" in line)
    assert front.startswith("ERROR ") and "(/dev/null): not up: cannot open /dev/null" in front
    assert "Traceback" not in err
    assert not any("READY=1" in n for n in notes)  # no first pose: not serving a mission
    waiting = [n for n in notes if n.startswith("STATUS=waiting for")]
    assert waiting and "roboclaw_front (cannot open /dev/null" in waiting[-1], notes


def test_a_device_path_that_does_not_exist_is_refused_at_load(tmp_path):
    config = _config(tmp_path, "/dev/raptor-no-such-front", "/dev/zero", "/dev/full")
    out = subprocess.run([sys.executable, "-m", "raptor", "run", "--config", str(config)],
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert "devices.roboclaw_front.path" in lines[0]
    assert "/dev/raptor-no-such-front" in lines[0] and "No such file" in lines[0]


def test_outage_logs_at_once_then_slowly_then_the_recovery(caplog):
    caplog.set_level("INFO", "raptor.runtime.devices")
    o = Outage("front", "/dev/x", period_s=30.0)
    for t in (0.0, 0.25, 0.5, 10.0, 29.9):
        o.failed("front: cannot open /dev/x: busy", t)
    o.failed("front: cannot open /dev/x: busy", 30.1)
    o.failed("no answer", 31.0)  # a new reason is said at once
    o.recovered(40.0)
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs == ["front (/dev/x): not up: cannot open /dev/x: busy; retrying",
                    "front (/dev/x): still not up after 30 s: cannot open /dev/x: busy",
                    "front (/dev/x): not up: no answer; retrying",
                    "front (/dev/x): up after 40.0 s down"]
    assert not o.down
