"""Time for the whole process comes from the asyncio event loop.

Every part of Raptor — drivers, control loop, estimator, mission, recorder — reads time with
``asyncio.get_running_loop().time()`` and waits with ``asyncio.sleep`` / ``asyncio.timeout``. So
the clock is injected by choosing the event loop, and nothing has to thread a clock object
through its constructors:

* ``real``: the ordinary loop; ``loop.time()`` is ``time.monotonic()``.
* ``scaled`` (factor K): loop time is K × the monotonic clock, so it runs K times faster than
  the wall clock and — because the monotonic clock is system-wide — every process on the same K
  reads the same time: the simulator's ground truth and the runtime's capture line up without
  any offset. A two-minute mission runs in seconds with every timeout, serial timeout and
  control period scaled alike. Implemented by a selector whose waits are divided by K. Like the
  real clock, it reads in whole nanoseconds (K × ``monotonic_ns()``, rounded): a capture stores
  loop time in ns, and only a time that is a whole ns comes back from it as the very float the
  drivers stamped — so a run recorded at any K replays bit for bit.
* ``virtual``: loop time only moves when every task is waiting; it then jumps straight to the next
  timer. Replay runs on it, deterministically and as fast as the CPU allows. Real file
  descriptors still work (they are polled without blocking first), but a virtual loop is meant
  for in-memory transports. Work handed to a thread (``asyncio.to_thread``,
  ``run_in_executor``) takes no virtual time: while any is in flight the clock stands still and
  the loop waits for it, so the result never depends on how fast the thread was.

``run(main, clock)`` runs a coroutine on the chosen loop.
"""

from __future__ import annotations

import asyncio
import enum
import selectors
import time
from collections.abc import Coroutine
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")


class ClockKind(enum.Enum):
    REAL = "real"
    SCALED = "scaled"
    VIRTUAL = "virtual"


@dataclass(frozen=True)
class ClockSpec:
    """Which clock a process runs on. ``speed`` is the factor K of a scaled clock."""

    kind: ClockKind = ClockKind.REAL
    speed: float = 1.0

    def __post_init__(self) -> None:
        if not (self.speed > 0.0 and self.speed < 1e6):
            raise ValueError(f"clock speed must be in (0, 1e6), got {self.speed!r}")

    @classmethod
    def from_speed(cls, speed: float) -> ClockSpec:
        """Real time for K == 1, a scaled clock otherwise."""
        return cls(ClockKind.REAL if speed == 1.0 else ClockKind.SCALED, float(speed))


class _ScaledSelector(selectors.DefaultSelector):
    """Waits 1/K of the loop's requested timeout, because loop time runs K times faster."""

    def __init__(self, speed: float) -> None:
        super().__init__()
        self._speed = speed

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout is not None and timeout > 0:
            timeout = timeout / self._speed
        return super().select(timeout)


class ScaledEventLoop(asyncio.SelectorEventLoop):
    """An event loop whose ``time()`` is ``speed × time.monotonic()`` (shared by processes), in
    whole nanoseconds as ``time.monotonic()`` itself is (see the module docstring)."""

    def __init__(self, speed: float) -> None:
        super().__init__(_ScaledSelector(speed))
        self.speed = speed

    def time(self) -> float:
        return round(time.monotonic_ns() * self.speed) / 1e9


class _VirtualSelector(selectors.DefaultSelector):
    """Never blocks on a timeout: it advances the virtual clock by it instead."""

    def __init__(self) -> None:
        super().__init__()
        self.now = 0.0
        self.threads_busy = 0

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = super().select(0)
        if ready or timeout == 0:
            return ready
        if timeout is None or self.threads_busy:
            return super().select(None)  # a thread's result wakes the loop (its self-pipe)
        self.now += timeout
        return []


class VirtualEventLoop(asyncio.SelectorEventLoop):
    """An event loop on virtual time, starting at ``start_s``; see the module docstring."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._virtual = _VirtualSelector()
        self._virtual.now = start_s
        super().__init__(self._virtual)

    def time(self) -> float:
        return self._virtual.now

    def run_in_executor(self, executor, func, *args):  # type: ignore[override]
        fut = super().run_in_executor(executor, func, *args)
        self._virtual.threads_busy += 1
        fut.add_done_callback(self._thread_done)
        return fut

    def _thread_done(self, _fut: asyncio.Future) -> None:
        self._virtual.threads_busy -= 1


def new_event_loop(spec: ClockSpec) -> asyncio.AbstractEventLoop:
    if spec.kind is ClockKind.VIRTUAL:
        return VirtualEventLoop()
    if spec.kind is ClockKind.SCALED:
        return ScaledEventLoop(spec.speed)
    return asyncio.new_event_loop()


def run(main: Coroutine[Any, Any, T], spec: ClockSpec | None = None) -> T:
    """Run ``main`` to completion on an event loop with the given clock."""
    spec = spec or ClockSpec()
    with asyncio.Runner(loop_factory=lambda: new_event_loop(spec)) as runner:
        return runner.run(main)


def now_s() -> float:
    """The running loop's time: the one clock every part of the runtime reads."""
    return asyncio.get_running_loop().time()
