"""Decoding the bytes of a capture with the device codecs in ``drivers/``, when they are installed.

The capture format knows nothing about devices; ``raptor capture info`` and ``dump`` use the
codecs to count and show frames. A codec that is missing only means fewer columns: byte and chunk
counts never depend on it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

MARVELMIND = "marvelmind"
ROBOCLAW = "roboclaw"


def device_of(port: str, info: dict[str, str]) -> str | None:
    """The device kind of a port: its recorded ``device`` fact, else a guess from its name."""
    if info.get("device") in (MARVELMIND, ROBOCLAW):
        return info["device"]
    name = port.lower()
    if "hedgehog" in name or "marvelmind" in name or "beacon" in name:
        return MARVELMIND
    if "roboclaw" in name or name in ("front", "back", "rear"):
        return ROBOCLAW
    return None


def _optional(module: str, attr: str) -> Any:
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError):
        return None


@dataclass(frozen=True)
class FrameCount:
    direction: str
    frames: int
    errors: int

    def __str__(self) -> str:
        return f"{self.frames} {self.direction} frames ({self.errors} errors)"


class Decoder:
    """Feeds one port's chunks, in order, to its device's codec; yields printable frames."""

    def __init__(self, device: str | None) -> None:
        self.device = device
        self._rx: Any = None
        self._tx: Any = None
        self.tx_frames = 0
        self.tx_rejects = 0
        if device == MARVELMIND:
            parser = _optional("drivers.marvelmind.parser", "MarvelmindParser")
            self._rx = parser() if parser else None
        elif device == ROBOCLAW:
            parser = _optional("drivers.roboclaw.codec", "RequestParser")
            self._tx = parser(packet_timeout_s=None) if parser else None

    @property
    def available(self) -> bool:
        return self._rx is not None or self._tx is not None

    def rx(self, data: bytes) -> list[Any]:
        return list(self._rx.feed(data)) if self._rx is not None else []

    def tx(self, data: bytes) -> list[Any]:
        if self._tx is None:
            return []
        out = self._tx.feed(data, 0.0)
        requests = [r for r in out if hasattr(r, "cmd")]
        self.tx_frames += len(requests)
        self.tx_rejects += len(out) - len(requests)
        return out

    def counts(self) -> list[FrameCount]:
        out = []
        if self._rx is not None:
            st = self._rx.stats
            out.append(FrameCount("rx", st.frames, st.crc_errors))
        if self._tx is not None:
            out.append(FrameCount("tx", self.tx_frames, self.tx_rejects))
        return out


def decoder_factory(devices: dict[str, dict[str, str]]) -> Callable[[str], Decoder]:
    return lambda port: Decoder(device_of(port, devices.get(port, {})))
