"""First-order model of one RoboClaw channel: speed control, encoder, current draw, queue.

It is the simulator's motor and the seam to a physical plant: a plant reads
:attr:`MotorModel.commanded_qpps` / :attr:`MotorModel.speed_qpps` and feeds back what the wheel
must push — :meth:`MotorModel.set_traction` (the rim force the ground asks for: rolling
resistance, the lateral scrub of a skid-steer turn) and :meth:`MotorModel.set_load` (a wheel
pushing against something, or stalled against a wall) — and the supply voltage
(:attr:`MotorModel.supply_v`). Slip between the wheel and the ceiling is the plant's business: the
encoder sits on the motor, so it counts what the motor turns, not what the robot travels.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

U32 = 1 << 32
DUTY_FULL = 32767
QUEUE_MAX = 64


class MotorMode(enum.Enum):
    SPEED = "speed"
    DUTY = "duty"


@dataclass(frozen=True)
class BufferedMove:
    speed_qpps: int
    accel_qpps2: int
    distance_counts: int


@dataclass
class MotorModel:
    """State of one channel; ``step(dt_s)`` advances it.

    Speed mode: the set-point ramps to :attr:`commanded_qpps` at :attr:`accel_qpps2`, the wheel
    follows it with time constant :attr:`time_constant_s`, limited to ``max_qpps × (1 − load)``.
    Duty mode: the wheel tends to ``duty / 32767 × max_qpps × (1 − load)``.

    Current (A, what command 49 reports) is the sum of
    * the traction part: a motor of constant :attr:`efficiency` η delivering the rim force
      ``F`` (:meth:`set_traction`) at wheel speed ``v`` takes ``F·v/η`` from the H-bridge; with
      the duty ``v / v_full`` (``v_full = max_qpps × m_per_count``, the wheel's speed at full
      duty) its current is ``F · v_full / (η · supply_v)``, proportional to torque, signed as F;
    * the stall part ``stall × load × effort`` (``stall × effort`` when stalled), where effort
      is the set-point over the reachable speed (saturating at 1, as the velocity loop does
      against a load).

    No-load losses (gearbox, bearings) are part of η: an unloaded wheel draws nothing.

    Duty (command 48) in speed mode is what the velocity loop must apply: the back-EMF share
    ``speed / max`` plus the stall current's resistive share ``I_stall_part / stall``; in duty
    mode it is the commanded duty. The H-bridge draws :attr:`battery_current_a` = duty × current
    from the battery, so the battery-side power of the traction part is exactly ``F·v/η``.
    """

    max_qpps: int = 44000
    max_accel_qpps2: int = 400_000
    time_constant_s: float = 0.03
    stall_current_a: float = 8.0
    efficiency: float = 0.5
    m_per_count: float = math.pi * 0.065 / 1920
    supply_v: float = 12.0
    traction_n: float = 0.0
    mode: MotorMode = MotorMode.SPEED
    commanded_qpps: int = 0
    accel_qpps2: int = 400_000
    duty: int = 0
    duty_accel: int = 0
    setpoint_qpps: float = 0.0
    speed_qpps: float = 0.0
    filtered_qpps: float = 0.0
    average_qpps: float = 0.0
    encoder_counts: int = 0
    underflow: bool = False
    overflow: bool = False
    load: float = 0.0
    stalled: bool = False
    current_a: float = 0.0
    pid_d: int = 0x4000
    pid_p: int = 0x10000
    pid_i: int = 0x8000
    pid_qpps: int = 44000
    queue: deque[BufferedMove] = field(default_factory=deque)
    active: BufferedMove | None = None
    _travelled: int = 0
    _frac: float = 0.0
    _duty_now: float = 0.0
    _pwm: float = 0.0

    def set_traction(self, force_n: float) -> None:
        """Plant feedback: the force (N) the wheel must push on the ground at its rim, in the
        motor's sign convention (positive drives ``speed_qpps`` positive)."""
        self.traction_n = force_n

    def set_load(self, load: float, stalled: bool = False) -> None:
        """Plant feedback: ``load`` 0..1 of the motor's torque taken by resistance; ``stalled``
        holds the wheel still (the controller keeps pushing and draws stall current)."""
        self.load = min(1.0, max(0.0, load))
        self.stalled = stalled

    def command_speed(self, qpps: int, accel_qpps2: int | None = None) -> None:
        """35–40: a new set-point replaces whatever runs or is queued."""
        self.mode = MotorMode.SPEED
        self.commanded_qpps = qpps
        self.accel_qpps2 = accel_qpps2 or self.max_accel_qpps2
        self.queue.clear()
        self.active = None

    def command_duty(self, duty: int, accel: int = 0) -> None:
        self.mode = MotorMode.DUTY
        self.duty = duty
        self.duty_accel = accel
        self.queue.clear()
        self.active = None

    def buffered(self, move: BufferedMove, replace: bool) -> bool:
        """41–46: ``replace`` aborts and runs now; else append. False when the queue is full."""
        if replace:
            self.queue.clear()
            self.active = None
        elif len(self.queue) >= QUEUE_MAX:
            return False
        self.queue.append(move)
        if self.active is None:
            self._next_move()
        return True

    def stop(self) -> None:
        """Serial timeout or e-stop: zero set-point, queue cleared."""
        self.command_speed(0, self.max_accel_qpps2)
        self.duty = 0

    @property
    def buffer_length(self) -> int:
        """47's per-motor byte: 0x80 idle, else the number of queued moves."""
        if self.active is None and not self.queue:
            return 0x80
        return len(self.queue)

    @property
    def pwm_fraction(self) -> float:
        """The H-bridge's duty, −1..1 (see the class docstring)."""
        return self._pwm

    @property
    def battery_current_a(self) -> float:
        """What this channel draws from the battery: duty × motor current (negative when
        the motor regenerates)."""
        return self._pwm * self.current_a

    def reset_encoder(self, counts: int = 0) -> None:
        self.encoder_counts = counts % U32
        self._frac = 0.0

    def read_flags(self) -> int:
        """Status byte of 16/17; under/overflow are cleared by reading."""
        flags = (0x01 if self.underflow else 0) | (0x04 if self.overflow else 0)
        flags |= 0x02 if self.speed_qpps < 0 else 0
        self.underflow = self.overflow = False
        return flags

    def _next_move(self) -> None:
        self._travelled = 0
        if self.queue:
            move = self.queue.popleft()
            self.active = move
            self.mode = MotorMode.SPEED
            self.commanded_qpps = move.speed_qpps
            self.accel_qpps2 = move.accel_qpps2 or self.max_accel_qpps2
        else:
            self.active = None
            self.commanded_qpps = 0

    def step(self, dt_s: float, halted: bool = False) -> None:
        """Advance by ``dt_s``; ``halted`` (e-stop) drives the wheel to zero."""
        if dt_s <= 0:
            return
        limit = self.max_qpps * (1.0 - self.load)
        if self.mode is MotorMode.DUTY:
            target_duty = 0 if halted else self.duty
            if self.duty_accel:
                step = self.duty_accel * dt_s
                self._duty_now += max(-step, min(step, target_duty - self._duty_now))
            else:
                self._duty_now = float(target_duty)
            target = self._duty_now / DUTY_FULL * limit
            self.setpoint_qpps = target
        else:
            goal = 0 if halted else self.commanded_qpps
            step = self.accel_qpps2 * dt_s
            self.setpoint_qpps += max(-step, min(step, goal - self.setpoint_qpps))
            target = max(-limit, min(limit, self.setpoint_qpps))
        if self.stalled:
            self.speed_qpps = 0.0
        else:
            self.speed_qpps += (target - self.speed_qpps) * _lag(dt_s, self.time_constant_s)
        self.filtered_qpps += (self.speed_qpps - self.filtered_qpps) * _lag(dt_s, 0.02)
        self.average_qpps += (self.speed_qpps - self.average_qpps) * _lag(dt_s, 1.0)
        self._frac += self.speed_qpps * dt_s
        whole = math.floor(self._frac) if self._frac >= 0 else -math.floor(-self._frac)
        self._frac -= whole
        counts = self.encoder_counts + whole
        if counts >= U32:
            self.overflow = True
        elif counts < 0:
            self.underflow = True
        self.encoder_counts = counts % U32
        effort = min(1.0, abs(self.setpoint_qpps) / max(1.0, limit))
        full = max(1, self.max_qpps)
        direction = self.speed_qpps or self.setpoint_qpps or self._duty_now
        stall_a = self.stall_current_a * (effort if self.stalled else self.load * effort)
        v_full_m_s = full * self.m_per_count
        traction_a = self.traction_n * v_full_m_s / (self.efficiency * max(1.0, self.supply_v))
        self.current_a = math.copysign(stall_a, direction) + traction_a
        if self.mode is MotorMode.DUTY:
            self._pwm = self._duty_now / DUTY_FULL
        else:
            resistive = stall_a / self.stall_current_a if self.stall_current_a > 0 else 0.0
            pwm = self.speed_qpps / full + math.copysign(resistive, direction)
            self._pwm = max(-1.0, min(1.0, pwm))
        if self.active is not None:
            self._travelled += abs(whole)
            if self._travelled >= self.active.distance_counts:
                self._next_move()


def _lag(dt_s: float, tau_s: float) -> float:
    """Fraction of the gap a first-order lag closes in ``dt_s``."""
    return 1.0 - math.exp(-dt_s / tau_s)
