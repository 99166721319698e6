"""Streaming, sans-I/O parser of the Marvelmind byte stream.

Feed it bytes in chunks of any size; it returns every complete frame at once, typed
(:mod:`drivers.marvelmind.codec`). The rules, and why:

* A candidate frame starts at 0xFF. Its type, code and length byte are checked *before* waiting
  for the payload (fixed-size codes must have their exact N), so most false headers inside
  garbage are rejected at once. Unknown codes of a device packet type are accepted with any N
  and kept only if the CRC checks: they come out as :class:`UnknownFrame`, counted.
* On any header or CRC failure the parser drops **one** byte and rescans, so a corrupted frame
  never hides the frames that follow (or start inside) it.
* A candidate that is still waiting for its payload cannot hold back a good frame: if a later
  position in the buffer already holds a complete CRC-valid frame, the waiting candidate was
  false and is skipped. So every frame is released as soon as its last byte arrives.
* Memory is bounded: after ``feed`` returns, at most one incomplete frame (< 262 bytes) is kept.

Counters (:class:`ParserStats`): ``frames`` released (unknown codes included), ``crc_errors``
(candidates with a plausible header and a bad CRC), ``bytes_skipped`` (bytes that belonged to
no released frame), ``unknown_codes`` (released frames of unknown codes), ``malformed``
(CRC-valid frames of a known code whose content is inconsistent, e.g. a beacon count that does
not match N; their bytes count as skipped).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from drivers.marvelmind.codec import (
    DEVICE_PACKET_TYPES,
    MAX_FRAME,
    SPECS,
    Frame,
    FrameError,
    UnknownFrame,
)
from drivers.marvelmind.crc import T8, T16, crc16_modbus, words_struct

_FF = 0xFF
# Frame length → the struct that reads its whole 16-bit words (the CRC loop, inlined in feed).
_FRAME_WORDS = [words_struct(length >> 1) for length in range(MAX_FRAME + 1)]
_SPECS = {key: (spec.lengths, spec.decode) for key, spec in SPECS.items()}


@dataclass(slots=True)
class ParserStats:
    frames: int = 0
    crc_errors: int = 0
    bytes_skipped: int = 0
    unknown_codes: int = 0
    malformed: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class MarvelmindParser:
    """See the module docstring. Not thread-safe; one parser per byte stream."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = ParserStats()

    @property
    def pending_bytes(self) -> int:
        """Bytes held for an incomplete frame (always < 262)."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial frame, e.g. after a reconnect (its bytes count as skipped)."""
        self.stats.bytes_skipped += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        buf = self._buf
        buf += data
        out: list[Frame] = []
        stats = self.stats
        specs = _SPECS
        t16, t8, frame_words = T16, T8, _FRAME_WORDS
        size = len(buf)
        pos = 0
        skipped = 0
        while True:
            p = buf.find(_FF, pos)
            if p < 0:
                skipped += size - pos
                pos = size
                break
            skipped += p - pos
            if p + 5 > size:
                if p + 1 < size and buf[p + 1] not in DEVICE_PACKET_TYPES:
                    skipped += 1
                    pos = p + 1
                    continue
                pos = p
                break
            ptype = buf[p + 1]
            n = buf[p + 4]
            spec = specs.get((ptype << 16) | buf[p + 2] | (buf[p + 3] << 8))
            if spec is None:
                if ptype not in DEVICE_PACKET_TYPES:
                    skipped += 1
                    pos = p + 1
                    continue
            elif n not in spec[0]:
                skipped += 1
                pos = p + 1
                continue
            end = p + n + 7
            if end > size:
                q = buf.find(_FF, p + 1)
                q = self._later_frame(buf, q, size) if q >= 0 and q + 7 <= size else -1
                if q < 0:
                    pos = p
                    break
                skipped += q - p
                pos = q
                continue
            crc = 0xFFFF
            for w in frame_words[n + 7].unpack_from(buf, p):
                crc = t16[crc ^ w]
            if not n & 1:
                crc = (crc >> 8) ^ t8[(crc ^ buf[end - 1]) & 0xFF]
            if crc:
                stats.crc_errors += 1
                skipped += 1
                pos = p + 1
                continue
            if spec is None:
                out.append(UnknownFrame(ptype, buf[p + 2] | (buf[p + 3] << 8),
                                        bytes(buf[p + 5:end - 2])))
                stats.unknown_codes += 1
            else:
                try:
                    out.append(spec[1](buf, p + 5, n))
                except FrameError:
                    stats.malformed += 1
                    skipped += end - p
                    pos = end
                    continue
            pos = end
        if pos:
            del buf[:pos]
        stats.frames += len(out)
        stats.bytes_skipped += skipped
        return out

    @staticmethod
    def _later_frame(buf: bytearray, start: int, size: int) -> int:
        """Start of the first complete, CRC-valid frame at or after ``start``, else -1."""
        specs = _SPECS
        q = start
        while True:
            q = buf.find(_FF, q)
            if q < 0 or q + 7 > size:
                return -1
            ptype = buf[q + 1]
            n = buf[q + 4]
            end = q + n + 7
            if end <= size and ptype in DEVICE_PACKET_TYPES:
                spec = specs.get((ptype << 16) | buf[q + 2] | (buf[q + 3] << 8))
                if (spec is None or n in spec[0]) and not crc16_modbus(buf, q, end):
                    return q
            q += 1
