"""A reply timeout that reuses one timer across back-to-back transactions.

``asyncio.timeout`` schedules and cancels a timer handle per wait; at thousands of transactions
per second that is a measurable share of the client's overhead (tools/bench/roboclaw.py). A
transaction takes ~0.1 ms and its timeout is ~20 ms, so one pending timer can serve many
transactions: when it fires early (the deadline has moved on) it re-arms itself for the current
deadline; only a wait that really overruns is cancelled — exactly like ``asyncio.timeout``, which
it mirrors (the cancellation is turned into ``TimeoutError``, an outside cancel is not).
"""

from __future__ import annotations

import asyncio
from types import TracebackType


class ReusableDeadline:
    """``async with deadline.after(seconds): ...`` raises ``TimeoutError`` on expiry.

    One instance serves one task at a time (the client holds its lock while waiting).
    """

    __slots__ = ("_cancelling", "_expired", "_handle", "_loop", "_task", "_when")

    def __init__(self) -> None:
        self._loop: asyncio.AbstractEventLoop | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._task: asyncio.Task[object] | None = None
        self._when = 0.0
        self._expired = False
        self._cancelling = 0

    def after(self, seconds: float) -> ReusableDeadline:
        loop = self._loop
        if loop is None or not loop.is_running():
            # first use, or its loop has stopped (a new one runs): bind to the running loop.
            # Otherwise the bound loop is the one running here (one task at a time uses an
            # instance), and asking asyncio for it — a getpid() system call each time in
            # Python 3.11 — would be a measurable share of a transaction.
            loop = asyncio.get_running_loop()
            if loop is not self._loop:
                if self._handle is not None:
                    self._handle.cancel()
                self._loop, self._handle = loop, None
        self._when = loop.time() + seconds
        return self

    async def __aenter__(self) -> ReusableDeadline:
        task = asyncio.current_task(self._loop)
        if task is None:
            raise RuntimeError("ReusableDeadline must be used inside a task")
        self._task = task
        self._expired = False
        self._cancelling = task.cancelling()
        handle = self._handle
        if handle is None or handle.when() > self._when:
            if handle is not None:
                handle.cancel()
            self._handle = self._loop.call_at(self._when, self._fire)  # type: ignore[union-attr]
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> bool:
        task, self._task = self._task, None
        if self._expired and task is not None:
            self._expired = False
            if task.uncancel() <= self._cancelling and exc_type is asyncio.CancelledError:
                raise TimeoutError from exc
        return False

    def _fire(self) -> None:
        self._handle = None
        if self._task is None:
            return
        loop = self._loop
        assert loop is not None
        if loop.time() < self._when:
            self._handle = loop.call_at(self._when, self._fire)
            return
        self._expired = True
        self._task.cancel()
