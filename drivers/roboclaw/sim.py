"""A simulated RoboClaw 2-channel controller serving packet serial on a pseudo-terminal.

Faithful to the reference (``shared/reference/roboclaw-protocol.md`` §10) so that any correct
client works against it: requests reassembled from fragments, a partial packet discarded after
a 10 ms gap, silence on a bad CRC, an unknown command or another address, ``FF`` acks, the
serial timeout of command 14 stopping both motors, the 2- or 4-byte status word, and the
firmware string. It uses the same codec as the client.

Physics: two :class:`~drivers.roboclaw.motor_model.MotorModel`. By default the simulator advances
them itself (a tick task, and up to "now" before each request). A physical plant instead sets
``external_clock = True`` and calls :meth:`RoboclawSim.step` from its own loop, reading
``motor.commanded_qpps`` / ``motor.speed_qpps`` and feeding back ``motor.set_load(...)``. Either
way ``on_step(dt_s)`` is called after each step. The serial timeout always runs on the event
loop's clock, so scaled clocks work.

Faults (:class:`SimFaults`) make it misbehave on purpose; :meth:`RoboclawSim.unplug` makes the
USB device vanish and come back.

``python -m drivers.roboclaw.sim [--address 0x80] [--baud 38400] [--link PATH]`` prints the
device path as its first line and serves until SIGTERM.
"""

from __future__ import annotations

import argparse
import asyncio
import random
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

from drivers.roboclaw.codec import (
    ACK,
    COMMANDS,
    LEGACY_STATUS,
    PACKET_TIMEOUT_S,
    Cmd,
    Kind,
    StatusFlag,
    encode_firmware,
    encode_reply,
    encode_reply_data,
)
from drivers.roboclaw.errors import RoboclawError
from drivers.roboclaw.motor_model import DUTY_FULL, QUEUE_MAX, BufferedMove, MotorModel
from drivers.roboclaw.parser import Reject, Request, RequestParser
from drivers.transport import PluggableDevice, PortLost, PtyDevice, Transport

DEFAULT_FIRMWARE = "USB Roboclaw 2x7a v4.2.8\n"
_ACK = bytes([ACK])
_MOTION = frozenset(range(32, 47)) | {0, 1, 4, 5}
_WRITES = frozenset(cmd for cmd, spec in COMMANDS.items() if spec.kind is Kind.WRITE)


@dataclass
class SimFaults:
    """Injected misbehaviour of the reply path, drawn from the simulator's seeded RNG.

    ``corrupt_rate``: probability that each reply byte is flipped; ``drop_rate``: probability
    that a reply is not sent at all; ``delay_s`` with ``delay_rate``: that fraction of replies is
    sent ``delay_s`` late (the device is busy meanwhile, as a real one is); ``garbage_rate``:
    probability that 1–8 random bytes (line noise) precede a reply.
    """

    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    delay_s: float = 0.0
    delay_rate: float = 1.0
    garbage_rate: float = 0.0


@dataclass
class SimStats:
    requests: int = 0
    replies: int = 0
    acks: int = 0
    ignored: dict[str, int] = field(default_factory=dict)
    dropped_replies: int = 0
    corrupted_replies: int = 0
    delayed_replies: int = 0
    garbage_bursts: int = 0
    serial_timeouts: int = 0
    unplugs: int = 0

    def ignore(self, reason: str) -> None:
        self.ignored[reason] = self.ignored.get(reason, 0) + 1


_LEGACY_MAP = {
    StatusFlag.M1_OVER_CURRENT_WARNING: 0x0001, StatusFlag.M2_OVER_CURRENT_WARNING: 0x0002,
    StatusFlag.E_STOP: 0x0004, StatusFlag.TEMPERATURE_ERROR: 0x0008,
    StatusFlag.TEMPERATURE2_ERROR: 0x0010, StatusFlag.MAIN_VOLTAGE_HIGH_ERROR: 0x0020,
    StatusFlag.LOGIC_VOLTAGE_HIGH_ERROR: 0x0040, StatusFlag.LOGIC_VOLTAGE_LOW_ERROR: 0x0080,
    StatusFlag.M1_DRIVER_FAULT: 0x0100, StatusFlag.M2_DRIVER_FAULT: 0x0200,
    StatusFlag.MAIN_VOLTAGE_HIGH_WARNING: 0x0400, StatusFlag.MAIN_VOLTAGE_LOW_WARNING: 0x0800,
    StatusFlag.TEMPERATURE_WARNING: 0x1000, StatusFlag.TEMPERATURE2_WARNING: 0x2000,
}


def _i32(value: float) -> int:
    return max(-(1 << 31), min((1 << 31) - 1, round(value)))


def _i16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


def _signed32(u: int) -> int:
    return u - (1 << 32) if u >= 1 << 31 else u


class RoboclawSim:
    """One simulated controller on ``device`` (a :class:`PtyDevice`, or any transport).

    ``status_form`` 4 (current firmware) or 2 (old); ``legacy_ack`` whether commands 0/1/4/5 are
    acknowledged (4.2.8 yes, 4.3.6 no); ``timeout_resets_on_any_packet`` False restricts the
    serial-timeout reset to motion commands (the manual does not say which is true);
    ``wire_time`` delays each reply by the bytes' time at ``baudrate`` plus ``turnaround_s``.
    """

    def __init__(self, device: PtyDevice | Transport, address: int = 0x80,
                 baudrate: int = 38400, *, firmware: str = DEFAULT_FIRMWARE,
                 wire_time: bool = False, turnaround_s: float = 0.0005,
                 packet_timeout_s: float | None = PACKET_TIMEOUT_S, status_form: int = 4,
                 legacy_ack: bool = True, timeout_resets_on_any_packet: bool = True,
                 tick_s: float = 0.02, seed: int = 0) -> None:
        encode_firmware(address, firmware)
        if status_form not in (2, 4):
            raise ValueError("status_form must be 2 or 4")
        self.device = device
        self.address = address
        self.baudrate = baudrate
        self.firmware = firmware
        self.wire_time = wire_time
        self.turnaround_s = turnaround_s
        self.status_form = status_form
        self.legacy_ack = legacy_ack
        self.timeout_resets_on_any_packet = timeout_resets_on_any_packet
        self.tick_s = tick_s
        self.motors: tuple[MotorModel, MotorModel] = (MotorModel(), MotorModel())
        self.faults = SimFaults()
        self.stats = SimStats()
        self.rng = random.Random(seed)
        self.external_clock = False
        self.on_step: Callable[[float], None] | None = None
        self.main_battery_v = 12.0
        self.logic_battery_v = 5.0
        self.temperature_c = 25.0
        self.temperature2_c = 25.0
        self.current_limit_a = 7.0
        self.main_low_warning_v = 9.9
        self.main_high_warning_v = 16.0
        self.raised = StatusFlag(0)
        self.serial_timeout_units = 0
        self.serial_timeout_expired = False
        self._parser = RequestParser(packet_timeout_s)
        self._plugged = asyncio.Event()
        self._watchdog_wake = asyncio.Event()
        self._last_packet_s = 0.0
        self._last_step_s: float | None = None

    @property
    def path(self) -> str:
        """What a client opens (the stable symlink if the device has one)."""
        return self.device.path if isinstance(self.device, PluggableDevice) else self.device.name

    # --- test and plant controls ----------------------------------------------------------

    def raise_status(self, flags: StatusFlag) -> None:
        """Set status bits (90) as a fault would; ``E_STOP`` also halts both motors."""
        self.raised |= flags

    def clear_status(self, flags: StatusFlag) -> None:
        self.raised &= ~flags

    def status_word(self) -> StatusFlag:
        """Raised bits plus the ones the simulated state implies."""
        word = self.raised
        for flag, motor in zip((StatusFlag.M1_OVER_CURRENT_WARNING,
                                StatusFlag.M2_OVER_CURRENT_WARNING), self.motors, strict=True):
            if abs(motor.current_a) > self.current_limit_a:
                word |= flag
        if self.main_battery_v < self.main_low_warning_v:
            word |= StatusFlag.MAIN_VOLTAGE_LOW_WARNING
        if self.main_battery_v > self.main_high_warning_v:
            word |= StatusFlag.MAIN_VOLTAGE_HIGH_WARNING
        return word

    @property
    def serial_timeout_s(self) -> float:
        return self.serial_timeout_units / 10.0

    def step(self, dt_s: float) -> None:
        """Advance both motors by ``dt_s`` (the plant calls this when ``external_clock``)."""
        halted = bool(self.raised & StatusFlag.E_STOP)
        for motor in self.motors:
            motor.step(dt_s, halted)
        if self.on_step is not None:
            self.on_step(dt_s)

    def _advance(self) -> None:
        now = asyncio.get_running_loop().time()
        if self._last_step_s is not None and not self.external_clock:
            self.step(now - self._last_step_s)
        self._last_step_s = now

    async def unplug(self, duration_s: float | None = None) -> None:
        """The USB device vanishes (the pty closes); after ``duration_s`` it comes back. The
        motors keep their last command meanwhile, as a battery-powered controller does; only
        the serial timeout stops them."""
        if not isinstance(self.device, PluggableDevice):
            raise RoboclawError("unplug needs a pluggable device (a pty or a null modem)")
        self._plugged.clear()
        self.stats.unplugs += 1
        await self.device.unplug()
        if duration_s is not None:
            await asyncio.sleep(duration_s)
            await self.replug()

    async def replug(self) -> None:
        assert isinstance(self.device, PluggableDevice)
        await self.device.replug()
        self._parser = RequestParser(self._parser.packet_timeout_s)
        self._plugged.set()

    # --- serving --------------------------------------------------------------------------

    async def serve(self) -> None:
        """Serve requests until cancelled (opens the device if needed)."""
        if not self.device.is_open:
            await self.device.open()
        self._plugged.set()
        self._last_packet_s = asyncio.get_running_loop().time()
        self._last_step_s = None
        self._advance()
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._ticker())
            tg.create_task(self._watchdog())
            await self._serve_requests()

    async def _ticker(self) -> None:
        """Keeps the motors moving between requests (idle while a plant owns the clock)."""
        while True:
            await asyncio.sleep(self.tick_s if not self.external_clock else 10 * self.tick_s)
            self._advance()

    async def _watchdog(self) -> None:
        """Stops both motors when no (counted) packet arrived for the serial timeout."""
        loop = asyncio.get_running_loop()
        wake = self._watchdog_wake
        while True:
            wake.clear()
            if self.serial_timeout_units == 0 or self.serial_timeout_expired:
                await wake.wait()
                continue
            now = loop.time()
            deadline = self._last_packet_s + self.serial_timeout_s
            if now < deadline:
                try:
                    async with asyncio.timeout(deadline - now):
                        await wake.wait()
                except TimeoutError:
                    pass
                continue
            self._advance()
            for motor in self.motors:
                motor.stop()
            self.serial_timeout_expired = True
            self.stats.serial_timeouts += 1

    async def _serve_requests(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            try:
                data = await self.device.read()
            except PortLost:
                if self._plugged.is_set():
                    raise
                await self._plugged.wait()
                continue
            for item in self._parser.feed(data, loop.time()):
                if isinstance(item, Reject):
                    self.stats.ignore(item.value)
                    continue
                if item.address != self.address:
                    self.stats.ignore("other address")
                    continue
                reply = self._handle(item)
                if reply is None:
                    continue
                self._touch(item.cmd)
                await self._send(item, reply)

    def _touch(self, cmd: int) -> None:
        if self.timeout_resets_on_any_packet or cmd in _MOTION:
            self._last_packet_s = asyncio.get_running_loop().time()
            if self.serial_timeout_expired:
                self.serial_timeout_expired = False
                self._watchdog_wake.set()

    async def _send(self, req: Request, reply: bytes) -> None:
        faults, rng = self.faults, self.rng
        if faults.drop_rate and rng.random() < faults.drop_rate:
            self.stats.dropped_replies += 1
            return
        if faults.corrupt_rate:
            out = bytearray(reply)
            hit = False
            for i in range(len(out)):
                if rng.random() < faults.corrupt_rate:
                    out[i] ^= rng.randrange(1, 256)
                    hit = True
            if hit:
                self.stats.corrupted_replies += 1
                reply = bytes(out)
        if faults.garbage_rate and rng.random() < faults.garbage_rate:
            self.stats.garbage_bursts += 1
            reply = rng.randbytes(rng.randint(1, 8)) + reply
        delay = 0.0
        if faults.delay_s and rng.random() < faults.delay_rate:
            self.stats.delayed_replies += 1
            delay += faults.delay_s
        if self.wire_time:
            delay += (len(req.raw) + len(reply)) * 10 / self.baudrate + self.turnaround_s
        if delay:
            await asyncio.sleep(delay)
        try:
            await self.device.write(reply)
        except PortLost:
            return
        if req.cmd in _WRITES:
            self.stats.acks += 1
        else:
            self.stats.replies += 1

    # --- command handlers -----------------------------------------------------------------

    def _handle(self, req: Request) -> bytes | None:
        """Apply one request; the reply bytes, or None for silence."""
        self.stats.requests += 1
        self._advance()
        handler = self._HANDLERS.get(req.cmd)
        if handler is None:
            self.stats.ignore("unsupported")
            return None
        reply = handler(self, req.cmd, req.values)
        if reply is None:
            self.stats.ignore("refused")
        return reply

    def _motor(self, cmd: int, m1: int) -> MotorModel:
        return self.motors[cmd - m1]

    def _h_legacy(self, cmd: int, v: tuple[int, ...]) -> bytes | None:
        if not self.legacy_ack or v[0] > 127:
            return None
        duty = round(v[0] / 127 * DUTY_FULL) * (-1 if cmd in (1, 5) else 1)
        self.motors[0 if cmd < 4 else 1].command_duty(duty)
        return _ACK

    def _h_set_timeout(self, cmd: int, v: tuple[int, ...]) -> bytes:
        self.serial_timeout_units = v[0]
        self.serial_timeout_expired = False
        self._last_packet_s = asyncio.get_running_loop().time()
        self._watchdog_wake.set()
        return _ACK

    def _h_read_timeout(self, cmd: int, v: tuple[int, ...]) -> bytes:
        return encode_reply(self.address, cmd, self.serial_timeout_units)

    def _h_encoder(self, cmd: int, v: tuple[int, ...]) -> bytes:
        m = self._motor(cmd, Cmd.READ_ENCODER_M1)
        return encode_reply(self.address, cmd, _signed32(m.encoder_counts), m.read_flags())

    def _h_speed(self, cmd: int, v: tuple[int, ...]) -> bytes:
        m = self._motor(cmd, Cmd.READ_SPEED_M1)
        s = _i32(m.filtered_qpps)
        return encode_reply(self.address, cmd, s, 1 if s < 0 else 0)

    def _h_raw_speed(self, cmd: int, v: tuple[int, ...]) -> bytes:
        m = self._motor(cmd, Cmd.READ_RAW_SPEED_M1)
        s = _i32(m.speed_qpps)
        return encode_reply(self.address, cmd, s, 1 if s < 0 else 0)

    def _h_reset_encoders(self, cmd: int, v: tuple[int, ...]) -> bytes:
        for m in self.motors:
            m.reset_encoder()
        return _ACK

    def _h_firmware(self, cmd: int, v: tuple[int, ...]) -> bytes:
        return encode_firmware(self.address, self.firmware)

    def _h_set_encoder(self, cmd: int, v: tuple[int, ...]) -> bytes:
        self._motor(cmd, Cmd.SET_ENCODER_M1).reset_encoder(v[0])
        return _ACK

    def _h_battery(self, cmd: int, v: tuple[int, ...]) -> bytes:
        volts = self.main_battery_v if cmd == Cmd.READ_MAIN_BATTERY else self.logic_battery_v
        return encode_reply(self.address, cmd, max(0, min(0xFFFF, round(volts * 10))))

    def _h_set_pid(self, cmd: int, v: tuple[int, ...]) -> bytes:
        m = self._motor(cmd, Cmd.SET_VELOCITY_PID_M1)
        m.pid_d, m.pid_p, m.pid_i, m.pid_qpps = v
        if m.pid_qpps > 0:
            m.max_qpps = m.pid_qpps
        return _ACK

    def _h_read_pid(self, cmd: int, v: tuple[int, ...]) -> bytes:
        m = self._motor(cmd, Cmd.READ_VELOCITY_PID_M1)
        return encode_reply(self.address, cmd, m.pid_p, m.pid_i, m.pid_d, m.pid_qpps)

    def _h_duty(self, cmd: int, v: tuple[int, ...]) -> bytes:
        if cmd == Cmd.DUTY_M1M2:
            self.motors[0].command_duty(v[0])
            self.motors[1].command_duty(v[1])
        elif cmd in (Cmd.DUTY_ACCEL_M1, Cmd.DUTY_ACCEL_M2):
            self._motor(cmd, Cmd.DUTY_ACCEL_M1).command_duty(v[0], v[1])
        else:
            self._motor(cmd, Cmd.DUTY_M1).command_duty(v[0])
        return _ACK

    def _h_speed_cmd(self, cmd: int, v: tuple[int, ...]) -> bytes:
        m1, m2 = self.motors
        if cmd == Cmd.SPEED_M1M2:
            m1.command_speed(v[0])
            m2.command_speed(v[1])
        elif cmd == Cmd.SPEED_ACCEL_M1M2:
            m1.command_speed(v[1], v[0])
            m2.command_speed(v[2], v[0])
        elif cmd in (Cmd.SPEED_M1, Cmd.SPEED_M2):
            self._motor(cmd, Cmd.SPEED_M1).command_speed(v[0])
        else:
            self._motor(cmd, Cmd.SPEED_ACCEL_M1).command_speed(v[1], v[0])
        return _ACK

    def _h_buffered(self, cmd: int, v: tuple[int, ...]) -> bytes | None:
        replace = v[-1] != 0
        moves: list[tuple[MotorModel, BufferedMove]]
        if cmd in (Cmd.BUFFERED_SPEED_DIST_M1, Cmd.BUFFERED_SPEED_DIST_M2):
            moves = [(self._motor(cmd, Cmd.BUFFERED_SPEED_DIST_M1), BufferedMove(v[0], 0, v[1]))]
        elif cmd == Cmd.BUFFERED_SPEED_DIST_M1M2:
            moves = [(self.motors[0], BufferedMove(v[0], 0, v[1])),
                     (self.motors[1], BufferedMove(v[2], 0, v[3]))]
        elif cmd in (Cmd.BUFFERED_SPEED_ACCEL_DIST_M1, Cmd.BUFFERED_SPEED_ACCEL_DIST_M2):
            moves = [(self._motor(cmd, Cmd.BUFFERED_SPEED_ACCEL_DIST_M1),
                      BufferedMove(v[1], v[0], v[2]))]
        else:
            moves = [(self.motors[0], BufferedMove(v[1], v[0], v[2])),
                     (self.motors[1], BufferedMove(v[3], v[0], v[4]))]
        if not replace and any(len(m.queue) >= QUEUE_MAX for m, _ in moves):
            return None
        for motor, move in moves:
            motor.buffered(move, replace)
        return _ACK

    def _h_buffer_length(self, cmd: int, v: tuple[int, ...]) -> bytes:
        return encode_reply(self.address, cmd, *(m.buffer_length for m in self.motors))

    def _h_pwms(self, cmd: int, v: tuple[int, ...]) -> bytes:
        return encode_reply(self.address, cmd,
                            *(_i16(m.pwm_fraction * DUTY_FULL) for m in self.motors))

    def _h_currents(self, cmd: int, v: tuple[int, ...]) -> bytes:
        return encode_reply(self.address, cmd, *(_i16(m.current_a * 100) for m in self.motors))

    def _h_encoders(self, cmd: int, v: tuple[int, ...]) -> bytes:
        m1, m2 = self.motors
        return encode_reply(self.address, cmd, _signed32(m1.encoder_counts),
                            _signed32(m2.encoder_counts))

    def _h_ispeeds(self, cmd: int, v: tuple[int, ...]) -> bytes:
        m1, m2 = self.motors
        if cmd == Cmd.READ_AVERAGE_SPEEDS:
            return encode_reply(self.address, cmd, _i32(m1.average_qpps), _i32(m2.average_qpps))
        return encode_reply(self.address, cmd, _i32(m1.speed_qpps), _i32(m2.speed_qpps))

    def _h_temperature(self, cmd: int, v: tuple[int, ...]) -> bytes:
        temp = self.temperature_c if cmd == Cmd.READ_TEMPERATURE else self.temperature2_c
        return encode_reply(self.address, cmd, max(0, min(0xFFFF, round(temp * 10))))

    def _h_status(self, cmd: int, v: tuple[int, ...]) -> bytes:
        word = self.status_word()
        if self.status_form == 4:
            return encode_reply(self.address, cmd, word.value & 0xFFFFFFFF)
        legacy = 0
        for flag, bit in _LEGACY_MAP.items():
            if word & flag:
                legacy |= bit
        return encode_reply_data(self.address, cmd, LEGACY_STATUS.pack(legacy))

    _HANDLERS: ClassVar[dict[int, Callable[[RoboclawSim, int, tuple[int, ...]], bytes | None]]] = {
        Cmd.DRIVE_FORWARD_M1: _h_legacy, Cmd.DRIVE_BACKWARD_M1: _h_legacy,
        Cmd.DRIVE_FORWARD_M2: _h_legacy, Cmd.DRIVE_BACKWARD_M2: _h_legacy,
        Cmd.SET_SERIAL_TIMEOUT: _h_set_timeout, Cmd.READ_SERIAL_TIMEOUT: _h_read_timeout,
        Cmd.READ_ENCODER_M1: _h_encoder, Cmd.READ_ENCODER_M2: _h_encoder,
        Cmd.READ_SPEED_M1: _h_speed, Cmd.READ_SPEED_M2: _h_speed,
        Cmd.RESET_ENCODERS: _h_reset_encoders, Cmd.READ_FIRMWARE: _h_firmware,
        Cmd.SET_ENCODER_M1: _h_set_encoder, Cmd.SET_ENCODER_M2: _h_set_encoder,
        Cmd.READ_MAIN_BATTERY: _h_battery, Cmd.READ_LOGIC_BATTERY: _h_battery,
        Cmd.SET_VELOCITY_PID_M1: _h_set_pid, Cmd.SET_VELOCITY_PID_M2: _h_set_pid,
        Cmd.READ_RAW_SPEED_M1: _h_raw_speed, Cmd.READ_RAW_SPEED_M2: _h_raw_speed,
        Cmd.DUTY_M1: _h_duty, Cmd.DUTY_M2: _h_duty, Cmd.DUTY_M1M2: _h_duty,
        Cmd.DUTY_ACCEL_M1: _h_duty, Cmd.DUTY_ACCEL_M2: _h_duty,
        Cmd.SPEED_M1: _h_speed_cmd, Cmd.SPEED_M2: _h_speed_cmd, Cmd.SPEED_M1M2: _h_speed_cmd,
        Cmd.SPEED_ACCEL_M1: _h_speed_cmd, Cmd.SPEED_ACCEL_M2: _h_speed_cmd,
        Cmd.SPEED_ACCEL_M1M2: _h_speed_cmd,
        Cmd.BUFFERED_SPEED_DIST_M1: _h_buffered, Cmd.BUFFERED_SPEED_DIST_M2: _h_buffered,
        Cmd.BUFFERED_SPEED_DIST_M1M2: _h_buffered,
        Cmd.BUFFERED_SPEED_ACCEL_DIST_M1: _h_buffered,
        Cmd.BUFFERED_SPEED_ACCEL_DIST_M2: _h_buffered,
        Cmd.BUFFERED_SPEED_ACCEL_DIST_M1M2: _h_buffered,
        Cmd.READ_BUFFER_LENGTH: _h_buffer_length, Cmd.READ_PWMS: _h_pwms,
        Cmd.READ_CURRENTS: _h_currents,
        Cmd.READ_VELOCITY_PID_M1: _h_read_pid, Cmd.READ_VELOCITY_PID_M2: _h_read_pid,
        Cmd.READ_ENCODERS: _h_encoders, Cmd.READ_ISPEEDS: _h_ispeeds,
        Cmd.READ_AVERAGE_SPEEDS: _h_ispeeds,
        Cmd.READ_TEMPERATURE: _h_temperature, Cmd.READ_TEMPERATURE_2: _h_temperature,
        Cmd.READ_STATUS: _h_status,
    }


# --- command line ----------------------------------------------------------------------------


def _address(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0x80 <= value <= 0x87:
        raise argparse.ArgumentTypeError(f"{text} outside 0x80..0x87")
    return value


async def _main(args: argparse.Namespace) -> None:
    device = PtyDevice("roboclaw-sim", link=args.link)
    try:
        await device.open()
    except OSError as exc:
        print(f"--link: cannot create {args.link}: {exc.strerror}", file=sys.stderr)
        raise SystemExit(2) from None
    sim = RoboclawSim(device, args.address, args.baud, wire_time=args.wire_time,
                      status_form=args.status_form, firmware=args.firmware + "\n")
    print(device.path, flush=True)
    task = asyncio.current_task()
    assert task is not None
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, task.cancel)
    try:
        await sim.serve()
    except asyncio.CancelledError:
        pass
    finally:
        await device.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.roboclaw.sim",
                                     description="Serve a simulated RoboClaw on a pty.")
    parser.add_argument("--address", type=_address, default=0x80, help="0x80..0x87")
    parser.add_argument("--baud", type=int, default=38400,
                        choices=[2400, 9600, 19200, 38400, 57600, 115200, 230400, 460800])
    parser.add_argument("--link", default=None, help="stable symlink to the pty (like udev's)")
    parser.add_argument("--wire-time", action="store_true", help="emulate the wire's byte time")
    parser.add_argument("--status-form", type=int, choices=[2, 4], default=4)
    parser.add_argument("--firmware", default=DEFAULT_FIRMWARE.rstrip("\n"))
    args = parser.parse_args(argv)
    if len(args.firmware) + 1 > 48 or not args.firmware.isascii():
        parser.error("--firmware: at most 47 ASCII characters")
    asyncio.run(_main(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
