"""The systemd notify protocol, by hand: one datagram per message to ``$NOTIFY_SOCKET``.

A message is newline-separated ``KEY=value`` assignments (``READY=1``, ``STATUS=…``,
``WATCHDOG=1``, ``STOPPING=1``) sent on an ``AF_UNIX``/``SOCK_DGRAM`` socket to the path in
``$NOTIFY_SOCKET``; a name starting with ``@`` is in the abstract namespace (leading NUL byte).
Without the variable every call is a no-op, so the same code runs outside systemd. Sending never
blocks and never raises: a full or vanished socket is counted in ``errors`` (the watchdog then
restarts us, which is what should happen if systemd cannot hear us).

``$WATCHDOG_USEC`` (when ``$WATCHDOG_PID`` is unset or ours) gives the watchdog timeout;
:class:`WatchdogPacer` says when a ping is due — every half of it, as sd_watchdog_enabled(3)
recommends. Who may ping, and when not to, is the runtime's decision (see ``raptor.runtime.app``:
only the control loop, and only while the device tasks make progress).
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


def socket_address(value: str) -> str | bytes:
    """The address to ``sendto`` for a ``$NOTIFY_SOCKET`` value."""
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    return value


class Notifier:
    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        value = env.get("NOTIFY_SOCKET", "")
        self.address: str | bytes | None = socket_address(value) if value else None
        self.watchdog_s: float | None = None
        pid = env.get("WATCHDOG_PID")
        usec = env.get("WATCHDOG_USEC")
        if usec and (not pid or pid == str(os.getpid())):
            try:
                self.watchdog_s = int(usec) / 1e6 if int(usec) > 0 else None
            except ValueError:
                self.watchdog_s = None
        self.sent = 0
        self.errors = 0
        self.last_error = ""
        self._sock: socket.socket | None = None

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def notify(self, *assignments: str) -> bool:
        """Send one datagram with these ``KEY=value`` lines; True if it went out."""
        if self.address is None:
            return False
        if self._sock is None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)
        payload = "\n".join(a.replace("\n", " ") for a in assignments).encode()
        try:
            self._sock.sendto(payload, self.address)
        except OSError as exc:
            self.errors += 1
            self.last_error = exc.strerror or str(exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str) -> bool:
        return self.notify("READY=1", f"STATUS={status}")

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str = "stopping") -> bool:
        return self.notify("STOPPING=1", f"STATUS={status}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class WatchdogPacer:
    """When a ping is due: every ``timeout_s / 2`` of loop time (``None``: never)."""

    def __init__(self, timeout_s: float | None) -> None:
        self.interval_s = None if timeout_s is None else timeout_s / 2.0
        self._last_s: float | None = None

    def due(self, now_s: float) -> bool:
        if self.interval_s is None:
            return False
        return self._last_s is None or now_s - self._last_s >= self.interval_s

    def pinged(self, now_s: float) -> None:
        self._last_s = now_s
