"""The recorder seam: what the runtime hands a capture, and the recorder when there is none.

A :class:`Recorder` is a :class:`drivers.transport.Tap` (it sees every byte of every device's
transport) that also takes the runtime's decoded channels (``log_json``: ``/tick``, ``/pose``,
``/cmd``, ``/mission/state``, ``/plan``, ``/shutdown``), each controller's identity once it is
configured, and a hint that now is a good moment to write out (a mission event). The program
that builds the runtime (``raptor run``, ``raptor replay``) builds the recorder, starts it and
closes it; the runtime only calls it, from the event loop, and every call returns at once.
"""

from __future__ import annotations

from typing import Any, Protocol

from drivers.transport import Tap, TapEvent


class Recorder(Tap, Protocol):
    def log_json(self, topic: str, obj: Any, t_s: float) -> None: ...

    def set_device_info(self, port: str, **info: object) -> None: ...

    def request_flush(self) -> None: ...


class NullRecorder:
    """The recorder when nothing records: drops everything (the transports are not tapped)."""

    def on_rx(self, port: str, data: bytes, t_s: float) -> None:
        pass

    def on_tx(self, port: str, data: bytes, t_s: float) -> None:
        pass

    def on_event(self, port: str, event: TapEvent, detail: str, t_s: float) -> None:
        pass

    def log_json(self, topic: str, obj: Any, t_s: float) -> None:
        pass

    def set_device_info(self, port: str, **info: object) -> None:
        pass

    def request_flush(self) -> None:
        pass
