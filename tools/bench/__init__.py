"""Benchmarks: ``python -m tools.bench`` (``make bench``) runs them all and prints one table.

Each module listed in :data:`tools.bench.__main__.BENCHES` exposes ``run(quick: bool) ->
list[Result]``. A result is measured next to its baseline *in the same run* (a per-design loop, a
bare pty round trip, the highest device data rate, …) so the printed ratio means something on any
machine.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Result:
    bench: str
    metric: str
    value: float
    unit: str
    baseline: str = ""
    baseline_value: float | None = None
    target: str = ""
    ok: bool | None = None

    @property
    def ratio(self) -> float | None:
        if not self.baseline_value:
            return None
        return self.value / self.baseline_value


def rate_per_s(fn: Callable[[], object], min_time_s: float = 0.5, min_calls: int = 3) -> float:
    """Calls of ``fn`` per second, repeating it for at least ``min_time_s``."""
    fn()
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        elapsed = time.perf_counter() - t0
        if n >= min_calls and elapsed >= min_time_s:
            return n / elapsed


def proc_cpu_s(pid: int) -> tuple[float, float]:
    """(utime, stime) of a process, all threads, in seconds, from ``/proc/<pid>/stat``."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[11]) / tick, int(fields[12]) / tick


def stop_process(proc: subprocess.Popen | None, grace_s: float) -> None:
    """SIGTERM (the runtime stops its motors and exits), SIGKILL after ``grace_s``."""
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
