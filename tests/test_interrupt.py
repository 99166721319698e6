"""`raptor ctl watch`, `raptor console` and `raptor replay` stop on the first Ctrl-C or SIGTERM:
exit 130 / 143 within 2 s, one line naming the signal, no traceback, no process left — run as a
user runs them (subprocesses, Ctrl-C sent to the whole process group as a terminal does)."""

from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.footprint.proctree import alive, descendants
from tests.link.procs import router_process

ROOT = Path(__file__).resolve().parents[1]
CAPTURE = ROOT / "tests" / "captures" / "mission-2x2.mcap"


def _start(argv: list[str], tmp_path: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1",
           "TMPDIR": str(tmp_path)}
    return subprocess.Popen([sys.executable, "-m", "raptor", *argv], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for(proc: subprocess.Popen, stream: str, text: str, timeout_s: float = 30.0) -> None:
    """Read ``stream`` of ``proc`` until a line holds ``text``."""
    pipe = proc.stdout if stream == "stdout" else proc.stderr
    assert pipe is not None
    sel = selectors.DefaultSelector()
    sel.register(pipe, selectors.EVENT_READ)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if sel.select(0.5):
            line = pipe.readline()
            if not line:
                break
            if text in line:
                return
    raise AssertionError(f"{text!r} never came from {proc.args!r} (exit {proc.poll()})")


def _wait_for_file(pattern: str, where: Path, timeout_s: float = 30.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if list(where.glob(pattern)):
            return
        time.sleep(0.05)
    raise AssertionError(f"no {pattern} in {where} within {timeout_s} s")


def _stop(proc: subprocess.Popen, sig: signal.Signals) -> tuple[str, float, list[int]]:
    """Send ``sig`` (SIGINT to the group, like Ctrl-C; SIGTERM to the process, like kill) and
    return (stderr, seconds to exit, the processes that were below it)."""
    below = descendants(proc.pid)
    t0 = time.monotonic()
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return err, time.monotonic() - t0, below


def _watch(locator: str, tmp_path: Path) -> subprocess.Popen:
    proc = _start(["ctl", "--connect", locator, "--robot", "nobody", "--timeout", "0.5",
                   "watch"], tmp_path)
    _wait_for(proc, "stderr", "not seen within")  # the session is open, watch is waiting
    return proc


def _console(locator: str, tmp_path: Path) -> subprocess.Popen:
    proc = _start(["console", "--connect", locator, "--port", "0"], tmp_path)
    _wait_for(proc, "stdout", "console http://")
    return proc


def _replay(locator: str, tmp_path: Path) -> subprocess.Popen:
    # --paced: the replay lasts the capture's 29 s, so the signal surely comes mid-run
    proc = _start(["replay", "--paced", str(CAPTURE)], tmp_path)
    _wait_for_file("raptor-replay-*/recorded.toml", tmp_path)
    time.sleep(1.5)  # the runtime is driving the replayed devices
    return proc


STARTERS: dict[str, tuple[Callable[[str, Path], subprocess.Popen], str]] = {
    "ctl watch": (_watch, "raptor ctl: interrupted"),
    "console": (_console, "raptor console: interrupted"),
    "replay": (_replay, "raptor replay: interrupted"),
}


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("command", list(STARTERS))
def test_first_signal_ends_the_command(tmp_path, command, sig, code):
    start, said = STARTERS[command]
    with router_process() as (_, locator):
        proc = start(locator, tmp_path)
        err, took, below = _stop(proc, sig)
    assert proc.returncode == code, err
    assert took < 2.0
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(f"{said} ({sig.name})"), err
    if command == "replay":
        assert "no verdict" in err
        assert not list(tmp_path.glob("raptor-replay-*"))  # its scratch folder went with it
    time.sleep(0.3)
    assert alive(below) == []


def test_a_command_run_off_the_main_thread_runs_without_signal_handlers():
    import threading

    from raptor.interrupt import run_interruptible

    async def answer() -> int:
        return 42

    got: list[object] = []
    t = threading.Thread(target=lambda: got.append(run_interruptible(answer())))
    t.start()
    t.join(10)
    assert got == [42]
