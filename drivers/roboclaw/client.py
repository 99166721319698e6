"""Asyncio RoboClaw client: the one owner of a controller's port.

Contract (why each rule exists is in ``docs/roboclaw.md``):

* one transaction at a time (a lock), every request written with one ``write()``;
* input is discarded *before* each request is sent, never between a request and its reply;
* the reply timeout is the wire time of request + reply at ``baudrate`` plus ``margin_s``;
* a timeout, CRC error or bad ack is retried up to ``retries`` times, each time after waiting
  out the device's packet timeout (so its partial-packet buffer is empty) — except a
  non-idempotent write (a buffered move that appends, 41–46 with buffer 0), sent only once;
* failures are typed (:mod:`drivers.roboclaw.errors`), never ``None``, and counted in
  :attr:`RoboclawClient.stats`;
* when the transport reports :class:`~drivers.transport.PortLost` the call raises
  :class:`RoboclawPortLost`; the next call (or :meth:`RoboclawClient.reconnect`) reopens the
  port, at most once per ``reconnect_interval_s``, so a device task can simply keep calling.

All time comes from the running event loop, so scaled and virtual clocks apply.
"""

from __future__ import annotations

import asyncio
import dataclasses
import enum
from dataclasses import dataclass
from typing import Any

from drivers.roboclaw.codec import (
    COMMANDS,
    PACKET_TIMEOUT_S,
    BufferLengths,
    Cmd,
    Currents,
    EncoderReading,
    Encoders,
    Pwms,
    SpeedReading,
    Speeds,
    Status,
    VelocityPid,
    encode_request,
    is_idempotent,
    to_fixed,
)
from drivers.roboclaw.deadline import ReusableDeadline
from drivers.roboclaw.errors import (
    AckError,
    CrcError,
    FrameError,
    InvalidArgument,
    RoboclawError,
    RoboclawPortLost,
    RoboclawTimeout,
)
from drivers.roboclaw.parser import ReplyDecoder
from drivers.transport import PortLost, Transport, TransportError

BITS_PER_BYTE = 10


class Motor(enum.IntEnum):
    M1 = 1
    M2 = 2


@dataclass(frozen=True)
class ClientStatsSnapshot:
    """Counters at one instant (what the runtime publishes)."""

    transactions: int = 0
    ok: int = 0
    failed: int = 0
    crc_errors: int = 0
    timeouts: int = 0
    retries: int = 0
    bad_acks: int = 0
    frame_errors: int = 0
    cancelled: int = 0
    not_retried: int = 0
    port_lost: int = 0
    reconnects: int = 0
    reconnect_failures: int = 0
    bytes_tx: int = 0
    bytes_rx: int = 0
    stray_bytes: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


@dataclass
class ClientStats:
    """Live counters. ``transactions`` counts calls; each ends ``ok``, ``failed`` or
    ``cancelled`` (by the caller, e.g. a timeout around it). Every
    failed attempt is counted once by cause (``crc_errors``, ``timeouts``, ``bad_acks``,
    ``frame_errors``, ``port_lost``); ``retries`` counts re-sends."""

    transactions: int = 0
    ok: int = 0
    failed: int = 0
    crc_errors: int = 0
    timeouts: int = 0
    retries: int = 0
    bad_acks: int = 0
    frame_errors: int = 0
    cancelled: int = 0
    not_retried: int = 0
    port_lost: int = 0
    reconnects: int = 0
    reconnect_failures: int = 0
    bytes_tx: int = 0
    bytes_rx: int = 0
    stray_bytes: int = 0

    def snapshot(self) -> ClientStatsSnapshot:
        return ClientStatsSnapshot(**dataclasses.asdict(self))

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


class RoboclawClient:
    """One RoboClaw controller (one address on one port); see the module docstring."""

    def __init__(self, transport: Transport, address: int = 0x80, baudrate: int = 38400, *,
                 retries: int = 2, margin_s: float = 0.015, name: str = "roboclaw",
                 packet_timeout_s: float = PACKET_TIMEOUT_S, reconnect_interval_s: float = 0.25,
                 status_form: int | None = None) -> None:
        if not 0x80 <= address <= 0x87:
            raise InvalidArgument(f"address 0x{address:02X} outside 0x80..0x87")
        if baudrate <= 0 or retries < 0 or margin_s < 0:
            raise InvalidArgument("baudrate must be > 0, retries and margin_s ≥ 0")
        if status_form not in (None, 2, 4):
            raise InvalidArgument("status_form must be 2, 4 or None (auto)")
        self.transport = transport
        self.address = address
        self.baudrate = baudrate
        self.retries = retries
        self.margin_s = margin_s
        self.name = name
        self.retry_wait_s = packet_timeout_s * 1.2
        self.reconnect_interval_s = reconnect_interval_s
        self.status_form = status_form
        self.stats = ClientStats()
        self.firmware: str | None = None
        self._lock = asyncio.Lock()
        self._deadline = ReusableDeadline()
        self._bare_packets: dict[int, bytes] = {}
        self._closed = True
        self._port_ok = False
        self._last_open_attempt_s: float | None = None
        self._byte_s = BITS_PER_BYTE / baudrate
        self._timeouts = {
            cmd: (2 + spec.request_len + spec.reply_len) * self._byte_s + margin_s
            for cmd, spec in COMMANDS.items()
        }

    # --- connection ----------------------------------------------------------------------

    async def write_due(self) -> None:
        """Await before deciding the next command (:meth:`Transport.write_due`)."""
        await self.transport.write_due()

    @property
    def is_open(self) -> bool:
        return not self._closed and self.transport.is_open

    async def open(self) -> None:
        """Open the port; raises :class:`RoboclawPortLost` if it cannot."""
        async with self._lock:
            self._closed = False
            await self._open_transport(counted=False)

    async def close(self) -> None:
        async with self._lock:
            self._closed = True
            await self.transport.close()

    async def reconnect(self) -> None:
        """Reopen the port now, unless the last attempt was under ``reconnect_interval_s`` ago
        (then :class:`RoboclawPortLost` at once, so a caller's loop cannot spin on open())."""
        async with self._lock:
            await self._reconnect_locked()

    async def _reconnect_locked(self) -> None:
        if self._closed:
            raise RoboclawPortLost(f"{self.name}: client is closed")
        now = asyncio.get_running_loop().time()
        last = self._last_open_attempt_s
        if last is not None and now - last < self.reconnect_interval_s:
            raise RoboclawPortLost(f"{self.name}: port lost; next reconnect attempt in "
                                   f"{self.reconnect_interval_s - (now - last):.3f} s")
        await self.transport.close()
        await self._open_transport(counted=True)

    async def _lost(self, reason: str) -> None:
        """Count the loss once, close our side, raise; the next call may reopen at once."""
        self.stats.port_lost += 1
        self._port_ok = False
        self._last_open_attempt_s = None
        await self.transport.close()
        raise RoboclawPortLost(reason)

    async def _open_transport(self, counted: bool) -> None:
        self._last_open_attempt_s = asyncio.get_running_loop().time()
        try:
            await self.transport.open()
        except TransportError as exc:
            if counted:
                self.stats.reconnect_failures += 1
            reason = str(exc)  # a transport's errors usually name the port already
            raise RoboclawPortLost(reason if reason.startswith(f"{self.name}: ")
                                   else f"{self.name}: {reason}") from exc
        self._port_ok = True
        if counted:
            self.stats.reconnects += 1

    # --- transactions --------------------------------------------------------------------

    def reply_timeout_s(self, cmd: int) -> float:
        return self._timeouts[cmd]

    async def request(self, cmd: int, *values: int) -> Any:
        """One transaction: send ``cmd`` with ``values``, return the decoded reply (``None`` for
        an acknowledged write). Retries as described in the module docstring."""
        if values:
            packet = encode_request(self.address, cmd, *values)
            idempotent = is_idempotent(cmd, values)
        else:
            packet = self._bare_packets.get(cmd) or self._bare_packet(cmd)
            idempotent = True
        stats = self.stats
        async with self._lock:
            stats.transactions += 1
            try:
                value = await self._transact(cmd, packet, idempotent)
            except asyncio.CancelledError:
                stats.cancelled += 1
                raise
            except RoboclawError:
                stats.failed += 1
                raise
            stats.ok += 1
            return value

    def _bare_packet(self, cmd: int) -> bytes:
        packet = self._bare_packets[cmd] = encode_request(self.address, cmd)
        return packet

    async def _transact(self, cmd: int, packet: bytes, idempotent: bool) -> Any:
        stats = self.stats
        if not self.transport.is_open:
            if self._port_ok and not self._closed:
                await self._lost(f"{self.name}: port lost")
            await self._reconnect_locked()
        error: RoboclawError | None = None
        for attempt in range(1 + (self.retries if idempotent else 0)):
            if attempt:
                stats.retries += 1
                await asyncio.sleep(self.retry_wait_s)
            try:
                return await self._attempt(cmd, packet)
            except RoboclawTimeout as exc:
                stats.timeouts += 1
                error = exc
            except CrcError as exc:
                stats.crc_errors += 1
                error = exc
            except AckError as exc:
                stats.bad_acks += 1
                error = exc
            except FrameError as exc:
                stats.frame_errors += 1
                error = exc
            except PortLost as exc:
                await self._lost(f"{self.name}: {exc}")
        if not idempotent and self.retries:
            stats.not_retried += 1
        assert error is not None
        raise error

    async def _attempt(self, cmd: int, packet: bytes) -> Any:
        transport = self.transport
        transport.discard_input()
        await transport.write(packet)
        self.stats.bytes_tx += len(packet)
        form = self.status_form
        decoder = ReplyDecoder(self.address, cmd, status_form=form)
        try:
            async with self._deadline.after(self._timeouts[cmd]):
                while True:
                    chunk = await transport.read(decoder.bytes_needed)
                    self.stats.bytes_rx += len(chunk)
                    if decoder.feed(chunk):
                        break
        except TimeoutError:
            if not decoder.on_silence():
                raise RoboclawTimeout(
                    f"{self.name}: no reply to command {cmd} within "
                    f"{self._timeouts[cmd] * 1000:.1f} ms ({decoder.received} bytes)") from None
        self.stats.stray_bytes += decoder.stray
        if cmd == Cmd.READ_STATUS and form is None:
            self.status_form = 2 if decoder.value.legacy else 4
        return decoder.value

    # --- commands ------------------------------------------------------------------------

    async def read_firmware(self) -> str:
        self.firmware = await self.request(Cmd.READ_FIRMWARE)
        return self.firmware

    async def read_encoders(self) -> Encoders:
        """Both counts (78), signed; take odometry from differences modulo 2**32."""
        return await self.request(Cmd.READ_ENCODERS)

    async def read_encoder_status(self, motor: int) -> EncoderReading:
        """One count with its status byte (16/17): direction, under/overflow since last read."""
        return await self.request(_per_motor(motor, Cmd.READ_ENCODER_M1, Cmd.READ_ENCODER_M2))

    async def read_speeds(self, *, filtered: bool = False) -> Speeds:
        """Instantaneous speeds (79) in one transaction, or the filtered 18/19 in two."""
        if not filtered:
            return await self.request(Cmd.READ_ISPEEDS)
        m1 = await self.read_speed(1)
        m2 = await self.read_speed(2)
        return Speeds(m1.qpps, m2.qpps)

    async def read_speed(self, motor: int, *, raw: bool = False) -> SpeedReading:
        """18/19 (filtered) or 30/31 (raw) with the direction byte."""
        if raw:
            return await self.request(_per_motor(motor, Cmd.READ_RAW_SPEED_M1,
                                                 Cmd.READ_RAW_SPEED_M2))
        return await self.request(_per_motor(motor, Cmd.READ_SPEED_M1, Cmd.READ_SPEED_M2))

    async def read_average_speeds(self) -> Speeds:
        return await self.request(Cmd.READ_AVERAGE_SPEEDS)

    async def set_speeds(self, m1_qpps: int, m2_qpps: int,
                         accel_qpps2: int | None = None) -> None:
        """Both set-points (37), or with one acceleration for both (40). Replaces any queue."""
        if accel_qpps2 is None:
            await self.request(Cmd.SPEED_M1M2, m1_qpps, m2_qpps)
        else:
            await self.request(Cmd.SPEED_ACCEL_M1M2, accel_qpps2, m1_qpps, m2_qpps)

    async def set_speed(self, motor: int, qpps: int, accel_qpps2: int | None = None) -> None:
        if accel_qpps2 is None:
            await self.request(_per_motor(motor, Cmd.SPEED_M1, Cmd.SPEED_M2), qpps)
        else:
            await self.request(_per_motor(motor, Cmd.SPEED_ACCEL_M1, Cmd.SPEED_ACCEL_M2),
                               accel_qpps2, qpps)

    async def stop(self) -> None:
        """Both motors to zero speed now (37 with 0, 0: maximum deceleration, queue cleared)."""
        await self.request(Cmd.SPEED_M1M2, 0, 0)

    async def set_duties(self, m1_fraction: float, m2_fraction: float) -> None:
        """Open-loop duty for both motors (34), −1..1."""
        await self.request(Cmd.DUTY_M1M2, _duty(m1_fraction), _duty(m2_fraction))

    async def set_duty(self, motor: int, fraction: float, accel: int | None = None) -> None:
        if accel is None:
            await self.request(_per_motor(motor, Cmd.DUTY_M1, Cmd.DUTY_M2), _duty(fraction))
        else:
            await self.request(_per_motor(motor, Cmd.DUTY_ACCEL_M1, Cmd.DUTY_ACCEL_M2),
                               _duty(fraction), accel)

    async def buffered_move(self, accel_qpps2: int, m1_qpps: int, m1_counts: int,
                            m2_qpps: int, m2_counts: int, *, replace: bool = True) -> None:
        """46: drive each motor ``counts`` (≥ 0) at a signed speed, then stop. ``replace``
        (buffer 1) aborts what runs and is retried like a set-point; ``replace=False`` (buffer
        0) queues it and is sent once only — after a failure read :meth:`read_buffer_lengths`
        before sending it again."""
        await self.request(Cmd.BUFFERED_SPEED_ACCEL_DIST_M1M2, accel_qpps2, m1_qpps, m1_counts,
                           m2_qpps, m2_counts, 1 if replace else 0)

    async def read_buffer_lengths(self) -> BufferLengths:
        return await self.request(Cmd.READ_BUFFER_LENGTH)

    async def reset_encoders(self) -> None:
        await self.request(Cmd.RESET_ENCODERS)

    async def set_encoder(self, motor: int, counts: int) -> None:
        await self.request(_per_motor(motor, Cmd.SET_ENCODER_M1, Cmd.SET_ENCODER_M2),
                           counts & 0xFFFFFFFF)

    async def set_serial_timeout(self, timeout_s: float) -> None:
        """14: the controller stops both motors when no packet arrives for ``timeout_s``
        (0.1 s steps, 0..25.5; 0 disables)."""
        units = round(timeout_s * 10)
        if not 0 <= units <= 255:
            raise InvalidArgument(f"serial timeout {timeout_s} s outside 0..25.5 s")
        await self.request(Cmd.SET_SERIAL_TIMEOUT, units)

    async def read_serial_timeout(self) -> float:
        return await self.request(Cmd.READ_SERIAL_TIMEOUT)

    async def read_main_battery_v(self) -> float:
        return await self.request(Cmd.READ_MAIN_BATTERY)

    async def read_logic_battery_v(self) -> float:
        return await self.request(Cmd.READ_LOGIC_BATTERY)

    async def read_currents(self) -> Currents:
        return await self.request(Cmd.READ_CURRENTS)

    async def read_pwms(self) -> Pwms:
        return await self.request(Cmd.READ_PWMS)

    async def read_temperature_c(self, sensor: int = 1) -> float:
        return await self.request(Cmd.READ_TEMPERATURE if sensor == 1 else Cmd.READ_TEMPERATURE_2)

    async def read_status(self) -> Status:
        """90 in either firmware form; the first reply fixes the form (``status_form``)."""
        return await self.request(Cmd.READ_STATUS)

    async def set_velocity_pid(self, motor: int, pid: VelocityPid) -> None:
        """28/29 (wire order D, P, I, QPPS)."""
        await self.request(_per_motor(motor, Cmd.SET_VELOCITY_PID_M1, Cmd.SET_VELOCITY_PID_M2),
                           to_fixed(pid.d), to_fixed(pid.p), to_fixed(pid.i), pid.qpps)

    async def read_velocity_pid(self, motor: int) -> VelocityPid:
        """55/56 (wire order P, I, D, QPPS)."""
        return await self.request(_per_motor(motor, Cmd.READ_VELOCITY_PID_M1,
                                             Cmd.READ_VELOCITY_PID_M2))


def _per_motor(motor: int, m1: Cmd, m2: Cmd) -> Cmd:
    if motor == 1:
        return m1
    if motor == 2:
        return m2
    raise InvalidArgument(f"motor must be 1 or 2, got {motor!r}")


def _duty(fraction: float) -> int:
    if not -1.0 <= fraction <= 1.0:
        raise InvalidArgument(f"duty {fraction} outside -1..1")
    return round(fraction * 32767)
