"""The transport seam: the only code that touches a serial port.

Drivers (RoboClaw client, Marvelmind reader) talk to a :class:`Transport` and cannot tell which
one they have: a real serial device (:class:`SerialTransport`, also used for pseudo-terminals),
the device side of a pty owned by a simulator (:class:`PtyDevice`), an in-memory line
(:mod:`drivers.nullmodem`, for simulations on a virtual clock), or a replay of a capture. A
:class:`Tap` sees every byte that crosses the seam, with the loop's time, which is how captures
are recorded (:class:`TappedTransport`).

Contract of every transport:

* ``read()`` waits until at least one byte is available and returns what is buffered (up to
  ``max_bytes``). It is cancellation-safe: a read cancelled by a timeout loses no byte.
  Timeouts are the caller's (``asyncio.timeout``), so the clock is the event loop's.
* ``write()`` sends every byte or raises.
* A device that disappears raises :class:`PortLost` from ``read``/``write``; ``open()`` may be
  called again to reconnect.
* Received bytes are buffered up to ``rx_limit``; beyond that the oldest are dropped and counted
  in ``rx_overflow_bytes`` (bounded memory whatever the device sends).
* ``last_rx_t_s`` is the loop time at which the last ``read()`` returned. Drivers stamp received
  data with it rather than with a later ``loop.time()``: through a :class:`TappedTransport` it is
  exactly the time the capture records, so a replay stamps identically.
"""

from __future__ import annotations

import abc
import asyncio
import enum
import errno
import os
import termios
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, runtime_checkable

DEFAULT_RX_LIMIT = 1 << 20



def append_bounded(buf: bytearray, data: bytes, limit: int) -> int:
    """Append ``data`` to a receive buffer of at most ``limit`` bytes, dropping the oldest;
    returns how many were dropped (a device that streams faster than it is read loses its
    stale bytes, never the newest)."""
    buf += data
    excess = len(buf) - limit
    if excess > 0:
        del buf[:excess]
        return excess
    return 0

class TransportError(Exception):
    """Base of transport errors."""


class PortLost(TransportError):
    """The device went away (unplugged, pty closed, I/O error) or the port is not open."""


class TapEvent(enum.Enum):
    OPEN = "open"
    CLOSE = "close"
    ERROR = "error"
    #: a read given up by its caller (a reply timeout): when the caller's task got the
    #: cancellation, which on a starved loop is later than its deadline
    CANCELLED = "cancelled"


class Tap(Protocol):
    """Receives everything that crosses a transport, stamped with the loop's time in seconds."""

    def on_rx(self, port: str, data: bytes, t_s: float) -> None: ...

    def on_tx(self, port: str, data: bytes, t_s: float) -> None: ...

    def on_event(self, port: str, event: TapEvent, detail: str, t_s: float) -> None: ...


class Transport(abc.ABC):
    """A byte stream to one device; see the module docstring for the contract."""

    name: str
    rx_overflow_bytes: int = 0
    last_rx_t_s: float | None = None

    @property
    @abc.abstractmethod
    def is_open(self) -> bool: ...

    @abc.abstractmethod
    async def open(self) -> None: ...

    @abc.abstractmethod
    async def close(self) -> None: ...

    @abc.abstractmethod
    async def write(self, data: bytes) -> None: ...

    async def write_due(self) -> None:
        """Return when the caller's next write is due, before it decides what to write: at
        once on a live line. A replay of a recorded line returns at the moment the recorded
        run wrote next, so that a decision taken just before writing (a stop once shutdown
        began) sees what the recorded run saw then, also where a starved recording wrote
        late."""
        return None

    @abc.abstractmethod
    async def read(self, max_bytes: int = 4096) -> bytes: ...

    @abc.abstractmethod
    def discard_input(self) -> int:
        """Drop every byte received and not yet read; return how many."""


@runtime_checkable
class PluggableDevice(Protocol):
    """The device side of a line that a simulator can unplug and plug back, as a USB device
    vanishes and re-enumerates: :class:`PtyDevice` and the null modem's device end. ``path``
    is what a client opens (the null modem's name: there is no file)."""

    on_replug: Callable[[], None] | None

    @property
    def path(self) -> str: ...

    async def unplug(self) -> None: ...

    async def replug(self) -> None: ...


class Replugging(abc.ABC):
    """Unplug and replug for a device end that can :meth:`open` and :meth:`close` itself (the
    :class:`PluggableDevice` protocol): ``replug`` opens it again and calls ``on_replug``.
    Listed after the transport base, so the transport's own ``open``/``close`` are used."""

    on_replug: Callable[[], None] | None = None

    @abc.abstractmethod
    async def open(self) -> None: ...

    @abc.abstractmethod
    async def close(self) -> None: ...

    async def unplug(self) -> None:
        await self.close()

    async def replug(self) -> None:
        await self.open()
        if self.on_replug is not None:
            self.on_replug()


class FdTransport(Transport):
    """A transport over a non-blocking file descriptor watched by the event loop."""

    def __init__(self, name: str, rx_limit: int = DEFAULT_RX_LIMIT) -> None:
        self.name = name
        self._fd: int | None = None
        self._rx = bytearray()
        self._rx_limit = rx_limit
        self._readable = asyncio.Event()
        self._lost: str | None = None
        self.rx_overflow_bytes = 0

    @property
    def is_open(self) -> bool:
        return self._fd is not None and self._lost is None

    def _attach(self, fd: int) -> None:
        os.set_blocking(fd, False)
        self._fd = fd
        self._lost = None
        self._rx.clear()
        self._readable = asyncio.Event()
        asyncio.get_running_loop().add_reader(fd, self._on_readable)

    def _detach(self) -> int | None:
        fd, self._fd = self._fd, None
        if fd is not None:
            asyncio.get_running_loop().remove_reader(fd)
        self._readable.set()
        return fd

    def _on_readable(self) -> None:
        try:
            chunk = os.read(self._fd, 65536)  # type: ignore[arg-type]
        except BlockingIOError:
            return
        except OSError as exc:
            self._mark_lost(f"{errno.errorcode.get(exc.errno or 0, exc.errno)}: {exc.strerror}")
            return
        if not chunk:
            if self._hung_up():
                self._mark_lost("end of file")
            return
        self.rx_overflow_bytes += append_bounded(self._rx, chunk, self._rx_limit)
        self._readable.set()

    def _hung_up(self) -> bool:
        """Whether an empty read means the device is gone. A serial port in raw mode with
        VMIN = 0 also reads empty when there is simply nothing to read (a wake-up whose bytes
        ``discard_input`` took first), so a terminal counts as gone only when the kernel
        refuses its attributes too (EIO after a hang-up or an unplug)."""
        fd = self._fd
        if fd is None or not os.isatty(fd):
            return True
        try:
            termios.tcgetattr(fd)
        except termios.error:
            return True
        return False

    def _mark_lost(self, reason: str) -> None:
        self._lost = reason
        if self._fd is not None:
            asyncio.get_running_loop().remove_reader(self._fd)
        self._readable.set()

    async def read(self, max_bytes: int = 4096) -> bytes:
        while not self._rx:
            if self._fd is None or self._lost is not None:
                raise PortLost(f"{self.name}: {self._lost or 'not open'}")
            self._readable.clear()
            await self._readable.wait()
        data = bytes(self._rx[:max_bytes])
        del self._rx[:max_bytes]
        self.last_rx_t_s = asyncio.get_running_loop().time()
        return data

    async def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            if self._fd is None or self._lost is not None:
                raise PortLost(f"{self.name}: {self._lost or 'not open'}")
            try:
                n = os.write(self._fd, view)
            except BlockingIOError:
                await self._wait_writable()
                continue
            except OSError as exc:
                self._mark_lost(f"write: {exc.strerror}")
                raise PortLost(f"{self.name}: {exc.strerror}") from exc
            view = view[n:]

    async def _wait_writable(self) -> None:
        loop = asyncio.get_running_loop()
        ready: asyncio.Future[None] = loop.create_future()
        fd = self._fd
        assert fd is not None  # write() checked it

        def writable() -> None:
            if not ready.done():
                ready.set_result(None)

        loop.add_writer(fd, writable)
        try:
            await ready
        finally:
            loop.remove_writer(fd)

    def discard_input(self) -> int:
        n = len(self._rx)
        self._rx.clear()
        if self.is_open:
            n += self._drain_kernel()
        return n

    def _drain_kernel(self) -> int:
        """Also drop what the kernel holds but the loop has not delivered yet."""
        n = 0
        while True:
            try:
                chunk = os.read(self._fd, 65536)  # type: ignore[arg-type]
            except OSError:
                return n
            if not chunk:
                return n
            n += len(chunk)


class SerialTransport(FdTransport):
    """A serial device (USB CDC-ACM, UART or a pty slave) opened with pyserial.

    pyserial configures the line (raw mode, baud rate, 8N1) and takes an exclusive lock, then the
    event loop watches its file descriptor. ``open()`` after a loss reconnects to the same path,
    which a udev symlink keeps stable across re-enumeration.
    """

    def __init__(self, path: str, baudrate: int = 115200, *, name: str | None = None) -> None:
        super().__init__(name or path)
        self.path = path
        self.baudrate = baudrate
        self._serial = None

    async def open(self) -> None:
        import serial

        await self.close()
        try:
            ser = serial.Serial(self.path, baudrate=self.baudrate, timeout=0, exclusive=True)
        except (serial.SerialException, OSError) as exc:
            raise PortLost(f"{self.name}: cannot open {self.path}: {_open_reason(exc)}") from exc
        self._serial = ser
        self._attach(ser.fileno())

    async def close(self) -> None:
        self._detach()
        ser, self._serial = self._serial, None
        if ser is not None:
            try:
                ser.close()
            except OSError:
                pass


def _open_reason(exc: Exception) -> str:
    """pyserial's reason, plus what it means when the path is no serial port at all (its
    termios calls fail with ENOTTY: ``/dev/null``, a regular file)."""
    cause = exc.__context__
    if isinstance(cause, termios.error) and cause.args and cause.args[0] == errno.ENOTTY:
        return f"not a serial port ({exc})"
    return str(exc)


class TappedTransport(Transport):
    """Wraps a transport and shows every byte and event to a tap, stamped with loop time."""

    def __init__(self, inner: Transport, tap: Tap, port: str | None = None) -> None:
        self.inner = inner
        self.tap = tap
        self.name = port or inner.name

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    @property
    def rx_overflow_bytes(self) -> int:  # type: ignore[override]
        return self.inner.rx_overflow_bytes

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    async def open(self) -> None:
        try:
            await self.inner.open()
        except TransportError as exc:
            self.tap.on_event(self.name, TapEvent.ERROR, str(exc), self._now())
            raise
        self.tap.on_event(self.name, TapEvent.OPEN, "", self._now())

    async def close(self) -> None:
        was_open = self.inner.is_open
        await self.inner.close()
        if was_open:
            self.tap.on_event(self.name, TapEvent.CLOSE, "", self._now())

    async def write_due(self) -> None:
        await self.inner.write_due()

    async def write(self, data: bytes) -> None:
        self.tap.on_tx(self.name, bytes(data), self._now())
        try:
            await self.inner.write(data)
        except TransportError as exc:
            self.tap.on_event(self.name, TapEvent.ERROR, str(exc), self._now())
            raise

    async def read(self, max_bytes: int = 4096) -> bytes:
        try:
            data = await self.inner.read(max_bytes)
        except TransportError as exc:
            self.tap.on_event(self.name, TapEvent.ERROR, str(exc), self._now())
            raise
        except asyncio.CancelledError:
            self.tap.on_event(self.name, TapEvent.CANCELLED, "", self._now())
            raise
        t = self._now()
        self.tap.on_rx(self.name, data, t)
        self.last_rx_t_s = t
        return data

    def discard_input(self) -> int:
        return self.inner.discard_input()


def _make_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave, termios.TCSANOW)
    attrs = termios.tcgetattr(slave)
    attrs[3] &= ~termios.ECHO
    termios.tcsetattr(slave, termios.TCSANOW, attrs)
    return master, slave, os.ttyname(slave)


class PtyDevice(FdTransport, Replugging):
    """The device side of a pseudo-terminal, for simulated devices.

    A client opens :attr:`path` (the pty slave, or the stable symlink ``link`` pointing to it)
    as if it were a USB serial device. The simulator reads and writes the master side through
    the :class:`Transport` interface. It keeps a slave descriptor open itself, so the master
    never sees EIO when a client closes and reopens the port.

    ``unplug()`` closes the pty (the client sees its port vanish) and removes the symlink;
    ``replug()`` makes a new pty and points the symlink at it, as udev does on re-enumeration.
    """

    def __init__(self, name: str, link: str | os.PathLike[str] | None = None) -> None:
        super().__init__(name)
        self.link = Path(link) if link is not None else None
        self._slave: int | None = None
        self.slave_path: str = ""

    @property
    def path(self) -> str:
        """What a client should open: the symlink when there is one, else the slave path."""
        return str(self.link) if self.link is not None else self.slave_path

    async def open(self) -> None:
        await self.close()
        master, slave, slave_path = _make_pty()
        self._slave = slave
        self.slave_path = slave_path
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(slave_path)
            tmp.replace(self.link)
        self._attach(master)

    async def close(self) -> None:
        fd = self._detach()
        if fd is not None:
            os.close(fd)
        if self._slave is not None:
            os.close(self._slave)
            self._slave = None
        if self.link is not None and self.link.is_symlink():
            self.link.unlink(missing_ok=True)


def open_transport(url: str, baudrate: int = 115200, *, name: str | None = None) -> Transport:
    """A transport for a configured device path (``/dev/...`` or a pty path)."""
    return SerialTransport(url, baudrate, name=name)
