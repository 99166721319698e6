"""The descendants of a process, for tests that check nothing is left behind (psutil when
installed, else /proc)."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path


def _children_proc(pid: int) -> list[int]:
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            continue
    return kids


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (children, grandchildren, …)."""
    try:
        import psutil
    except ImportError:
        out, todo = [], [pid]
        while todo:
            kids = _children_proc(todo.pop())
            out += kids
            todo += kids
        return out
    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def alive(pids: list[int]) -> list[int]:
    """Those of ``pids`` that still run (zombies count as gone)."""
    out = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state != "Z":
            out.append(pid)
    return out


def wait_for_descendants(pid: int, n: int, timeout_s: float) -> list[int]:
    """Poll until ``pid`` has at least ``n`` descendants (or the timeout); return them."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        kids = descendants(pid)
        if len(kids) >= n or time.monotonic() > deadline:
            return kids
        time.sleep(0.1)



def signal_and_wait(proc: subprocess.Popen, sig: int, to_group: bool) -> tuple[str, str, float]:
    """Send ``sig`` as a terminal's Ctrl-C does (to the process group) or as ``kill PID`` does
    (to the process), then wait ≤ 10 s for it to end: its stdout, stderr and how long it took."""
    t0 = time.monotonic()
    if to_group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    out, err = proc.communicate(timeout=10)
    return out, err, time.monotonic() - t0
