"""Decoding the bytes of a capture with the device codecs in ``drivers/``, when they are installed.

The capture format knows nothing about devices; ``raptor capture info`` and ``dump`` use the
codecs to count and show frames. A codec that is missing only means fewer columns: byte and chunk
counts never depend on it.
"""

from __future__ import annotations

import dataclasses
import enum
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
    """Feeds one port's chunks, in order, to its device's codec; yields printable frames.

    A hedgehog's rx is parsed into frames. A RoboClaw's tx is parsed into requests, and the rx
    that follows a request is decoded as *its* reply (the host waits for each reply before the
    next request, so the pairing is by order): ``← READ_ENCODERS (78): Encoders(...)``. A
    request that gets nothing before the next one, or a reply that does not decode (bad CRC,
    bad ack), says so; rx with no request before it is counted as stray.
    """

    def __init__(self, device: str | None) -> None:
        self.device = device
        self._rx: Any = None
        self._tx: Any = None
        self._reply_decoder: Any = None
        self._pending: Any = None  # (request, ReplyDecoder) awaiting its reply
        self.tx_frames = 0
        self.tx_rejects = 0
        self.replies = 0
        self.reply_errors = 0
        self.unanswered = 0
        self.stray_rx_bytes = 0
        if device == MARVELMIND:
            parser = _optional("drivers.marvelmind.parser", "MarvelmindParser")
            self._rx = parser() if parser else None
        elif device == ROBOCLAW:
            parser = _optional("drivers.roboclaw.parser", "RequestParser")
            self._tx = parser(packet_timeout_s=None) if parser else None
            self._reply_decoder = _optional("drivers.roboclaw.parser", "ReplyDecoder")

    @property
    def available(self) -> bool:
        return self._rx is not None or self._tx is not None

    def rx(self, data: bytes) -> list[Any]:
        if self._rx is not None:
            return [MarvelmindFrame(f) for f in self._rx.feed(data)]
        if self._tx is None:
            return []
        if self._pending is None:
            self.stray_rx_bytes += len(data)
            return [f"stray rx, {len(data)} bytes (no request waiting for them)"]
        request, dec = self._pending
        try:
            done = dec.feed(data)
        except Exception as exc:  # the codec's AckError/CrcError/FrameError, by contract
            self._pending = None
            self.reply_errors += 1
            return [f"<- {_cmd_name(request.cmd)}: bad reply: {exc}"]
        if not done:
            return []
        self._pending = None
        self.replies += 1
        out = [f"<- {_cmd_name(request.cmd)}: "
               + ("ack" if dec.value is None else _render(dec.value))]
        if dec.stray:
            self.stray_rx_bytes += dec.stray
            out.append(f"stray rx, {dec.stray} bytes after the reply")
        return out

    def tx(self, data: bytes) -> list[Any]:
        if self._tx is None:
            return []
        out: list[Any] = []
        for r in self._tx.feed(data, 0.0):
            if not hasattr(r, "cmd"):
                self.tx_rejects += 1
                out.append(f"-> not a request: {r}")
                continue
            self.tx_frames += 1
            out.extend(self._unanswered())
            if self._reply_decoder is not None:
                try:
                    self._pending = (r, self._reply_decoder(r.address, r.cmd, status_form=None))
                except KeyError:
                    self._pending = None
            values = ", ".join(str(v) for v in r.values)
            out.append(f"-> {_cmd_name(r.cmd)}" + (f" {values}" if values else ""))
        return out

    def _unanswered(self) -> list[str]:
        if self._pending is None:
            return []
        request, dec = self._pending
        self._pending = None
        if dec.on_silence():  # an old firmware's 2-byte status
            self.replies += 1
            return [f"<- {_cmd_name(request.cmd)}: {_render(dec.value)}"]
        self.unanswered += 1
        got = f" ({dec.received} bytes of it)" if dec.received else ""
        return [f"<- {_cmd_name(request.cmd)}: no reply before the next request{got}"]

    def counts(self) -> list[FrameCount]:
        out = []
        if self._rx is not None:
            st = self._rx.stats
            out.append(FrameCount("rx", st.frames, st.crc_errors))
        if self._tx is not None:
            out.append(FrameCount("tx", self.tx_frames, self.tx_rejects))
            out.append(FrameCount("reply", self.replies, self.reply_errors))
        return out


class MarvelmindFrame:
    """A hedgehog frame printed as its fields (units in their names), not as a Python repr."""

    def __init__(self, frame: Any) -> None:
        self.frame = frame

    def __str__(self) -> str:
        as_dict = _optional("drivers.marvelmind.codec", "as_dict")
        if as_dict is None:
            return repr(self.frame)
        d = as_dict(self.frame)
        kind = d.pop("type")
        d.pop("packet_type", None)
        return f"{kind} " + " ".join(f"{k}={_render(v)}" for k, v in d.items()
                                     if v is not None and v != "")


def _cmd_name(cmd: int) -> str:
    name = cmd.name if isinstance(cmd, enum.Enum) else None
    return f"{name} ({int(cmd)})" if name else f"command {int(cmd)}"


def _render(v: Any) -> str:
    """Short and readable: enums by name, floats to 6 significant digits, dataclasses as
    ``Name(field=value, ...)``."""
    if isinstance(v, enum.Flag):
        return str(v.name) if v.name else f"0x{int(v.value):x}"
    if isinstance(v, enum.Enum):
        return str(v.name)
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_render(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_render(x)}" for k, x in v.items()) + "}"
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        inner = ", ".join(f"{f.name}={_render(getattr(v, f.name))}"
                          for f in dataclasses.fields(v))
        return f"{type(v).__name__}({inner})"
    return str(v)


def decoder_factory(devices: dict[str, dict[str, str]]) -> Callable[[str], Decoder]:
    return lambda port: Decoder(device_of(port, devices.get(port, {})))
