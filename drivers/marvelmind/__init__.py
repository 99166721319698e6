"""Marvelmind "hedgehog" indoor-positioning beacon: codec, streaming parser, reader, simulator.

The codec (:mod:`.codec`, :mod:`.crc`) and :class:`MarvelmindParser` are pure (sans-I/O);
:class:`~drivers.marvelmind.reader.MarvelmindReader` owns the port;
:class:`~drivers.marvelmind.sim.HedgehogSim` serves a simulated hedgehog on a pty with the same
codec (import it from ``drivers.marvelmind.sim``; it is also ``python -m
drivers.marvelmind.sim``). Imports nothing from ``raptor``.
"""

from drivers.marvelmind.codec import (
    BeaconPositions,
    Code,
    Distance,
    Frame,
    FrameError,
    FusedImu,
    HedgehogPosition,
    PathItem,
    PathMovement,
    PositionFlags,
    Quality,
    RawDistances,
    RawImu,
    StationaryBeacon,
    Telemetry,
    TimestampKind,
    UnknownFrame,
    UserPayload,
    ZoneItem,
    as_dict,
    decode_payload,
    encode,
    encode_frame,
    encode_write_ack,
)
from drivers.marvelmind.crc import crc16_modbus
from drivers.marvelmind.parser import MarvelmindParser, ParserStats
from drivers.marvelmind.reader import MarvelmindReader

__all__ = [
    "BeaconPositions",
    "Code",
    "Distance",
    "Frame",
    "FrameError",
    "FusedImu",
    "HedgehogPosition",
    "MarvelmindParser",
    "MarvelmindReader",
    "ParserStats",
    "PathItem",
    "PathMovement",
    "PositionFlags",
    "Quality",
    "RawDistances",
    "RawImu",
    "StationaryBeacon",
    "Telemetry",
    "TimestampKind",
    "UnknownFrame",
    "UserPayload",
    "ZoneItem",
    "as_dict",
    "crc16_modbus",
    "decode_payload",
    "encode",
    "encode_frame",
    "encode_write_ack",
]
