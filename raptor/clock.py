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
  descriptors still work but are polled (without blocking) only every 64th loop iteration, so a
  descriptor's event may wait that many timer jumps: a virtual loop is meant for in-memory
  transports. (Another thread's ``call_soon_threadsafe`` and a signal's handler need no poll:
  the callback is queued at once.) Work handed to a thread (``asyncio.to_thread``,
  ``run_in_executor``) takes no virtual time: while any is in flight the clock stands still and
  the loop waits for it, so the result never depends on how fast the thread was.
* ``paced`` (factor K): virtual time that is also held back to at most K × the wall clock, so a
  person (the console, ``raptor ctl``) can watch it live. Like ``virtual``, time stands still
  while any task computes, so nothing in the process can be late on it however loaded the host
  is: a simulated world and the real runtime on one paced loop advance in lockstep. Like
  ``scaled``, it waits for the wall clock when it is ahead of K ×; when the host cannot keep up
  it simply runs slower (it never catches up in a burst) and :class:`Pace` says by how much.
  Other threads (Zenoh's callbacks) reach the loop with ``call_soon_threadsafe`` as on any loop;
  what they hand over takes effect at the paced time it arrives. A timeout of T loop seconds
  lasts at least T/K wall seconds, as on the scaled clock, and longer when the host is slow.

``run(main, clock)`` runs a coroutine on the chosen loop.
"""

from __future__ import annotations

import asyncio
import enum
import selectors
import time
from collections import deque
from collections.abc import Coroutine
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")

#: asyncio's bound on one wait of its loop (``asyncio.base_events.MAXIMUM_SELECT_TIMEOUT``)
MAXIMUM_SELECT_TIMEOUT_S = 24 * 3600


class ClockKind(enum.Enum):
    REAL = "real"
    SCALED = "scaled"
    VIRTUAL = "virtual"
    PACED = "paced"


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
    """Never blocks on a timeout: it advances the virtual clock by it instead.

    The clock counts whole nanoseconds, as the real and scaled clocks read: a capture stores
    loop time in ns, so only a whole-ns time comes back from it as the very float a run
    stamped — and summing float timeouts would drift off the grid within a few steps."""

    #: the descriptors (a signal, another thread's hand-over) are polled only every this many
    #: loop iterations, whether callbacks are ready or the clock is about to jump; always when
    #: a thread's result is awaited (then time stands still until it comes)
    POLL_EVERY = 64

    def __init__(self) -> None:
        super().__init__()
        #: the clock in seconds, ``now_ns / 1e9`` (kept, not computed: the loop, its timers
        #: and every driver read it, hundreds of thousands of times in a replay)
        self.now_s = 0.0
        self._now_ns = 0
        self.threads_busy = 0
        self._unpolled = 0

    @property
    def now_ns(self) -> int:
        return self._now_ns

    @now_ns.setter
    def now_ns(self, value_ns: int) -> None:
        self._now_ns = value_ns
        self.now_s = value_ns / 1e9

    def advance(self, dt_s: float) -> None:
        """Forward by ``dt_s`` to the nearest ns, and by at least 1 ns when ``dt_s`` > 0: a
        timer due less than 0.5 ns ahead (one that re-arms itself because it fired early,
        within the loop's clock resolution) must still come due, or the loop would spin."""
        if dt_s > 0:
            ns = self._now_ns + max(1, round(dt_s * 1e9))
            self._now_ns, self.now_s = ns, ns / 1e9

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout is not None and not self.threads_busy and self._unpolled < self.POLL_EVERY:
            self._unpolled += 1
            self.advance(timeout)
            return []
        self._unpolled = 0
        ready = super().select(0)
        if ready or timeout == 0:
            return ready
        if timeout is None or self.threads_busy:
            return super().select(None)  # a thread's result wakes the loop (its self-pipe)
        self.advance(timeout)
        return []


@dataclass
class Pace:
    """How a paced loop kept up: ``behind_s`` is the wall time by which it fell short of
    K × over ``waits`` waits for the next timer (``late_waits`` of them found the wall clock
    already past the timer's paced time)."""

    waits: int = 0
    late_waits: int = 0
    behind_s: float = 0.0


class _PacedSelector(_VirtualSelector):
    """A virtual selector that does not let virtual time run ahead of K × the wall clock."""

    def __init__(self, speed: float) -> None:
        super().__init__()
        self.speed = speed
        self.pace = Pace()
        self._wall_at_now: float | None = None  # the wall time the current virtual time is due

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = selectors.DefaultSelector.select(self, 0)
        if ready or timeout == 0:
            return ready
        if timeout is None or self.threads_busy:
            return selectors.DefaultSelector.select(self, None)
        wall = time.monotonic()
        if self._wall_at_now is None:
            self._wall_at_now = wall
        due = self._wall_at_now + timeout / self.speed
        self.pace.waits += 1
        if due <= wall:  # the host is slower than K x: run on, later than planned
            self.pace.late_waits += 1
            self.pace.behind_s += wall - due
            self.advance(timeout)
            self._wall_at_now = wall
            return []
        ready = selectors.DefaultSelector.select(self, due - wall)
        if ready:  # woken early (a thread's hand-over): as far as the wall clock allows
            step = min(timeout, max(0.0, (time.monotonic() - self._wall_at_now) * self.speed))
            self.advance(step)
            self._wall_at_now += step / self.speed
            return ready
        self.advance(timeout)
        self._wall_at_now = due
        return []


class VirtualEventLoop(asyncio.SelectorEventLoop):
    """An event loop on virtual time, starting at ``start_s``; see the module docstring."""

    # asyncio.BaseEventLoop's own state that jump_if_idle reads (absent from its type stubs)
    _ready: deque[asyncio.Handle]
    _scheduled: list[asyncio.TimerHandle]
    _stopping: bool
    _clock_resolution: float

    def __init__(self, start_s: float = 0.0, *, selector: _VirtualSelector | None = None) -> None:
        self._virtual = selector or _VirtualSelector()
        self._virtual.now_ns = round(start_s * 1e9)
        super().__init__(self._virtual)

    def time(self) -> float:
        return self._virtual.now_s

    def jump_if_idle(self, delay_s: float) -> bool:
        """What ``await asyncio.sleep(delay_s)`` would do, done at once if nothing else would
        run meanwhile — no callback ready, no timer (not even a cancelled one) due by the
        wake-up, no thread at work, no stop or cancellation pending: the clock moves to the very
        ns the sleep would wake at, and True is returned. Otherwise nothing happens (False)
        and the caller sleeps. A sleep costs a timer and two loop iterations; a replayed write
        waits for its recorded moment thousands of times a minute."""
        task = asyncio.current_task(self)  # (the task running on this loop: no system call)
        if (self._ready or self._stopping or self._virtual.threads_busy or task is None
                or task.cancelling() or not delay_s > 0):
            return False
        when = self.time() + delay_s  # as call_later computes the sleep's timer
        sel, resolution = self._virtual, self._clock_resolution
        now_ns = sel.now_ns
        while True:  # the loop's iterations until that timer is due (asyncio's _run_once)
            timeout = min(max(0.0, when - now_ns / 1e9), MAXIMUM_SELECT_TIMEOUT_S)
            if timeout > 0:
                now_ns += max(1, round(timeout * 1e9))
            if when < now_ns / 1e9 + resolution:
                break
        if self._scheduled and self._scheduled[0].when() < now_ns / 1e9 + resolution:
            return False
        sel.now_ns = now_ns
        return True

    def run_in_executor(self, executor, func, *args):  # type: ignore[override]
        fut = super().run_in_executor(executor, func, *args)
        self._virtual.threads_busy += 1
        fut.add_done_callback(self._thread_done)
        return fut

    def _thread_done(self, _fut: asyncio.Future) -> None:
        self._virtual.threads_busy -= 1

    def stall(self, dt_s: float) -> None:
        """Move the clock ``dt_s`` forward at once, running nothing meanwhile: what a host that
        froze the whole process for that long looks like to the loop (a test seam: on the real
        and scaled clocks a blocking ``time.sleep`` does it)."""
        self._virtual.advance(dt_s)


class PacedEventLoop(VirtualEventLoop):
    """Virtual time paced to at most ``speed`` × the wall clock; see the module docstring."""

    def jump_if_idle(self, delay_s: float) -> bool:
        return False  # its clock waits for the wall clock: only its selector may move it

    def __init__(self, speed: float, start_s: float = 0.0) -> None:
        self._paced = _PacedSelector(speed)
        super().__init__(start_s, selector=self._paced)
        self.speed = speed

    @property
    def pace(self) -> Pace:
        return self._paced.pace


def new_event_loop(spec: ClockSpec) -> asyncio.AbstractEventLoop:
    if spec.kind is ClockKind.PACED:
        return PacedEventLoop(spec.speed)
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
