"""CRC-16/MODBUS (poly 0x8005 reflected = 0xA001, init 0xFFFF, no final XOR), as Marvelmind uses.

The parser checks every candidate frame, so this is the hot loop. A 16-bit register that consumes
16 bits at a time is fully replaced by a lookup, so a 65536-entry table (built once from the
byte table, ~30 ms) halves the Python-level iterations: ``crc = T16[crc ^ word]``.
"""

from __future__ import annotations

import struct

_POLY = 0xA001


def _byte_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = (crc >> 1) ^ _POLY if crc & 1 else crc >> 1
        table.append(crc)
    return table


T8 = _byte_table()
_T8 = T8
# T16[v] = two zero-byte steps from register v (see the module docstring).
T16 = [(_T8[(c1 := (v >> 8) ^ _T8[v & 0xFF]) & 0xFF] ^ (c1 >> 8)) for v in range(65536)]
_T16 = T16

_WORDS: dict[int, struct.Struct] = {k: struct.Struct(f"<{k}H") for k in range(132)}


def words_struct(k: int) -> struct.Struct:
    """The struct that reads ``k`` little-endian 16-bit words."""
    return _WORDS[k] if k in _WORDS else struct.Struct(f"<{k}H")


def crc16_modbus(data: bytes | bytearray | memoryview, start: int = 0,
                 end: int | None = None) -> int:
    """CRC of ``data[start:end]``. A frame with its CRC appended (low byte first) gives 0."""
    if end is None:
        end = len(data)
    length = end - start
    crc = 0xFFFF
    t16 = _T16
    for w in words_struct(length >> 1).unpack_from(data, start):
        crc = t16[crc ^ w]
    if length & 1:
        crc = (crc >> 8) ^ _T8[(crc ^ data[end - 1]) & 0xFF]
    return crc


def append_crc(body: bytes) -> bytes:
    """``body`` followed by its CRC, low byte first."""
    return body + struct.pack("<H", crc16_modbus(body))
