"""Asking over Zenoh from asyncio: one query, its replies handed to the event loop.

Zenoh calls reply callbacks in its own threads; they only convert the payload to bytes and hand
it over with ``loop.call_soon_threadsafe``. Intermediate ``progress`` replies (the planner's) go to
``on_progress``; the final ``result`` is returned. A query nobody answers — robot absent, or an
access-control list that drops the query — ends as :class:`NoReply`. :func:`ask_blocking` is
the same query for a worker thread (the robot's replan, :mod:`raptor.runtime.blocked_replan`).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NoReturn

from raptor.link import codec
from raptor.link.errors import CodecError, LinkUnreachable

if TYPE_CHECKING:
    import zenoh


def hand_over(loop: asyncio.AbstractEventLoop, fn: Callable[..., object], *args: Any) -> None:
    """From a Zenoh thread, run ``fn(*args)`` on ``loop``; a closed loop means nobody listens."""
    try:
        loop.call_soon_threadsafe(fn, *args)
    except RuntimeError:
        pass


class NoReply(LinkUnreachable):
    """The query ended (timeout, or nobody matched or was allowed to answer) without a result.
    ``served`` is False when it ended well before its timeout: nothing serves the key (or an
    access-control list dropped the query)."""

    def __init__(self, message: str, served: bool = True) -> None:
        super().__init__(message)
        self.served = served


async def ask(session: zenoh.Session, key: str, payload: bytes, timeout_s: float,
              on_progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Send one query and return the final result; raise RemoteError, CodecError or NoReply."""
    import zenoh

    loop = asyncio.get_running_loop()
    replies: asyncio.Queue[bytes | None] = asyncio.Queue()  # None: the query has ended

    def on_reply(reply: zenoh.Reply) -> None:
        sample = reply.ok if reply.ok is not None else reply.err
        if sample is not None:
            hand_over(loop, replies.put_nowait, sample.payload.to_bytes())

    def on_done() -> None:
        hand_over(loop, replies.put_nowait, None)

    t0_s = loop.time()
    session.get(key, zenoh.handlers.Callback(on_reply, on_done), payload=payload,
                timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)
    while (data := await replies.get()) is not None:
        reply = codec.decode_reply(data, key)
        if reply.result is not None:
            return reply.result
        if on_progress is not None and reply.progress is not None:
            on_progress(reply.progress)
    _no_reply(key, loop.time() - t0_s, timeout_s)


def ask_blocking(session: zenoh.Session, key: str, payload: bytes,
                 timeout_s: float) -> dict[str, Any]:
    """:func:`ask` from a worker thread, without an event loop: blocks until the result, an
    error reply, or the query's end (``timeout_s`` of the wall clock, Zenoh's own timeout:
    the answer takes the other side's real computing time, whatever clock the caller's loop
    runs). Progress replies are skipped."""
    import zenoh

    t0_s = time.monotonic()
    replies = session.get(key, payload=payload, timeout=timeout_s,
                          consolidation=zenoh.ConsolidationMode.NONE)
    for r in replies:
        if r.ok is not None:
            reply = codec.decode_reply(r.ok.payload.to_bytes(), key)
        elif r.err is not None:
            try:
                reply = codec.decode_reply(r.err.payload.to_bytes(), key)
            except CodecError:    # Zenoh's own error at the query's end ("Timeout")
                continue
        else:
            continue
        if reply.result is not None:
            return reply.result
    _no_reply(key, time.monotonic() - t0_s, timeout_s)


def _no_reply(key: str, waited_s: float, timeout_s: float) -> NoReturn:
    if waited_s < 0.9 * timeout_s:  # Zenoh ends a query at once when nothing serves its key
        raise NoReply(f"{key}: nothing answered (the query ended after {waited_s * 1e3:.0f} ms "
                      "without a reply)", served=False)
    raise NoReply(f"{key}: no reply within {timeout_s:g} s")
