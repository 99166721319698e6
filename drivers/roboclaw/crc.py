"""CRC-16/XMODEM (poly 0x1021, init 0, no reflection, no final XOR), as the RoboClaw uses.

``binascii.crc_hqx`` is exactly this CRC, in C; every frame in both directions carries it
big-endian over ``addr cmd data…``.
"""

from __future__ import annotations

import binascii


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/XMODEM of ``data``, continuing from ``crc``."""
    return binascii.crc_hqx(data, crc)


def with_crc(frame: bytes) -> bytes:
    """``frame`` followed by its CRC, big-endian."""
    return frame + crc16(frame).to_bytes(2, "big")
