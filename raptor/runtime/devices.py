"""Device tasks: the one owner of each device, between its driver and the control loop.

The control loop never awaits a device. It reads each task's latest values and hands it the
next set-point; the task does the I/O:

* :class:`RoboclawDevice` — on every (re)connection, *before anything may move*: set the serial
  timeout (command 14, so the controller stops its motors by itself if we stall), read the
  firmware, the main battery and the status word. Then one cycle per control tick: send the
  set-point (or ``stop`` when the motors are cut), read both encoders, and every
  ``status_period_s`` one of status / battery / currents / temperature in turn. A driver error
  is counted and retried next cycle; a lost port is reopened (and reconfigured) until it comes
  back. ``heartbeat_s`` moves with every cycle *attempt*, so a controller that does not answer
  still shows a live task — only a task that hangs stops it (that is what the systemd watchdog
  is for). Encoder counts are kept continuous across reconnections (a power-cycled controller
  restarts from 0; the estimator sees no jump).
* :class:`HedgehogDevice` — runs the Marvelmind reader; position and IMU frames become
  measurements stamped in host time (device timestamps through a clock aligner), queued until
  the control loop takes those stamped at or before its tick.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from raptor.config import HedgehogConfig, RoboclawConfig
from raptor.runtime.mixing import Mixer

log = logging.getLogger("raptor.runtime.devices")

RECONNECT_DELAY_S = 0.25


@dataclass(frozen=True)
class WheelReading:
    """Forward-positive continuous counts (left, right) of one controller, read at ``t_s``."""

    t_s: float
    left_counts: int
    right_counts: int


class RoboclawDevice:
    def __init__(self, cfg: RoboclawConfig, client: Any, mixer: Mixer, status_period_s: float,
                 device_timeout_s: float) -> None:
        self.cfg = cfg
        self.device_timeout_s = device_timeout_s
        self.name = cfg.name
        self.client = client
        self.mixer = mixer
        self.status_period_s = status_period_s
        self.ready = False
        self.configured_once = False
        self.firmware: str | None = None
        self.battery_v: float | None = None
        self.battery_t_s: float | None = None
        self.currents_a: tuple[float, float] | None = None
        self.temperature_c: float | None = None
        self.status: Any = None
        self.last_ok_s: float | None = None
        self.heartbeat_s: float | None = None
        self.latest: WheelReading | None = None
        self.errors = 0
        self.last_error = ""
        self.cycles = 0
        self.connects = 0
        self.serial_timeout_set_s: float | None = None
        self._setpoint: tuple[int, int] = (0, 0)
        self._cut = True
        self._wake = asyncio.Event()
        self._offset = (0, 0)
        self._raw_prev: tuple[int, int] | None = None
        self._cont = (0, 0)
        self._next_status_s = -math.inf
        self._status_turn = 0

    # ---- the control loop's side (never blocks) -------------------------------------------

    def command(self, m1_qpps: int, m2_qpps: int) -> None:
        self._setpoint, self._cut = (m1_qpps, m2_qpps), False
        self._wake.set()

    def cut(self) -> None:
        """Stop both motors at the next transaction (an e-stop does not wait for a tick)."""
        self._setpoint, self._cut = (0, 0), True
        self._wake.set()

    def silent_for(self, now_s: float) -> float:
        return math.inf if self.last_ok_s is None else now_s - self.last_ok_s

    def snapshot(self, now_s: float) -> dict[str, Any]:
        return {"connected": self.ready, "firmware": self.firmware,
                "last_ok_age_s": None if self.last_ok_s is None else now_s - self.last_ok_s,
                "errors": self.errors, "last_error": self.last_error, "connects": self.connects}

    # ---- the task -------------------------------------------------------------------------

    async def run(self) -> None:
        from drivers.roboclaw import RoboclawError, RoboclawPortLost

        loop = asyncio.get_running_loop()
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
                await self._wake_or_timeout()
                await self._cycle()
            except RoboclawPortLost as exc:
                self._error(exc, lost=True)
                await asyncio.sleep(RECONNECT_DELAY_S)
            except RoboclawError as exc:
                self._error(exc, lost=False)
                if self.ready and self.silent_for(loop.time()) > self.device_timeout_s:
                    log.warning("%s: silent for %.2f s; will reconfigure when it answers",
                                self.name, self.silent_for(loop.time()))
                    self.ready = False

    async def _wake_or_timeout(self) -> None:
        """Wait for the next set-point, but never longer than half the serial timeout (the
        controller must keep hearing from us while the control loop starts up)."""
        try:
            async with asyncio.timeout(self.cfg.serial_timeout_s / 2):
                await self._wake.wait()
        except TimeoutError:
            pass
        self._wake.clear()

    def _error(self, exc: Exception, lost: bool) -> None:
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"
        if lost and self.ready:
            log.warning("%s: port lost (%s); reconnecting", self.name, exc)
        if lost:
            self.ready = False

    async def _configure(self) -> None:
        """Everything that must happen before a connected controller may move a motor."""
        loop = asyncio.get_running_loop()
        c = self.client
        await c.set_serial_timeout(self.cfg.serial_timeout_s)
        self.serial_timeout_set_s = await c.read_serial_timeout()
        await c.stop()
        self.firmware = await c.read_firmware()
        self.battery_v = await c.read_main_battery_v()
        self.battery_t_s = loop.time()
        self.status = await c.read_status()
        enc = await c.read_encoders()
        self._raw_prev = None
        self._accumulate(enc.m1_counts, enc.m2_counts, loop.time())
        self.last_ok_s = loop.time()
        self.ready = True
        self.connects += 1
        self._next_status_s = loop.time() + self.status_period_s
        log.info("%s: %s, serial timeout %.1f s, battery %.2f V, status 0x%08x", self.name,
                 self.firmware, self.serial_timeout_set_s, self.battery_v, self.status.raw)

    def _accumulate(self, m1: int, m2: int, t_s: float) -> None:
        left, right = self.mixer.wheel_counts(self.cfg, m1, m2)
        if self._raw_prev is None:
            self._raw_prev = (left, right)
        dl, dr = left - self._raw_prev[0], right - self._raw_prev[1]
        self._raw_prev = (left, right)
        self._cont = (self._cont[0] + dl, self._cont[1] + dr)
        self.latest = WheelReading(t_s, *self._cont)

    async def _cycle(self) -> None:
        loop = asyncio.get_running_loop()
        c = self.client
        if self._cut:
            await c.stop()
        else:
            await c.set_speeds(*self._setpoint, accel_qpps2=self.mixer.accel_qpps2())
        enc = await c.read_encoders()
        now = loop.time()
        self._accumulate(enc.m1_counts, enc.m2_counts, now)
        self.last_ok_s = now
        self.cycles += 1
        if now >= self._next_status_s:
            self._next_status_s = now + self.status_period_s / 4
            turn, self._status_turn = self._status_turn, (self._status_turn + 1) % 4
            if turn == 0:
                self.status = await c.read_status()
            elif turn == 1:
                self.battery_v = await c.read_main_battery_v()
                self.battery_t_s = loop.time()
            elif turn == 2:
                cur = await c.read_currents()
                self.currents_a = (cur.m1_a, cur.m2_a)
            else:
                self.temperature_c = await c.read_temperature_c()


@dataclass(frozen=True)
class Measurement:
    """A sensor value in host time: ``kind`` "beacon" (x_m, y_m) or "imu" (yaw rate)."""

    t_s: float
    kind: str
    values: tuple[float, ...]


class HedgehogDevice:
    MAX_QUEUE = 1024

    def __init__(self, cfg: HedgehogConfig, reader: Any, beacon_aligner: Any,
                 imu_aligner: Any) -> None:
        self.cfg = cfg
        self.reader = reader
        self.beacon_aligner = beacon_aligner
        self.imu_aligner = imu_aligner
        self.queue: deque[Measurement] = deque(maxlen=self.MAX_QUEUE)
        self.first_fix: Measurement | None = None
        self.last_fix_rx_s: float | None = None
        self.fixes = 0
        self.invalid_fixes = 0
        self.imu_samples = 0
        self.alive = False

    async def run(self) -> None:
        from drivers.marvelmind import HedgehogPosition, RawImu

        self._types = (HedgehogPosition, RawImu)
        self.alive = True
        try:
            await self.reader.run(self._on_frame)
        finally:
            self.alive = False

    def _on_frame(self, frame: Any, rx_t_s: float) -> None:
        position_type, raw_imu_type = self._types
        if isinstance(frame, position_type):
            if frame.relayed:
                return
            if not frame.position_valid:
                self.invalid_fixes += 1
                return
            t = self.beacon_aligner.to_host(frame.device_time_s, rx_t_s)
            m = Measurement(t, "beacon", (frame.x_m, frame.y_m))
            self.fixes += 1
            self.last_fix_rx_s = rx_t_s
            if self.first_fix is None:
                self.first_fix = m
            self.queue.append(m)
        elif isinstance(frame, raw_imu_type):
            t = self.imu_aligner.to_host(frame.device_time_s, rx_t_s)
            self.imu_samples += 1
            self.queue.append(Measurement(t, "imu", (frame.gyro_z_rad_s,)))

    def take(self, t_s: float) -> list[Measurement]:
        """The queued measurements stamped at or before ``t_s``, oldest first."""
        ready = [m for m in self.queue if m.t_s <= t_s]
        if ready:
            keep = [m for m in self.queue if m.t_s > t_s]
            self.queue.clear()
            self.queue.extend(keep)
            ready.sort(key=lambda m: m.t_s)
        return ready

    def beacon_age_s(self, now_s: float) -> float:
        return math.inf if self.last_fix_rx_s is None else now_s - self.last_fix_rx_s

    def snapshot(self, now_s: float) -> dict[str, Any]:
        return {"connected": bool(getattr(self.reader, "connected", self.alive)),
                "last_ok_age_s": None if self.last_fix_rx_s is None
                else now_s - self.last_fix_rx_s,
                "fixes": self.fixes, "invalid_fixes": self.invalid_fixes,
                "imu_samples": self.imu_samples, "counters": dict(self.reader.stats)}
