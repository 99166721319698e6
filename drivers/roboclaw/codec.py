"""RoboClaw packet-serial codec: bytes to typed frames and back, no I/O (sans-I/O).

The client (host side) and the simulator (device side) share this module, so both speak exactly
the same protocol (``docs/roboclaw.md``, ``shared/reference/roboclaw-protocol.md``):

* write request ``addr cmd data… crc_hi crc_lo`` → reply ``FF``;
* read request ``addr cmd`` (no CRC) → reply ``data… crc_hi crc_lo`` with the CRC over
  ``addr cmd data…``;
* CRC-16/XMODEM (:mod:`drivers.roboclaw.crc`), every integer big-endian.

:data:`COMMANDS` is the one table of layouts. Host side: :func:`encode_request` (the replies are
decoded by :class:`drivers.roboclaw.parser.ReplyDecoder`). Device side: :func:`encode_reply` (the
requests are reassembled by :class:`drivers.roboclaw.parser.RequestParser`).
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from drivers.roboclaw.crc import crc16, with_crc
from drivers.roboclaw.errors import InvalidArgument

ACK = 0xFF
ADDRESS_MIN = 0x80
ADDRESS_MAX = 0x87
FIRMWARE_MAX_TEXT = 48
PACKET_TIMEOUT_S = 0.010
FIXED_POINT = 65536


class Cmd(enum.IntEnum):
    DRIVE_FORWARD_M1 = 0
    DRIVE_BACKWARD_M1 = 1
    DRIVE_FORWARD_M2 = 4
    DRIVE_BACKWARD_M2 = 5
    SET_SERIAL_TIMEOUT = 14
    READ_SERIAL_TIMEOUT = 15
    READ_ENCODER_M1 = 16
    READ_ENCODER_M2 = 17
    READ_SPEED_M1 = 18
    READ_SPEED_M2 = 19
    RESET_ENCODERS = 20
    READ_FIRMWARE = 21
    SET_ENCODER_M1 = 22
    SET_ENCODER_M2 = 23
    READ_MAIN_BATTERY = 24
    READ_LOGIC_BATTERY = 25
    SET_VELOCITY_PID_M1 = 28
    SET_VELOCITY_PID_M2 = 29
    READ_RAW_SPEED_M1 = 30
    READ_RAW_SPEED_M2 = 31
    DUTY_M1 = 32
    DUTY_M2 = 33
    DUTY_M1M2 = 34
    SPEED_M1 = 35
    SPEED_M2 = 36
    SPEED_M1M2 = 37
    SPEED_ACCEL_M1 = 38
    SPEED_ACCEL_M2 = 39
    SPEED_ACCEL_M1M2 = 40
    BUFFERED_SPEED_DIST_M1 = 41
    BUFFERED_SPEED_DIST_M2 = 42
    BUFFERED_SPEED_DIST_M1M2 = 43
    BUFFERED_SPEED_ACCEL_DIST_M1 = 44
    BUFFERED_SPEED_ACCEL_DIST_M2 = 45
    BUFFERED_SPEED_ACCEL_DIST_M1M2 = 46
    READ_BUFFER_LENGTH = 47
    READ_PWMS = 48
    READ_CURRENTS = 49
    DUTY_ACCEL_M1 = 52
    DUTY_ACCEL_M2 = 53
    READ_VELOCITY_PID_M1 = 55
    READ_VELOCITY_PID_M2 = 56
    READ_ENCODERS = 78
    READ_ISPEEDS = 79
    READ_TEMPERATURE = 82
    READ_TEMPERATURE_2 = 83
    READ_STATUS = 90
    READ_AVERAGE_SPEEDS = 108


# --- typed results -------------------------------------------------------------------------


class EncoderFlag(enum.Flag, boundary=enum.KEEP):
    """Status byte of commands 16/17 (bits 3–7 reserved, kept raw)."""

    UNDERFLOW = 0x01
    BACKWARD = 0x02
    OVERFLOW = 0x04


class StatusFlag(enum.Flag, boundary=enum.KEEP):
    """Command 90, current firmware (4-byte reply): errors low 16 bits, warnings high 16."""

    E_STOP = 0x00000001
    TEMPERATURE_ERROR = 0x00000002
    TEMPERATURE2_ERROR = 0x00000004
    MAIN_VOLTAGE_HIGH_ERROR = 0x00000008
    LOGIC_VOLTAGE_HIGH_ERROR = 0x00000010
    LOGIC_VOLTAGE_LOW_ERROR = 0x00000020
    M1_DRIVER_FAULT = 0x00000040
    M2_DRIVER_FAULT = 0x00000080
    M1_SPEED_ERROR = 0x00000100
    M2_SPEED_ERROR = 0x00000200
    M1_POSITION_ERROR = 0x00000400
    M2_POSITION_ERROR = 0x00000800
    M1_CURRENT_ERROR = 0x00001000
    M2_CURRENT_ERROR = 0x00002000
    M1_OVER_CURRENT_WARNING = 0x00010000
    M2_OVER_CURRENT_WARNING = 0x00020000
    MAIN_VOLTAGE_HIGH_WARNING = 0x00040000
    MAIN_VOLTAGE_LOW_WARNING = 0x00080000
    TEMPERATURE_WARNING = 0x00100000
    TEMPERATURE2_WARNING = 0x00200000
    S4_TRIGGERED = 0x00400000
    S5_TRIGGERED = 0x00800000
    SPEED_ERROR_LIMIT_WARNING = 0x01000000
    POSITION_ERROR_LIMIT_WARNING = 0x02000000


class LegacyStatusFlag(enum.Flag, boundary=enum.KEEP):
    """Command 90, old firmware (2-byte reply), Ion Motion Control layout."""

    M1_OVER_CURRENT_WARNING = 0x0001
    M2_OVER_CURRENT_WARNING = 0x0002
    E_STOP = 0x0004
    TEMPERATURE_ERROR = 0x0008
    TEMPERATURE2_ERROR = 0x0010
    MAIN_BATTERY_HIGH_ERROR = 0x0020
    LOGIC_BATTERY_HIGH_ERROR = 0x0040
    LOGIC_BATTERY_LOW_ERROR = 0x0080
    M1_DRIVER_FAULT = 0x0100
    M2_DRIVER_FAULT = 0x0200
    MAIN_BATTERY_HIGH_WARNING = 0x0400
    MAIN_BATTERY_LOW_WARNING = 0x0800
    TEMPERATURE_WARNING = 0x1000
    TEMPERATURE2_WARNING = 0x2000
    M1_HOME = 0x4000
    M2_HOME = 0x8000


_LEGACY_ERRORS = 0x03F8
_LEGACY_OVER_CURRENT = 0x0003
_OVER_CURRENT = 0x00033000


@dataclass(frozen=True)
class Status:
    """The status word; ``flags`` is in the layout of the firmware that sent it (``legacy``)."""

    flags: StatusFlag | LegacyStatusFlag
    raw: int
    legacy: bool = False

    @property
    def estop(self) -> bool:
        return bool(self.raw & (0x0004 if self.legacy else 0x0001))

    @property
    def fault(self) -> bool:
        """Any error bit (not warnings): the controller is not driving as commanded."""
        return bool(self.raw & (_LEGACY_ERRORS if self.legacy else 0xFFFF))

    @property
    def over_current(self) -> bool:
        return bool(self.raw & (_LEGACY_OVER_CURRENT if self.legacy else _OVER_CURRENT))

    @classmethod
    def from_raw(cls, raw: int, legacy: bool = False) -> Status:
        return cls(LegacyStatusFlag(raw) if legacy else StatusFlag(raw), raw, legacy)


@dataclass(frozen=True)
class Encoders:
    m1_counts: int
    m2_counts: int


@dataclass(frozen=True)
class EncoderReading:
    counts: int
    flags: EncoderFlag


@dataclass(frozen=True)
class SpeedReading:
    """18/19/30/31: signed counts/s plus the direction byte (1 = backward)."""

    qpps: int
    backward: bool


@dataclass(frozen=True)
class Speeds:
    m1_qpps: int
    m2_qpps: int


@dataclass(frozen=True)
class Currents:
    m1_a: float
    m2_a: float


@dataclass(frozen=True)
class Pwms:
    m1_fraction: float
    m2_fraction: float


@dataclass(frozen=True)
class BufferLengths:
    """47: queued buffered commands per motor; 0x80 means idle (queue empty, last move done)."""

    m1: int
    m2: int

    IDLE = 0x80

    @property
    def idle(self) -> bool:
        return self.m1 == self.IDLE and self.m2 == self.IDLE


@dataclass(frozen=True)
class VelocityPid:
    """Velocity PID gains (16.16 fixed point on the wire) and the QPPS at 100 % duty."""

    p: float
    i: float
    d: float
    qpps: int


def to_fixed(gain: float) -> int:
    value = round(gain * FIXED_POINT)
    if not 0 <= value <= 0xFFFFFFFF:
        raise InvalidArgument(f"PID gain {gain} outside 0..65535.99998")
    return value


# --- the command table ---------------------------------------------------------------------


class Kind(enum.Enum):
    READ = "read"
    WRITE = "write"


@dataclass(frozen=True)
class CommandSpec:
    """Layout of one command: request data (writes) or reply data (reads), big-endian."""

    cmd: Cmd
    kind: Kind
    request: struct.Struct
    reply: struct.Struct
    decode: Callable[[tuple[Any, ...]], Any] | None = None
    variable: bool = False

    @property
    def request_len(self) -> int:
        """Bytes on the wire after addr+cmd: data and CRC for writes, nothing for reads."""
        return self.request.size + 2 if self.kind is Kind.WRITE else 0

    @property
    def reply_len(self) -> int:
        """Fixed reply length including CRC; the ack for writes; maximum for the firmware."""
        if self.kind is Kind.WRITE:
            return 1
        if self.variable:
            return FIRMWARE_MAX_TEXT + 1 + 2
        return self.reply.size + 2


_NONE = struct.Struct(">")


def _w(cmd: Cmd, fmt: str) -> CommandSpec:
    return CommandSpec(cmd, Kind.WRITE, struct.Struct(">" + fmt), _NONE)


def _r(cmd: Cmd, fmt: str, decode: Callable[[tuple[Any, ...]], Any]) -> CommandSpec:
    return CommandSpec(cmd, Kind.READ, _NONE, struct.Struct(">" + fmt), decode)


def _speed_reading(v: tuple[int, int]) -> SpeedReading:
    return SpeedReading(v[0], v[1] != 0)


_SPECS = [
    _w(Cmd.DRIVE_FORWARD_M1, "B"),
    _w(Cmd.DRIVE_BACKWARD_M1, "B"),
    _w(Cmd.DRIVE_FORWARD_M2, "B"),
    _w(Cmd.DRIVE_BACKWARD_M2, "B"),
    _w(Cmd.SET_SERIAL_TIMEOUT, "B"),
    _r(Cmd.READ_SERIAL_TIMEOUT, "B", lambda v: v[0] / 10.0),
    _r(Cmd.READ_ENCODER_M1, "iB", lambda v: EncoderReading(v[0], EncoderFlag(v[1]))),
    _r(Cmd.READ_ENCODER_M2, "iB", lambda v: EncoderReading(v[0], EncoderFlag(v[1]))),
    _r(Cmd.READ_SPEED_M1, "iB", _speed_reading),
    _r(Cmd.READ_SPEED_M2, "iB", _speed_reading),
    _w(Cmd.RESET_ENCODERS, ""),
    CommandSpec(Cmd.READ_FIRMWARE, Kind.READ, _NONE, _NONE, None, variable=True),
    _w(Cmd.SET_ENCODER_M1, "I"),
    _w(Cmd.SET_ENCODER_M2, "I"),
    _r(Cmd.READ_MAIN_BATTERY, "H", lambda v: v[0] / 10.0),
    _r(Cmd.READ_LOGIC_BATTERY, "H", lambda v: v[0] / 10.0),
    _w(Cmd.SET_VELOCITY_PID_M1, "IIII"),
    _w(Cmd.SET_VELOCITY_PID_M2, "IIII"),
    _r(Cmd.READ_RAW_SPEED_M1, "iB", _speed_reading),
    _r(Cmd.READ_RAW_SPEED_M2, "iB", _speed_reading),
    _w(Cmd.DUTY_M1, "h"),
    _w(Cmd.DUTY_M2, "h"),
    _w(Cmd.DUTY_M1M2, "hh"),
    _w(Cmd.SPEED_M1, "i"),
    _w(Cmd.SPEED_M2, "i"),
    _w(Cmd.SPEED_M1M2, "ii"),
    _w(Cmd.SPEED_ACCEL_M1, "Ii"),
    _w(Cmd.SPEED_ACCEL_M2, "Ii"),
    _w(Cmd.SPEED_ACCEL_M1M2, "Iii"),
    _w(Cmd.BUFFERED_SPEED_DIST_M1, "iIB"),
    _w(Cmd.BUFFERED_SPEED_DIST_M2, "iIB"),
    _w(Cmd.BUFFERED_SPEED_DIST_M1M2, "iIiIB"),
    _w(Cmd.BUFFERED_SPEED_ACCEL_DIST_M1, "IiIB"),
    _w(Cmd.BUFFERED_SPEED_ACCEL_DIST_M2, "IiIB"),
    _w(Cmd.BUFFERED_SPEED_ACCEL_DIST_M1M2, "IiIiIB"),
    _r(Cmd.READ_BUFFER_LENGTH, "BB", lambda v: BufferLengths(v[0], v[1])),
    _r(Cmd.READ_PWMS, "hh", lambda v: Pwms(v[0] / 32767, v[1] / 32767)),
    _r(Cmd.READ_CURRENTS, "hh", lambda v: Currents(v[0] / 100.0, v[1] / 100.0)),
    _w(Cmd.DUTY_ACCEL_M1, "hI"),
    _w(Cmd.DUTY_ACCEL_M2, "hI"),
    _r(Cmd.READ_VELOCITY_PID_M1, "IIII",
       lambda v: VelocityPid(v[0] / FIXED_POINT, v[1] / FIXED_POINT, v[2] / FIXED_POINT, v[3])),
    _r(Cmd.READ_VELOCITY_PID_M2, "IIII",
       lambda v: VelocityPid(v[0] / FIXED_POINT, v[1] / FIXED_POINT, v[2] / FIXED_POINT, v[3])),
    _r(Cmd.READ_ENCODERS, "ii", lambda v: Encoders(v[0], v[1])),
    _r(Cmd.READ_ISPEEDS, "ii", lambda v: Speeds(v[0], v[1])),
    _r(Cmd.READ_TEMPERATURE, "H", lambda v: v[0] / 10.0),
    _r(Cmd.READ_TEMPERATURE_2, "H", lambda v: v[0] / 10.0),
    _r(Cmd.READ_STATUS, "I", lambda v: Status.from_raw(v[0])),
    _r(Cmd.READ_AVERAGE_SPEEDS, "ii", lambda v: Speeds(v[0], v[1])),
]

COMMANDS: dict[int, CommandSpec] = {spec.cmd: spec for spec in _SPECS}
LEGACY_STATUS = struct.Struct(">H")

BUFFERED_MOVES = frozenset({
    Cmd.BUFFERED_SPEED_DIST_M1, Cmd.BUFFERED_SPEED_DIST_M2, Cmd.BUFFERED_SPEED_DIST_M1M2,
    Cmd.BUFFERED_SPEED_ACCEL_DIST_M1, Cmd.BUFFERED_SPEED_ACCEL_DIST_M2,
    Cmd.BUFFERED_SPEED_ACCEL_DIST_M1M2,
})


def is_idempotent(cmd: int, values: tuple[int, ...] = ()) -> bool:
    """Whether sending a request twice is harmless: not for a buffered move that appends
    (buffer flag 0), because a retry after a lost ack would queue the move twice."""
    return not (cmd in BUFFERED_MOVES and values and values[-1] == 0)


# --- host side -----------------------------------------------------------------------------


def _check_address(address: int) -> None:
    if not ADDRESS_MIN <= address <= ADDRESS_MAX:
        raise InvalidArgument(f"address 0x{address:02X} outside 0x80..0x87")


def encode_request(address: int, cmd: int, *values: int) -> bytes:
    """The request bytes: ``addr cmd`` for reads, ``addr cmd data crc`` for writes."""
    _check_address(address)
    spec = COMMANDS.get(cmd)
    if spec is None:
        raise InvalidArgument(f"command {cmd} is not supported")
    if spec.kind is Kind.READ:
        if values:
            raise InvalidArgument(f"read command {cmd} takes no data")
        return bytes((address, cmd))
    try:
        data = spec.request.pack(*values)
    except struct.error as exc:
        raise InvalidArgument(f"command {spec.cmd.name}: bad values {values}: {exc}") from exc
    return with_crc(bytes((address, cmd)) + data)


def encode_reply(address: int, cmd: int, *values: int) -> bytes:
    """A read reply: data and CRC over ``addr cmd data`` (device side)."""
    return encode_reply_data(address, cmd, COMMANDS[cmd].reply.pack(*values))


def encode_reply_data(address: int, cmd: int, data: bytes) -> bytes:
    """A read reply from raw data bytes (firmware text, the 2-byte legacy status)."""
    return data + crc16(bytes((address, cmd)) + data).to_bytes(2, "big")


def encode_firmware(address: int, text: str) -> bytes:
    """Reply to 21: text (must end with LF, ≤ 48 bytes), NUL, CRC."""
    raw = text.encode("ascii")
    if len(raw) > FIRMWARE_MAX_TEXT or 0 in raw:
        raise InvalidArgument(f"firmware string must be ≤ {FIRMWARE_MAX_TEXT} bytes without NUL")
    return encode_reply_data(address, Cmd.READ_FIRMWARE, raw + b"\x00")
