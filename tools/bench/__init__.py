"""Benchmarks: ``python -m tools.bench`` (``make bench``) runs them all and prints one table.

Each module listed in :data:`tools.bench.__main__.BENCHES` exposes ``run(quick: bool) ->
list[Result]``. A result is measured next to its baseline *in the same run* (a per-design loop, a
bare pty round trip, the highest device data rate, …) so the printed ratio means something on any
machine.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass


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
