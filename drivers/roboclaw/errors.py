"""Typed errors of the RoboClaw driver: every failure is one of these, never ``None``.

The runtime's device task catches :class:`RoboclawError` and decides by subclass: a timeout or
CRC error means "this tick's data is missing" (already retried), :class:`RoboclawPortLost` means
"the USB device is gone, call again to reconnect".
"""

from __future__ import annotations


class RoboclawError(Exception):
    """Base of every error the RoboClaw codec, client and simulator raise."""


class RoboclawTimeout(RoboclawError):
    """No complete reply within the reply timeout (the device is silent on any bad packet)."""


class CrcError(RoboclawError):
    """A reply arrived whole but its CRC-16/XMODEM does not match."""


class AckError(RoboclawError):
    """A write was answered with a byte other than 0xFF: the stream is out of step."""


class FrameError(RoboclawError):
    """A reply cannot be a valid frame (e.g. a firmware string with no NUL within 48 bytes)."""


class RoboclawPortLost(RoboclawError):
    """The serial device disappeared, could not be (re)opened, or the client is closed."""


class InvalidArgument(RoboclawError, ValueError):
    """A request value is outside what the command's field can carry (caller's bug)."""

