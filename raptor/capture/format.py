"""The Raptor capture format: an MCAP file with one channel per serial port and JSON channels.

Why MCAP: Foxglove and the ``mcap`` CLI open it as is, it has per-channel sequence numbers and two
nanosecond timestamps per message, and chunks carry a CRC so a damaged part is detected.

Layout (profile :data:`PROFILE`, format :data:`FORMAT_VERSION`):

* Metadata record ``raptor.header``: wall-clock start (UTC ISO-8601 and ns since the Unix epoch),
  the loop time at the start (ns), software version, format version, file index of a rotated run.
* Metadata record ``raptor.config``: the full runtime config as JSON (key ``json``).
* Metadata records ``raptor.device/<port>``: facts learnt during the run (firmware strings, ...);
  a later record for the same port adds to the earlier ones.
* Channel ``/serial/<port>`` (JSON, schema :data:`SERIAL_SCHEMA`): every chunk the drivers read
  (``rx``) or wrote (``tx``) and every port event (``open``, ``reconnect``, ``close``, ``error``),
  in the order they happened. The MCAP ``sequence`` is the per-port sequence number (it continues
  across rotated files, so a gap shows a lost record); ``publish_time`` is the event loop's time in
  ns, exactly as the drivers saw it; ``log_time`` is the same instant on the wall clock (start +
  elapsed loop time) so Foxglove shows real dates instead of 1970.
* Decoded channels (``/tick`` with the pose and commanded speeds, ``/mission``, ``/cmd``, ...):
  JSON objects written by the runtime, for plotting a run without Raptor.

Bytes are base64 in JSON with ``contentEncoding: base64`` so Foxglove shows them as byte arrays.
"""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from typing import Any

PROFILE = "raptor-capture"
FORMAT_VERSION = 1
SERIAL_PREFIX = "/serial/"
HEADER_NAME = "raptor.header"
CONFIG_NAME = "raptor.config"
DEVICE_PREFIX = "raptor.device/"
FILE_SUFFIX = ".mcap"


class Kind(enum.Enum):
    """What a record on a serial channel is."""

    RX = "rx"
    TX = "tx"
    OPEN = "open"
    RECONNECT = "reconnect"
    CLOSE = "close"
    ERROR = "error"
    #: a read its caller gave up (a reply timeout), at the moment the caller's task got it
    CANCELLED = "cancelled"

    @property
    def is_data(self) -> bool:
        return self in (Kind.RX, Kind.TX)


SERIAL_SCHEMA: dict[str, Any] = {
    "title": "raptor.SerialRecord",
    "description": "One read or write on a serial port, or a port event.",
    "type": "object",
    "properties": {
        "kind": {"type": "string", "enum": [k.value for k in Kind]},
        "data": {"type": "string", "contentEncoding": "base64"},
        "detail": {"type": "string"},
    },
    "required": ["kind"],
}

TICK_SCHEMA: dict[str, Any] = {
    "title": "raptor.Tick",
    "description": "One control tick, logged by the runtime at its nominal time t_s.",
    "type": "object",
    "properties": {
        "tick": {"type": "integer"},
        "t_s": {"type": "number", "description": "nominal tick time (loop clock)"},
        "late_s": {"type": "number", "description": "how late the tick ran"},
        "state": {"type": "string", "description": "mission state"},
        "v_m_s": {"type": "number"},
        "omega_rad_s": {"type": "number"},
        "cut": {"type": "boolean", "description": "motors cut"},
        "pose": {"type": ["array", "null"], "items": {"type": "number"},
                 "description": "estimate [x_m, y_m, yaw_rad]"},
    },
}

MISSION_SCHEMA: dict[str, Any] = {
    "title": "raptor.MissionTransition",
    "type": "object",
    "properties": {"previous": {"type": "string"}, "state": {"type": "string"}},
}

COMMAND_SCHEMA: dict[str, Any] = {
    "title": "raptor.Command",
    "type": "object",
    "properties": {"verb": {"type": "string"}, "args": {"type": "object"},
                   "reply": {"type": "object"}},
}

#: Schemas of the decoded channels the runtime writes; any other topic gets :data:`GENERIC_SCHEMA`.
KNOWN_SCHEMAS: dict[str, dict[str, Any]] = {
    "/tick": TICK_SCHEMA,
    "/mission": MISSION_SCHEMA,
    "/cmd": COMMAND_SCHEMA,
}
GENERIC_SCHEMA: dict[str, Any] = {"type": "object"}


def serial_topic(port: str) -> str:
    return SERIAL_PREFIX + port


def port_of_topic(topic: str) -> str | None:
    """The port of a serial channel's topic, None for any other topic."""
    return topic[len(SERIAL_PREFIX):] if topic.startswith(SERIAL_PREFIX) else None


def schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, sort_keys=True).encode()


@dataclass(frozen=True, slots=True)
class SerialRecord:
    """One record of a serial channel. ``t_ns`` is loop time; ``seq`` the per-port sequence."""

    port: str
    kind: Kind
    t_ns: int
    seq: int
    data: bytes = b""
    detail: str = ""

    @property
    def t_s(self) -> float:
        return self.t_ns / 1e9


@dataclass(frozen=True, slots=True)
class JsonRecord:
    """One message of a decoded (JSON) channel."""

    topic: str
    t_ns: int
    seq: int
    obj: Any

    @property
    def t_s(self) -> float:
        return self.t_ns / 1e9


@dataclass(frozen=True)
class Header:
    """What ``raptor.header`` says about a capture file."""

    wall_start_ns: int
    wall_start_iso: str
    loop_start_ns: int
    software_version: str
    format_version: int
    file_index: int = 0
    extra: dict[str, str] = field(default_factory=dict)

    def to_metadata(self) -> dict[str, str]:
        return {
            "wall_start_ns": str(self.wall_start_ns),
            "wall_start_iso": self.wall_start_iso,
            "loop_start_ns": str(self.loop_start_ns),
            "software_version": self.software_version,
            "format_version": str(self.format_version),
            "file_index": str(self.file_index),
            **self.extra,
        }

    @classmethod
    def from_metadata(cls, md: dict[str, str]) -> Header:
        known = {"wall_start_ns", "wall_start_iso", "loop_start_ns", "software_version",
                 "format_version", "file_index"}
        return cls(
            wall_start_ns=int(md.get("wall_start_ns", "0")),
            wall_start_iso=md.get("wall_start_iso", ""),
            loop_start_ns=int(md.get("loop_start_ns", "0")),
            software_version=md.get("software_version", ""),
            format_version=int(md.get("format_version", "0")),
            file_index=int(md.get("file_index", "0")),
            extra={k: v for k, v in md.items() if k not in known},
        )
