"""Start link processes (robots, router, planner) for tests and read their first line."""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def _first_line(proc: subprocess.Popen, timeout_s: float) -> str:
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    if not sel.select(timeout_s):
        raise AssertionError(f"no output from {proc.args!r} within {timeout_s} s")
    line = proc.stdout.readline()
    if not line:
        raise AssertionError(f"{proc.args!r} exited: {proc.wait()} {proc.stderr.read()}")
    return line


@contextlib.contextmanager
def started(argv: list[str], timeout_s: float = 15.0) -> Iterator[tuple[subprocess.Popen, str]]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([PY, *argv], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        yield proc, _first_line(proc, timeout_s)
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        proc.stdout.close()
        proc.stderr.close()


@contextlib.contextmanager
def robot_process(robot: str, settings: dict, **spec) -> Iterator[tuple[subprocess.Popen, str]]:
    """A robot link (MiniRuntime behind it) in its own process; yields (process, locator)."""
    doc = {"robot": robot, "settings": settings, **spec}
    with started(["-m", "tests.link.robot_proc", json.dumps(doc)]) as (proc, line):
        locators = json.loads(line)["locators"]
        yield proc, locators[0] if locators else ""


@contextlib.contextmanager
def router_process(*extra: str) -> Iterator[tuple[subprocess.Popen, str]]:
    """``raptor router`` on an ephemeral port (``extra`` may give --config instead)."""
    listen = [] if "--config" in extra else ["--listen", "tcp/127.0.0.1:0"]
    with started(["-m", "raptor", "router", *listen, *extra]) as (p, line):
        assert line.startswith("raptor router: listening on "), line
        yield p, line.split()[-1]
