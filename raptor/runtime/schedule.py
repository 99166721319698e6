"""When the control loop ticks: the live 50 Hz schedule, or a recorded one for replay.

Both are async iterators of :class:`Tick`; the shell runs the core's tick for each. A tick's
nominal time is on the grid ``t0 + k·period``; a loop that wakes more than a period late skips
the ticks it missed (``missed``) rather than running them in a burst. A tick already due runs
at once, letting no device task in between (``waited`` false; one that was to take the previous
set-point takes this one): captures record ``waited``, and replay does the same, running such a
tick right after the previous one without yielding.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass

#: a tick of a recorded schedule: its nominal time, or (nominal time, how late it ran[,
#: whether the loop waited for it])
TickTime = float | tuple[float, float] | tuple[float, float, bool]


@dataclass(frozen=True)
class Tick:
    """``t_s``: nominal time; ``late_s``: behind the tick that was scheduled; ``dt_s``: since
    the previous nominal tick (rate limiters); ``wake_s``: when the loop woke for it."""

    t_s: float
    late_s: float
    dt_s: float
    wake_s: float
    missed: int
    waited: bool


async def live_ticks(period_s: float, stopping: Callable[[], bool]) -> AsyncIterator[Tick]:
    """The live schedule, from now, until ``stopping()`` (checked after each wait: no tick
    after a shutdown request — the device tasks stop the motors)."""
    loop = asyncio.get_running_loop()
    t_next = loop.time()
    while True:
        now = loop.time()
        waited = now < t_next
        if waited:
            await asyncio.sleep(t_next - now)
            now = loop.time()
        if stopping():
            return
        late = now - t_next
        missed = math.floor(late / period_s) if late > period_s else 0
        t_nom = t_next + missed * period_s
        yield Tick(t_nom, late, period_s * (missed + 1), now, missed, waited)
        t_next = t_nom + period_s


async def recorded_ticks(times: Sequence[TickTime], period_s: float,
                         stopping: Callable[[], bool]) -> AsyncIterator[Tick]:
    """A recorded schedule: each tick run as late as the recorded one ran (overruns replay
    too). No tick after the last: the caller requests the shutdown at the recorded moment,
    which a stalled recording reached later than the next tick was due."""
    loop = asyncio.get_running_loop()
    last: float | None = None
    for item in times:
        t_nom, late, waited = (item, 0.0, True) if not isinstance(item, tuple) else (
            (*item, True) if len(item) == 2 else item)
        if waited:
            await asyncio.sleep(max(0.0, t_nom + late - loop.time()))
        if stopping():
            return
        wake = t_nom + late
        gap = period_s if last is None else t_nom - last
        missed = max(0, round(gap / period_s) - 1)
        # computed as the live loop computes them: dt = t_nom - last is off by float rounding
        # (1e-12 s), which the rate limiters turn into commands that differ in the last bit;
        # late is measured from the tick that was scheduled
        yield Tick(t_nom, wake - (t_nom if last is None else last + period_s),
                   period_s * (missed + 1), wake, missed, waited)
        last = t_nom
