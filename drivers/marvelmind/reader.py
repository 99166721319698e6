"""The asyncio owner of a hedgehog's port: reads, parses, hands frames on, survives unplugging.

It never writes to the port: over USB any request pauses the hedgehog's streaming for 5 s.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from drivers.marvelmind.codec import Frame
from drivers.marvelmind.parser import MarvelmindParser
from drivers.transport import PortLost, Transport

FrameCallback = Callable[[Frame, float], None]


class MissingRxStamp(RuntimeError):
    """A transport returned bytes without their receive stamp (``last_rx_t_s``): a bug in the
    transport, never a condition of the line, so it is not retried."""


class MarvelmindReader:
    """Owns one transport until cancelled and calls ``on_frame(frame, rx_time_s)`` per frame.

    ``rx_time_s`` is the transport's stamp of the read that completed the frame (its
    ``last_rx_t_s``; every frame completed by one read shares it), which is the time a capture
    records, so a replay stamps every frame exactly as the recorded run did. It is read once,
    here: receivers use the stamp they are handed. A transport whose ``read()`` returns bytes
    without a stamp breaks the transport contract and raises :class:`MissingRxStamp`.

    Bytes a device sent before the port was opened are not delivered (pyserial flushes the
    input on open), so no stale backlog arrives with one wrong receive time. When the port is
    lost (unplugged, I/O error) the partial frame is dropped (counted as skipped bytes), and the
    port is reopened every ``reconnect_delay_s`` until it comes back. ``on_frame`` runs in the
    reader's task: keep it short, hand work over rather than block.
    """

    def __init__(self, transport: Transport, *, name: str = "hedgehog",
                 reconnect_delay_s: float = 0.5) -> None:
        if reconnect_delay_s <= 0:
            raise ValueError(f"reconnect_delay_s must be > 0, got {reconnect_delay_s!r}")
        self.transport = transport
        self.name = name
        self.reconnect_delay_s = reconnect_delay_s
        self.parser = MarvelmindParser()
        self.reconnects = 0
        self.port_lost = 0
        self.open_failures = 0
        self.bytes_read = 0
        self.connected = False
        self.last_error = ""
        #: called with the reason whenever opening or reading the port fails
        self.on_error: Callable[[str], None] | None = None

    @property
    def stats(self) -> dict[str, Any]:
        """Parser counters plus the link's: reconnects, port_lost, open_failures, bytes_read."""
        return self.parser.stats.as_dict() | {
            "reconnects": self.reconnects,
            "port_lost": self.port_lost,
            "open_failures": self.open_failures,
            "bytes_read": self.bytes_read,
            "rx_overflow_bytes": self.transport.rx_overflow_bytes,
            "connected": self.connected,
        }

    async def run(self, on_frame: FrameCallback) -> None:
        ever_open = False
        try:
            while True:
                try:
                    if not self.transport.is_open:
                        await self.transport.open()
                        if ever_open:
                            self.reconnects += 1
                        ever_open = True
                    self.connected = True
                    while True:
                        data = await self.transport.read()
                        rx_t_s = self.transport.last_rx_t_s
                        if rx_t_s is None:
                            raise MissingRxStamp(
                                f"{self.transport.name}: {type(self.transport).__name__}"
                                ".read() returned bytes without setting last_rx_t_s")
                        self.bytes_read += len(data)
                        for frame in self.parser.feed(data):
                            on_frame(frame, rx_t_s)
                except PortLost as exc:
                    self.last_error = str(exc)
                    if self.on_error is not None:
                        self.on_error(self.last_error)
                    if self.connected:
                        self.port_lost += 1
                    else:
                        self.open_failures += 1
                    self.connected = False
                    self.parser.reset()
                    await self.transport.close()
                    await asyncio.sleep(self.reconnect_delay_s)
        finally:
            self.connected = False
            await self.transport.close()
