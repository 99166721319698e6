"""The first Ctrl-C or SIGTERM ends a command: exit 130 (SIGINT) or 143 (SIGTERM), one line.

A command's asyncio main runs under :func:`run_interruptible`: SIGINT and SIGTERM cancel the main
task once (its ``finally`` blocks close Zenoh sessions and web servers; a second signal while
that runs is ignored), then :class:`Interrupted` is raised, which ``raptor.cli.main`` prints as
``raptor CMD: interrupted (SIGINT)[; what was left]`` and turns into the exit code. Before and
after the loop SIGTERM raises :class:`Interrupted` just as Ctrl-C raises ``KeyboardInterrupt``
(Python's default for SIGTERM would kill the process without running any ``finally``).
"""

from __future__ import annotations

import asyncio
import signal
import threading
from collections.abc import Callable, Coroutine
from types import FrameType
from typing import Any, TypeVar

T = TypeVar("T")


class Interrupted(KeyboardInterrupt):
    """A command stopped by a signal; ``left`` says what it left (``""``: nothing)."""

    def __init__(self, signal_name: str, left: str = "") -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name
        self.left = left

    @property
    def exit_code(self) -> int:
        return 143 if self.signal_name == "SIGTERM" else 130


def raise_on_sigterm(signum: int, frame: FrameType | None) -> None:
    """A ``signal.signal`` handler: SIGTERM unwinds like Ctrl-C."""
    raise Interrupted("SIGTERM")


def run_interruptible(main: Coroutine[Any, Any, T], left: str = "",
                      loop_factory: Callable[[], asyncio.AbstractEventLoop] | None = None) -> T:
    """``asyncio.run(main)`` that ends on the first SIGINT/SIGTERM by cancelling ``main`` and
    raising :class:`Interrupted` (with ``left``) once it has unwound — also when ``main``
    swallows the cancellation and returns. Called off the main thread (a command run by a
    test or a program in a worker thread) it is a plain run: only the main thread gets
    signals."""
    if threading.current_thread() is not threading.main_thread():
        with asyncio.Runner(loop_factory=loop_factory) as runner:
            return runner.run(main)
    previous = signal.signal(signal.SIGTERM, raise_on_sigterm)
    try:
        with asyncio.Runner(loop_factory=loop_factory) as runner:
            return runner.run(_guarded(main, left))
    finally:
        signal.signal(signal.SIGTERM, previous)


async def _guarded(main: Coroutine[Any, Any, T], left: str) -> T:
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    assert task is not None
    got: list[str] = []

    def stop(name: str) -> None:
        if not got:
            got.append(name)
            task.cancel()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop, sig.name)
    try:
        result = await main
    except asyncio.CancelledError:
        if not got:
            raise
        raise Interrupted(got[0], left) from None
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        signal.signal(signal.SIGTERM, raise_on_sigterm)  # remove_signal_handler set SIG_DFL
    if got:
        raise Interrupted(got[0], left)
    return result
