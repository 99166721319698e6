"""An in-memory serial line: two connected transports in one process, as pymodbus's NullModem.

:class:`NullModem` joins a host end (:attr:`NullModem.host`, what a driver opens in place of a
:class:`~drivers.transport.SerialTransport`) and a device end (:attr:`NullModem.device`, what a
simulated twin serves on in place of a :class:`~drivers.transport.PtyDevice`). Both keep the
contract of :mod:`drivers.transport`: reads wait for at least one byte and are cancellation-safe,
``last_rx_t_s`` is the loop time at which a read returned, received bytes are bounded by
``rx_limit`` (the oldest dropped and counted), a lost device raises
:class:`~drivers.transport.PortLost`, and ``open()`` reconnects.

What it adds over a pty, and why:

* **No file descriptor, no system call.** Bytes move between two buffers and an
  :class:`asyncio.Event`, so both ends run on any event loop — a virtual one included, where time
  only moves when every task waits: a simulated world and the real drivers then advance in
  lockstep, however loaded the host is.
* **The line's life as on USB.** The device end's ``open()`` plugs the device in, ``unplug()``
  takes it away (the host end's reads and writes raise ``PortLost``, its ``open()`` fails until
  ``replug()``). Bytes the device sends while no host has the port open are dropped (counted in
  ``dropped_bytes``), as a tty does; bytes the host writes to an unplugged device raise.
* **Transfer latency.** ``latency_s`` delays every write by a fixed time, as a USB frame does
  (≈ 1 ms at full speed): events then never share a timestamp, which keeps a capture's order
  of requests and replies as unambiguous as a real one's.
* **A fault hook on each direction.** ``faults_to_host`` / ``faults_to_device``, a
  :class:`LineFault` (or any callable with its signature), sees every write and returns what the
  line delivers and how late: drop bytes (deliver fewer), corrupt them, or delay them. Delivery
  keeps the order of writes, as a wire does; :class:`RandomLineFaults` is a seeded one.
"""

from __future__ import annotations

import asyncio
import random
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.transport import DEFAULT_RX_LIMIT, PortLost, Replugging, Transport, append_bounded

#: what a fault hook returns for one write: the bytes the line delivers, and how many seconds
#: of loop time later (0: at once)
Delivery = tuple[bytes, float]
LineFault = Callable[[bytes], Delivery]


@dataclass
class RandomLineFaults:
    """A seeded :data:`LineFault`: each byte is dropped with ``drop_rate`` or corrupted (XOR a
    random non-zero value) with ``corrupt_rate``; a write is delayed by ``delay_s`` with
    ``delay_rate``. Counts what it did."""

    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    delay_s: float = 0.0
    delay_rate: float = 1.0
    seed: int = 0
    dropped: int = 0
    corrupted: int = 0
    delayed: int = 0
    _rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    def __call__(self, data: bytes) -> Delivery:
        rng = self._rng
        out = bytearray()
        for b in data:
            if self.drop_rate and rng.random() < self.drop_rate:
                self.dropped += 1
                continue
            if self.corrupt_rate and rng.random() < self.corrupt_rate:
                b ^= rng.randrange(1, 256)
                self.corrupted += 1
            out.append(b)
        delay = 0.0
        if self.delay_s and rng.random() < self.delay_rate:
            delay = self.delay_s
            self.delayed += 1
        return bytes(out), delay


class _End(Transport):
    """One end of the line: its receive buffer and its reads (the contract's half)."""

    def __init__(self, modem: NullModem, name: str, rx_limit: int) -> None:
        self.modem = modem
        self.name = name
        self._rx = bytearray()
        self._rx_limit = rx_limit
        self._readable = asyncio.Event()
        self._open = False
        self._lost: str | None = None
        self.rx_overflow_bytes = 0
        self.dropped_bytes = 0

    @property
    def is_open(self) -> bool:
        return self._open and self._lost is None

    def _deliver(self, data: bytes) -> None:
        """Bytes arriving from the other end (called on the loop)."""
        if not self.is_open:
            self.dropped_bytes += len(data)
            return
        self.rx_overflow_bytes += append_bounded(self._rx, data, self._rx_limit)
        self._readable.set()

    def _attach(self) -> None:
        self._open, self._lost = True, None
        self._rx.clear()
        self._readable = asyncio.Event()

    def _mark_lost(self, reason: str) -> None:
        if self._open:
            self._lost = reason
        self._readable.set()

    def _check(self) -> None:
        if not self._open or self._lost is not None:
            raise PortLost(f"{self.name}: {self._lost or 'not open'}")

    async def read(self, max_bytes: int = 4096) -> bytes:
        while not self._rx:
            self._check()
            self._readable.clear()
            await self._readable.wait()
        data = bytes(self._rx[:max_bytes])
        del self._rx[:max_bytes]
        self.last_rx_t_s = asyncio.get_running_loop().time()
        return data

    def discard_input(self) -> int:
        n = len(self._rx)
        self._rx.clear()
        return n


class NullModemHost(_End):
    """The host end: opens like a serial port, fails to open while the device is unplugged."""

    async def open(self) -> None:
        if not self.modem.device.plugged:
            raise PortLost(f"{self.name}: cannot open {self.modem.name}: no such device")
        self._attach()

    async def close(self) -> None:
        self._open = False
        self._lost = None
        self._readable.set()

    async def write(self, data: bytes) -> None:
        self._check()
        if not self.modem.device.plugged:
            self._mark_lost("device unplugged")
            self._check()
        self.modem.send(bytes(data), to_device=True)


class NullModemDevice(_End, Replugging):
    """The device end, for a simulated twin: ``open()`` plugs the device in, ``unplug()`` and
    ``replug()`` act as a USB device vanishing and coming back (``on_replug`` is then called).
    ``path`` is the modem's name (there is no file to open)."""

    def __init__(self, modem: NullModem, name: str, rx_limit: int) -> None:
        super().__init__(modem, name, rx_limit)

    @property
    def plugged(self) -> bool:
        return self.is_open

    @property
    def path(self) -> str:
        return self.modem.name

    async def open(self) -> None:
        self._attach()

    async def close(self) -> None:
        self._open = False
        self._lost = None
        self._readable.set()
        self.modem.host._mark_lost("device unplugged")

    async def write(self, data: bytes) -> None:
        self._check()
        self.modem.send(bytes(data), to_device=False)


class NullModem:
    """A host end and a device end joined by an in-memory line; see the module docstring."""

    def __init__(self, name: str, *, rx_limit: int = DEFAULT_RX_LIMIT, latency_s: float = 0.0,
                 faults_to_host: LineFault | None = None,
                 faults_to_device: LineFault | None = None) -> None:
        if not latency_s >= 0.0:
            raise ValueError(f"latency_s must be >= 0, got {latency_s!r}")
        self.name = name
        self.latency_s = latency_s
        self.host = NullModemHost(self, name, rx_limit)
        self.device = NullModemDevice(self, name, rx_limit)
        self.faults_to_host = faults_to_host
        self.faults_to_device = faults_to_device
        #: loop time before which a delayed write is still on the wire, per direction: later
        #: writes are not delivered before it (a wire keeps the order of bytes)
        self._busy_until = {True: float("-inf"), False: float("-inf")}

    def send(self, data: bytes, *, to_device: bool) -> None:
        """Put a write on the line (called by the ends' ``write``)."""
        fault = self.faults_to_device if to_device else self.faults_to_host
        target: _End = self.device if to_device else self.host
        delay = self.latency_s
        if fault is not None:
            data, extra_s = fault(data)
            delay += extra_s
        loop = asyncio.get_running_loop()
        now = loop.time()
        due = max(now + delay, self._busy_until[to_device])
        if due <= now:
            if data:
                target._deliver(data)
            return
        self._busy_until[to_device] = due
        if data:
            loop.call_at(due, target._deliver, data)
