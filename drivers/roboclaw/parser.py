"""RoboClaw streaming parsers, sans-I/O: bytes in, typed replies or requests out.

Host side, :class:`ReplyDecoder` turns the bytes that answer one request into its typed value
(the client feeds it whatever the port returns); device side, :class:`RequestParser`
reassembles requests from fragments with the packet timeout (the simulator feeds it). Both use
the layouts of :data:`drivers.roboclaw.codec.COMMANDS`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from drivers.roboclaw.codec import (
    ACK,
    ADDRESS_MAX,
    ADDRESS_MIN,
    COMMANDS,
    FIRMWARE_MAX_TEXT,
    LEGACY_STATUS,
    PACKET_TIMEOUT_S,
    Cmd,
    Kind,
    Status,
)
from drivers.roboclaw.crc import crc16
from drivers.roboclaw.errors import AckError, CrcError, FrameError


class ReplyDecoder:
    """Incrementally decodes the reply to one request: feed bytes until :meth:`feed` is true.

    Raises :class:`AckError` (write answered by a byte other than 0xFF), :class:`CrcError` or
    :class:`FrameError`; never anything else, whatever the bytes (property-tested). Bytes after
    the end of the frame are not consumed (``stray`` counts them).

    Command 90 has two firmware forms. ``status_form`` 4 or 2 expects that one; ``None`` (auto)
    expects 4 bytes and, if the line falls silent after exactly a valid 2-byte frame,
    :meth:`on_silence` accepts it as the old firmware's reply.
    """

    __slots__ = ("_buf", "_cmd", "_form", "_legacy", "_prefix", "_spec", "done", "expected",
                 "stray", "value")

    def __init__(self, address: int, cmd: int, *, status_form: int | None = 4) -> None:
        self._spec = COMMANDS[cmd]
        self._cmd = cmd
        self._prefix = bytes((address, cmd))
        self._buf = bytearray()
        self._form = status_form
        self.done = False
        self.value: Any = None
        self.stray = 0
        self.expected = self._spec.reply_len
        self._legacy = cmd == Cmd.READ_STATUS and status_form == 2
        if self._legacy:
            self.expected = LEGACY_STATUS.size + 2

    @property
    def received(self) -> int:
        return len(self._buf)

    @property
    def bytes_needed(self) -> int:
        """An upper bound on the bytes still to read (exact except for the firmware string)."""
        return 0 if self.done else self.expected - len(self._buf)

    def feed(self, data: bytes) -> bool:
        if self.done:
            self.stray += len(data)
            return True
        if self._spec.kind is Kind.WRITE:
            if not data:
                return False
            if data[0] != ACK:
                raise AckError(f"command {self._cmd}: ack 0x{data[0]:02X}, expected 0xFF")
            self.stray += len(data) - 1
            self.done = True
            return True
        if self._spec.variable:
            return self._feed_text(data)
        if not self._buf and len(data) >= self.expected:  # the usual case: one whole reply
            self.stray += len(data) - self.expected
            self._finish(data[: self.expected], legacy=self._legacy)
            return True
        take = self.expected - len(self._buf)
        self._buf += data[:take]
        self.stray += max(0, len(data) - take)
        if len(self._buf) < self.expected:
            return False
        self._finish(bytes(self._buf), legacy=self._legacy)
        return True

    def _feed_text(self, data: bytes) -> bool:
        for i, byte in enumerate(data):
            self._buf.append(byte)
            nul = self._buf.find(0)
            if nul >= 0 and len(self._buf) == nul + 3:
                self.stray += len(data) - i - 1
                frame = bytes(self._buf)
                self._check_crc(frame[:-2], frame[-2:])
                text = frame[: nul]
                try:
                    self.value = text.decode("ascii").rstrip("\n")
                except UnicodeDecodeError as exc:
                    raise FrameError(f"firmware string is not ASCII: {text!r}") from exc
                self.done = True
                return True
            if nul < 0 and len(self._buf) > FIRMWARE_MAX_TEXT:
                raise FrameError(f"firmware string without NUL in {len(self._buf)} bytes")
        return False

    def on_silence(self) -> bool:
        """Called when the reply timeout expires: accepts an old firmware's 2-byte status."""
        if (self._cmd == Cmd.READ_STATUS and self._form is None and not self.done
                and len(self._buf) == LEGACY_STATUS.size + 2):
            frame = bytes(self._buf)
            if crc16(self._prefix + frame[:2]) == int.from_bytes(frame[2:], "big"):
                self._finish(frame, legacy=True)
                return True
        return False

    def _check_crc(self, data: bytes, crc: bytes) -> None:
        expect = crc16(self._prefix + data)
        got = int.from_bytes(crc, "big")
        if expect != got:
            raise CrcError(f"command {self._cmd}: CRC 0x{got:04X}, expected 0x{expect:04X}")

    def _finish(self, frame: bytes, legacy: bool) -> None:
        self._check_crc(frame[:-2], frame[-2:])
        if legacy:
            self.value = Status.from_raw(LEGACY_STATUS.unpack(frame[:-2])[0], legacy=True)
        else:
            self.value = self._spec.decode(self._spec.reply.unpack(frame[:-2]))  # type: ignore[misc]
        self.done = True


def decode_reply(address: int, cmd: int, reply: bytes, *, status_form: int | None = 4) -> Any:
    """Decode one complete reply (tests and tools); raises the decoder's errors, or
    :class:`FrameError` when the bytes end before the frame does."""
    dec = ReplyDecoder(address, cmd, status_form=status_form)
    if dec.feed(reply) or dec.on_silence():
        if dec.stray:
            raise FrameError(f"command {cmd}: {dec.stray} bytes after the reply")
        return dec.value
    raise FrameError(f"command {cmd}: reply incomplete after {dec.received} bytes")


@dataclass(frozen=True)
class Request:
    """A whole, CRC-checked request as the device received it."""

    address: int
    cmd: Cmd
    values: tuple[int, ...]
    raw: bytes


class Reject(enum.Enum):
    """Why the device ignored bytes (it never answers them)."""

    BAD_ADDRESS = "bad address"
    UNKNOWN_COMMAND = "unknown command"
    BAD_CRC = "bad crc"
    GAP = "packet timeout"


class RequestParser:
    """Device side: reassembles requests from fragments and applies the packet timeout.

    ``feed(data, t_s)`` returns the complete requests and the rejections, in order. A gap longer
    than ``packet_timeout_s`` between two bytes of one packet discards the partial packet
    (``None`` turns the rule off). An unknown command or an address outside 0x80..0x87 drops one
    byte and resynchronises; a bad CRC drops the whole packet. Addresses are not filtered here:
    on a shared bus the unit still has to skip a packet meant for another one.
    """

    def __init__(self, packet_timeout_s: float | None = PACKET_TIMEOUT_S) -> None:
        self.packet_timeout_s = packet_timeout_s
        self._buf = bytearray()
        self._last_t: float | None = None

    @property
    def pending(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes, t_s: float) -> list[Request | Reject]:
        out: list[Request | Reject] = []
        if (self._buf and self.packet_timeout_s is not None and self._last_t is not None
                and t_s - self._last_t > self.packet_timeout_s):
            self._buf.clear()
            out.append(Reject.GAP)
        self._last_t = t_s
        buf = self._buf
        buf += data
        while buf:
            address = buf[0]
            if not ADDRESS_MIN <= address <= ADDRESS_MAX:
                del buf[0]
                out.append(Reject.BAD_ADDRESS)
                continue
            if len(buf) < 2:
                break
            spec = COMMANDS.get(buf[1])
            if spec is None:
                del buf[0]
                out.append(Reject.UNKNOWN_COMMAND)
                continue
            total = 2 + spec.request_len
            if len(buf) < total:
                break
            frame = bytes(buf[:total])
            del buf[:total]
            if spec.kind is Kind.READ:
                out.append(Request(address, spec.cmd, (), frame))
                continue
            if crc16(frame[:-2]) != int.from_bytes(frame[-2:], "big"):
                out.append(Reject.BAD_CRC)
                continue
            out.append(Request(address, spec.cmd, spec.request.unpack(frame[2:-2]), frame))
        return out
