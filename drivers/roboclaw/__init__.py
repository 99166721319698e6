"""RoboClaw packet-serial driver: a pure codec, an asyncio client and a simulated controller.

``drivers.roboclaw.sim`` (the simulator) is imported on its own so that
``python -m drivers.roboclaw.sim`` runs it cleanly.
"""

from drivers.roboclaw.client import ClientStats, ClientStatsSnapshot, Motor, RoboclawClient
from drivers.roboclaw.codec import (
    BufferLengths,
    Currents,
    EncoderFlag,
    EncoderReading,
    Encoders,
    LegacyStatusFlag,
    Pwms,
    SpeedReading,
    Speeds,
    Status,
    StatusFlag,
    VelocityPid,
)
from drivers.roboclaw.errors import (
    AckError,
    CrcError,
    FrameError,
    InvalidArgument,
    RoboclawError,
    RoboclawPortLost,
    RoboclawTimeout,
)

__all__ = [
    "AckError", "BufferLengths", "ClientStats", "ClientStatsSnapshot", "CrcError", "Currents",
    "EncoderFlag", "EncoderReading", "Encoders", "FrameError", "InvalidArgument",
    "LegacyStatusFlag", "Motor", "Pwms", "RoboclawClient", "RoboclawError", "RoboclawPortLost",
    "RoboclawTimeout", "SpeedReading", "Speeds", "Status", "StatusFlag", "VelocityPid",
]
