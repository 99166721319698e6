"""Device tasks: the one owner of each device, between its driver and the control loop.

The control loop never awaits a device. It reads each task's latest values and hands it the
next set-point; the task does the I/O:

* :class:`RoboclawDevice` — on every (re)connection, *before anything may move*: set the serial
  timeout (command 14, so the controller stops its motors by itself if we stall), read the
  firmware, the main battery and the status word. Then one cycle per control tick: send the
  set-point (or ``stop`` when the motors are cut), read both encoders, and every
  ``status_period_s`` (counted in cycles) one of status / battery / currents / temperature in
  turn. While the motors move (and for a second after), every :attr:`energy_every` cycles it
  also reads the PWM duty (command 48) and the motor currents (49) — at least
  :data:`ENERGY_RATE_HZ` — for the energy meter (:meth:`take_energy`); at rest the status
  round's currents turn reads both. A driver error
  is counted and retried next cycle; a lost port is reopened (and reconfigured) until it comes
  back. ``heartbeat_s`` moves with every cycle *attempt*, so a controller that does not answer
  still shows a live task — only a task that hangs stops it (that is what the systemd watchdog
  is for). Encoder counts are kept continuous across reconnections (a power-cycled controller
  restarts from 0; the estimator sees no jump).
* A device that does not come up (a path that does not exist, is not a serial port, is held by
  another process or may not be opened; a controller that does not answer) is *said*: its
  :class:`Outage` logs the reason at once, again every :data:`OUTAGE_LOG_PERIOD_S` while it
  lasts and once when the device comes up, and the reason is in the health snapshot
  (``state``, ``last_error``). The retries themselves stay quiet.
* :class:`HedgehogDevice` — runs the Marvelmind reader; position and IMU frames (and the
  fused heading when the estimator uses one) become measurements stamped in host time (device
  timestamps through a clock aligner), queued until
  the control loop takes those stamped at or before its tick.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from raptor.config import HedgehogConfig, RoboclawConfig
from raptor.estimation.clock_align import DeviceClockAligner
from raptor.runtime.energy_watch import EnergySample, SampleKind
from raptor.runtime.measurements import BeaconFix, ImuHeading, ImuRate, Measurement
from raptor.runtime.mixing import Mixer

if TYPE_CHECKING:  # the drivers are imported when a device task runs (the Marvelmind CRC
    # table is built on import), so that the runtime's config check does not pay for them
    from drivers.marvelmind import Frame, MarvelmindReader
    from drivers.roboclaw import RoboclawClient, Status
    from drivers.roboclaw.deadline import ReusableDeadline

log = logging.getLogger("raptor.runtime.devices")

RECONNECT_DELAY_S = 0.25
#: duty and currents are read at least this often while moving (issue 15: ≥ 10 Hz per
#: controller); two short transactions, about 4 ms at 38400 baud, in a 20 ms cycle
ENERGY_RATE_HZ = 20.0
#: ... and for this long after the last non-zero set-point (the body brakes, the current decays)
ENERGY_HOT_S = 1.0
#: while a device stays down its reason is logged again this often (loop seconds)
OUTAGE_LOG_PERIOD_S = 30.0


class DeviceState(enum.Enum):
    """What health says of a device: not tried yet, working, or failing (see ``last_error``)."""

    STARTING = "starting"
    UP = "up"
    DOWN = "down"


class Outage:
    """Says why a device is down without flooding the log: the first failure (or a new
    reason) at once, the same reason again every ``period_s`` while it persists, and the
    recovery once. ``now_s`` is the caller's loop time."""

    def __init__(self, name: str, path: str, period_s: float = OUTAGE_LOG_PERIOD_S) -> None:
        self.name, self.path, self.period_s = name, path, period_s
        self.since_s: float | None = None
        self.reason = ""
        self._logged_s = -math.inf

    @property
    def down(self) -> bool:
        return self.since_s is not None

    def failed(self, reason: str, now_s: float) -> None:
        while reason.startswith(f"{self.name}: "):  # the driver's messages name the port too
            reason = reason[len(self.name) + 2:]
        if self.since_s is None:
            self.since_s = now_s
        if reason != self.reason:
            self.reason = reason
            self._logged_s = now_s
            log.error("%s (%s): not up: %s; retrying", self.name, self.path, reason)
        elif now_s - self._logged_s >= self.period_s:
            self._logged_s = now_s
            log.error("%s (%s): still not up after %.0f s: %s", self.name, self.path,
                      now_s - self.since_s, reason)

    def recovered(self, now_s: float) -> None:
        if self.since_s is not None:
            log.info("%s (%s): up after %.1f s down", self.name, self.path, now_s - self.since_s)
        self.since_s, self.reason, self._logged_s = None, "", -math.inf


def _wrap32(delta: int) -> int:
    """A count difference modulo 2**32, as the nearest signed value (counter wrap-around)."""
    return (delta + (1 << 31)) % (1 << 32) - (1 << 31)


@dataclass(frozen=True)
class WheelReading:
    """Forward-positive continuous counts (left, right) of one controller, read at ``t_s``."""

    t_s: float
    left_counts: int
    right_counts: int


class RoboclawDevice:
    def __init__(self, cfg: RoboclawConfig, client: RoboclawClient, mixer: Mixer,
                 status_period_s: float,
                 device_timeout_s: float, control_period_s: float) -> None:
        self.cfg = cfg
        self.device_timeout_s = device_timeout_s
        self.name = cfg.name
        self.client = client
        self.mixer = mixer
        self.status_period_s = status_period_s
        # counted in cycles, not read off the clock: a replay then polls on the same cycles
        self._status_every = max(1, round(status_period_s / 4 / control_period_s))
        self.ready = False
        self.ready_at_s = math.inf  # rx time of the reply that completed the configuration
        self.firmware: str | None = None
        self.battery_v: float | None = None
        self.battery_t_s: float | None = None
        self.currents_a: tuple[float, float] | None = None
        self.temperature_c: float | None = None
        self.status: Status | None = None
        self.status_t_s = math.inf
        self.last_ok_s: float | None = None
        self.heartbeat_s: float | None = None
        self._readings: deque[WheelReading] = deque(maxlen=8)
        self.errors = 0
        self.last_error = ""
        self.cycles = 0
        self.connects = 0
        self.outage = Outage(cfg.name, cfg.path)
        self.serial_timeout_set_s: float | None = None
        self._setpoint: tuple[int, int] = (0, 0)
        self._cut = True
        self._cut_seq = 0
        self._stopped_seq = 0
        self._stop_acked = asyncio.Event()
        self._finish = False
        self.on_configured: Callable[[RoboclawDevice], None] | None = None
        self._wake = asyncio.Event()
        self._wake_deadline: ReusableDeadline | None = None  # made by run()
        #: run()'s loop (each cycle's reads stamp with it: asking asyncio for the running loop
        #: is a getpid() system call in Python 3.11, several a tick)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._offset = (0, 0)
        self._raw_prev: tuple[int, int] | None = None
        self._cont = (0, 0)
        self._status_countdown = 0
        self._status_turn = 0
        # counted in cycles too (a replay polls on the same cycles)
        self.energy_every = max(1, int(1.0 / (ENERGY_RATE_HZ * control_period_s) + 1e-9))
        self._hot_for = max(1, round(ENERGY_HOT_S / control_period_s))
        self._hot = 0
        self._energy: deque[EnergySample] = deque(maxlen=64)

    # ---- the control loop's side (never blocks) -------------------------------------------

    def command(self, m1_qpps: int, m2_qpps: int) -> None:
        self._setpoint, self._cut = (m1_qpps, m2_qpps), False
        self._wake.set()

    def cut(self) -> None:
        """Stop both motors at the next transaction (an e-stop does not wait for a tick)."""
        self._setpoint, self._cut = (0, 0), True
        self._cut_seq += 1
        self._wake.set()

    async def wait_stopped(self, timeout_s: float) -> bool:
        """Whether the controller acknowledged a stop sent after the latest :meth:`cut`
        within ``timeout_s`` (an e-stop's reply waits for this)."""
        target = self._cut_seq
        try:
            async with asyncio.timeout(timeout_s):
                while self._stopped_seq < target:
                    self._stop_acked.clear()
                    await self._stop_acked.wait()
        except TimeoutError:
            return False
        return True

    def finish(self) -> None:
        """Send a last stop and end the task cleanly (not cancelled mid-transaction)."""
        self._finish = True
        self.cut()

    def take_energy(self, t_s: float) -> tuple[EnergySample, ...]:
        """The duty and currents replies received at or before ``t_s``, oldest first (each
        handed over once)."""
        out: list[EnergySample] = []
        while self._energy and self._energy[0].t_s <= t_s:
            out.append(self._energy.popleft())
        return tuple(out)

    def reading_at(self, t_s: float) -> WheelReading | None:
        """The newest encoder reading received at or before ``t_s``."""
        for r in reversed(self._readings):
            if r.t_s <= t_s:
                return r
        return None

    def ready_at(self, t_s: float) -> bool:
        """Configured by a reply received at or before ``t_s`` (a tick decides only on what
        it could have known at its nominal time, so that a replay decides the same)."""
        return self.ready and self.ready_at_s <= t_s

    def silent_for(self, now_s: float) -> float:
        return math.inf if self.last_ok_s is None else now_s - self.last_ok_s

    def snapshot(self, now_s: float) -> dict[str, Any]:
        state = DeviceState.UP if self.ready else (
            DeviceState.DOWN if self.outage.down else DeviceState.STARTING)
        return {"connected": self.ready, "state": state.value, "firmware": self.firmware,
                "last_ok_age_s": None if self.last_ok_s is None else now_s - self.last_ok_s,
                "errors": self.errors, "last_error": self.last_error, "connects": self.connects}

    # ---- the task -------------------------------------------------------------------------

    async def run(self) -> None:
        from drivers.roboclaw import RoboclawError, RoboclawPortLost
        from drivers.roboclaw.deadline import ReusableDeadline

        self._wake_deadline = ReusableDeadline()
        loop = self._loop = asyncio.get_running_loop()
        opened = False
        while True:
            self.heartbeat_s = loop.time()
            try:
                if not opened:
                    await self.client.open()
                    opened = True
                elif not self.ready and not self.client.is_open:
                    await self.client.reconnect()
                if not self.ready:
                    await self._configure()
                if self._finish:
                    await self.client.stop()
                    return
                await self._wake_or_timeout()
                await self._cycle()
            except RoboclawPortLost as exc:
                if self._finish:
                    return
                self._error(exc, lost=True)
                await asyncio.sleep(RECONNECT_DELAY_S)
            except RoboclawError as exc:
                self._error(exc, lost=False)
                if self._finish:
                    return
                if self.ready and self.silent_for(loop.time()) > self.device_timeout_s:
                    log.warning("%s: silent for %.2f s; will reconfigure when it answers",
                                self.name, self.silent_for(loop.time()))
                    self.ready = False
                    self.ready_at_s = math.inf

    async def _wake_or_timeout(self) -> None:
        """Wait for the next set-point, but never longer than half the serial timeout (the
        controller must keep hearing from us while the control loop starts up). One timer
        serves every cycle's wait (:class:`~drivers.roboclaw.deadline.ReusableDeadline`): the
        set-point comes every tick, long before it, and a timer armed and cancelled per cycle
        is loop work at every tick (a replay's share of it counts)."""
        deadline = self._wake_deadline
        assert deadline is not None
        try:
            async with deadline.after(self.cfg.serial_timeout_s / 2):
                await self._wake.wait()
        except TimeoutError:
            pass
        self._wake.clear()

    def _error(self, exc: Exception, lost: bool) -> None:
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"
        if not self.ready:
            self.outage.failed(str(exc), asyncio.get_running_loop().time())
        if lost and self.ready:
            log.warning("%s: port lost (%s); reconnecting", self.name, exc)
        if lost:
            self.ready = False
            self.ready_at_s = math.inf

    async def _configure(self) -> None:
        """Everything that must happen before a connected controller may move a motor."""
        loop = asyncio.get_running_loop()
        c = self.client
        await c.set_serial_timeout(self.cfg.serial_timeout_s)
        self.serial_timeout_set_s = await c.read_serial_timeout()
        await c.stop()
        self.firmware = await c.read_firmware()
        self.battery_v = await c.read_main_battery_v()
        self.battery_t_s = self._rx_time(loop)
        self.status = await c.read_status()
        self.status_t_s = self._rx_time(loop)
        enc = await c.read_encoders()
        self._raw_prev = None
        self._accumulate(enc.m1_counts, enc.m2_counts, self._rx_time(loop))
        self.last_ok_s = self.ready_at_s = self._rx_time(loop)
        self.ready = True
        self.connects += 1
        self.outage.recovered(self.ready_at_s)
        self._status_countdown = 4 * self._status_every
        log.info("%s: %s, serial timeout %.1f s, battery %.2f V, status 0x%08x", self.name,
                 self.firmware, self.serial_timeout_set_s, self.battery_v, self.status.raw)
        if self.on_configured is not None:
            self.on_configured(self)

    def _rx_time(self, loop: asyncio.AbstractEventLoop) -> float:
        """When the reply's last bytes were read: exactly what a capture records and a
        replay reproduces (a later ``loop.time()`` would not be)."""
        t = self.client.transport.last_rx_t_s
        return loop.time() if t is None else t

    def _accumulate(self, m1: int, m2: int, t_s: float) -> None:
        left, right = self.mixer.wheel_counts(self.cfg, m1, m2)
        if self._raw_prev is None:
            self._raw_prev = (left, right)
        dl = _wrap32(left - self._raw_prev[0])
        dr = _wrap32(right - self._raw_prev[1])
        self._raw_prev = (left, right)
        self._cont = (self._cont[0] + dl, self._cont[1] + dr)
        self._readings.append(WheelReading(t_s, *self._cont))

    async def _cycle(self) -> None:
        loop = self._loop or asyncio.get_running_loop()  # run()'s, or a test's own call
        c = self.client
        await c.write_due()  # a replay: the cut and the set-point as when the recording wrote
        if self._cut:
            seq = self._cut_seq
            await c.stop()
            self._stopped_seq = seq
            self._stop_acked.set()
        else:
            await c.set_speeds(*self._setpoint, accel_qpps2=self.mixer.accel_qpps2())
        if not self._cut and self._setpoint != (0, 0):
            self._hot = self._hot_for
        enc = await c.read_encoders()
        now = self._rx_time(loop)
        self._accumulate(enc.m1_counts, enc.m2_counts, now)
        self.last_ok_s = now
        self.cycles += 1
        if self._hot > 0:
            self._hot -= 1
            if self.cycles % self.energy_every == 0:
                await self._read_energy()
        self._status_countdown -= 1
        if self._status_countdown <= 0:
            self._status_countdown = self._status_every
            turn, self._status_turn = self._status_turn, (self._status_turn + 1) % 4
            if turn == 0:
                self.status = await c.read_status()
                self.status_t_s = self._rx_time(loop)
            elif turn == 1:
                self.battery_v = await c.read_main_battery_v()
                self.battery_t_s = self._rx_time(loop)
            elif turn == 2:
                if self._hot == 0:
                    await self._read_energy()
            else:
                self.temperature_c = await c.read_temperature_c()


    async def _read_energy(self) -> None:
        """Duty, then currents (the meter's sample instant takes the duty read just before)."""
        loop = self._loop or asyncio.get_running_loop()  # run()'s, or a test's own call
        pwm = await self.client.read_pwms()
        self._energy.append(EnergySample(self._rx_time(loop), SampleKind.DUTY,
                                         round(pwm.m1_fraction * 32767),
                                         round(pwm.m2_fraction * 32767)))
        cur = await self.client.read_currents()
        self.currents_a = (cur.m1_a, cur.m2_a)
        self._energy.append(EnergySample(self._rx_time(loop), SampleKind.CURRENTS,
                                         round(cur.m1_a * 100), round(cur.m2_a * 100)))


def hedgehog_firmware(code: int, timestamp_kind: str) -> str:
    """What the stream says of the hedgehog's firmware. The reader never writes to the device
    (a request pauses its streaming for 5 s), so the version itself is never read; the
    position frames' format bounds it (docs/marvelmind.md)."""
    if code == 0x0081:
        return "7.200 or later (real-time position 0x0081, Unix ms timestamps)"
    if timestamp_kind == "local_ms":
        return f"5.20 or later (position 0x{code:04x}, ms timestamps)"
    return f"before 5.20 (position 0x{code:04x}, 1/64 s timestamps)"


class HedgehogDevice:
    MAX_QUEUE = 1024

    def __init__(self, cfg: HedgehogConfig, reader: MarvelmindReader,
                 beacon_aligner: DeviceClockAligner, imu_aligner: DeviceClockAligner,
                 use_heading: bool = False) -> None:
        self.cfg = cfg
        self.use_heading = use_heading
        self.reader = reader
        self.beacon_aligner = beacon_aligner
        self.imu_aligner = imu_aligner
        self.queue: deque[Measurement] = deque(maxlen=self.MAX_QUEUE)
        self.last_fix_rx_s: float | None = None
        self.fixes = 0
        self.invalid_fixes = 0
        self.imu_samples = 0
        self.alive = False
        self.outage = Outage("hedgehog", cfg.path)
        self.firmware: str | None = None

    async def run(self) -> None:
        from drivers.marvelmind import FusedImu, HedgehogPosition, RawImu

        self._types = (HedgehogPosition, RawImu, FusedImu)
        self.reader.on_error = self._on_port_error
        self.alive = True
        try:
            await self.reader.run(self._on_frame)
        finally:
            self.alive = False

    def _on_port_error(self, reason: str) -> None:
        self.outage.failed(reason, asyncio.get_running_loop().time())

    def _on_frame(self, frame: Frame, rx_t_s: float) -> None:
        """``rx_t_s`` is the reader's hand-over of the transport's stamp of the read that
        completed the frame: what a capture records and a replay reproduces exactly."""
        if self.outage.down:
            self.outage.recovered(rx_t_s)
        position_type, raw_imu_type, fused_imu_type = self._types
        if isinstance(frame, position_type):
            if frame.relayed:
                return
            if self.firmware is None:
                self.firmware = hedgehog_firmware(frame.code, frame.timestamp_kind.value)
            if not frame.position_valid:
                self.invalid_fixes += 1
                return
            t = self.beacon_aligner.to_host(frame.device_time_s, rx_t_s)
            m = BeaconFix(t, frame.x_m, frame.y_m, rx_t_s)
            self.fixes += 1
            self.last_fix_rx_s = rx_t_s
            self.queue.append(m)
        elif isinstance(frame, raw_imu_type):
            t = self.imu_aligner.to_host(frame.device_time_s, rx_t_s)
            self.imu_samples += 1
            self.queue.append(ImuRate(t, frame.gyro_z_rad_s, frame.device_time_s, rx_t_s))
        elif self.use_heading and isinstance(frame, fused_imu_type):
            t = self.imu_aligner.to_host(frame.device_time_s, rx_t_s)
            self.queue.append(ImuHeading(t, frame.yaw_rad, frame.device_time_s, rx_t_s))

    def take(self, t_s: float) -> list[Measurement]:
        """The queued measurements taken *and received* at or before ``t_s``, oldest first
        (so a replay, whose ticks are never late, uses exactly the same ones)."""
        ready = [m for m in self.queue if m.t_s <= t_s and m.rx_t_s <= t_s]
        if ready:
            keep = [m for m in self.queue if not (m.t_s <= t_s and m.rx_t_s <= t_s)]
            self.queue.clear()
            self.queue.extend(keep)
            ready.sort(key=lambda m: m.t_s)
        return ready

    def snapshot(self, now_s: float) -> dict[str, Any]:
        connected = self.reader.connected
        state = DeviceState.DOWN if self.outage.down else (
            DeviceState.UP if connected else DeviceState.STARTING)
        return {"connected": connected, "state": state.value, "firmware": self.firmware,
                "last_error": self.reader.last_error,
                "last_ok_age_s": None if self.last_fix_rx_s is None
                else now_s - self.last_fix_rx_s,
                "fixes": self.fixes, "invalid_fixes": self.invalid_fixes,
                "imu_samples": self.imu_samples, "counters": dict(self.reader.stats)}
