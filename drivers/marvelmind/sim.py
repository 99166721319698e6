"""A simulated Marvelmind hedgehog that streams real frames on a pseudo-terminal.

It reuses the codec, so a client cannot tell it from a beacon on USB. What it models, and why:

* **Its own clock.** Timestamps follow the device's clock — ``clock_offset_s`` since "wake-up"
  plus a drift of ``clock_drift_ppm`` against the host's loop time — never the host clock, so an
  estimator must align them. The real-time codes (0x0081/0x0083/0x0085) count Unix ms from
  ``unix_start_ms`` on the same drifting clock. :meth:`HedgehogSim.device_time_s` is the truth.
* **Latency.** A fix describes the pose at its measurement time and is sent ``latency_s``
  later (its ``latency_ms`` field says so), like the ~60 ms of a real beacon at 16 Hz.
* **Rates.** Positions at ``position_rate_hz`` with ±``jitter_s``; raw and fused IMU at
  ``imu_rate_hz`` (sent at once); the stationary-beacon map every ``beacon_period_s``.
* **Faults.** Gaussian noise of ``noise_m`` (1σ per axis); ``dropout`` outages
  (:class:`Outage`: fixes flagged "coordinates unavailable", or nothing at all when ``silent``);
  single failed fixes (``fail_rate``); multipath outliers (``outlier_rate``, a jump of
  ``outlier_range_m`` in a random horizontal direction); garbage bursts between frames
  (``garbage_rate_hz``), half of them starting with a false ``FF 47`` header.
* **Shadows.** Where ``shadowed(truth)`` says the ultrasound is blocked (a duct or tray between
  the hedgehog and the stationary beacons), each fix is lost with probability
  ``shadow_drop_rate``: flagged "coordinates unavailable" like an outage (counted in
  ``shadowed_fixes``), so an estimator sees patchy coverage where a ceiling hides the beacons.
* **The 5 s pause.** Any byte the host sends pauses streaming for 5 s, as on USB
  (``pause_on_request``).
* **The plant's hook.** ``pose_source(t)`` gives the true pose and motion at loop time ``t``;
  without it the hedgehog stands still at the origin.

Time comes from the event loop only, so a scaled clock speeds the whole stream up. When nobody
reads the pty (its ~20 KB buffer is full) or it is unplugged, frames are dropped and counted:
the simulator never blocks and never queues without bound.
"""

from __future__ import annotations

import argparse
import asyncio
import heapq
import math
import random
import signal
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from drivers.marvelmind._cli import OneLineErrorParser
from drivers.marvelmind.codec import (
    G_M_S2,
    GYRO_RAD_S_PER_LSB,
    BeaconPositions,
    Code,
    Distance,
    Frame,
    FusedImu,
    HedgehogPosition,
    PositionFlags,
    Quality,
    RawDistances,
    RawImu,
    StationaryBeacon,
    Telemetry,
    encode,
)
from drivers.transport import PortLost, PtyDevice, Transport

REQUEST_PAUSE_S = 5.0
#: what the raw IMU can report (its int16 fields); a real sensor saturates, so does the twin's
ACC_RANGE_M_S2 = 32.0 * G_M_S2
GYRO_RANGE_RAD_S = 32000 * GYRO_RAD_S_PER_LSB
#: the fused frame carries accelerations in mm/s² as int16
FUSED_ACC_RANGE_M_S2 = 32.767


def _saturate(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))
STALL_BACKOFF_S = 0.25


@dataclass(frozen=True)
class TruePose:
    """The true state of the hedgehog at one instant: world-frame position, velocity and
    acceleration, heading (counter-clockwise from X) and yaw rate."""

    x_m: float
    y_m: float
    z_m: float = 0.0
    yaw_rad: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    ax_m_s2: float = 0.0
    ay_m_s2: float = 0.0


@dataclass(frozen=True)
class Outage:
    """No usable fix from ``start_s`` (seconds after :meth:`HedgehogSim.serve` starts) for
    ``duration_s``; ``silent``: no position frame at all instead of "coordinates unavailable"."""

    start_s: float
    duration_s: float
    silent: bool = False

    def covers(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s


DEFAULT_BEACONS = (
    StationaryBeacon(1, 0.0, 0.0, 2.0),
    StationaryBeacon(2, 4.0, 0.0, 2.0),
    StationaryBeacon(3, 4.0, 2.0, 2.0),
    StationaryBeacon(4, 0.0, 2.0, 2.0),
)

PoseSource = Callable[[float], TruePose]
ShadowTest = Callable[[TruePose], bool]
FixObserver = Callable[[float, TruePose, HedgehogPosition], None]


def _still(_t: float) -> TruePose:
    return TruePose(0.0, 0.0, 0.0)


class HedgehogSim:
    """Serves a simulated hedgehog on ``device`` (see the module docstring)."""

    def __init__(
        self,
        device: Transport,
        *,
        position_rate_hz: float = 16.0,
        imu_rate_hz: float = 100.0,
        noise_m: float = 0.02,
        latency_s: float = 0.06,
        dropout: Sequence[Outage] = (),
        fail_rate: float = 0.0,
        outlier_rate: float = 0.0,
        outlier_range_m: tuple[float, float] = (0.5, 2.0),
        position_code: int = Code.POSITION_MM,
        pose_source: PoseSource | None = None,
        seed: int = 0,
        address: int = 7,
        jitter_s: float = 0.004,
        clock_offset_s: float = 86.5,
        clock_drift_ppm: float = 40.0,
        unix_start_ms: int = 1_700_000_000_000,
        raw_imu: bool = True,
        fused_imu: bool = True,
        acc_noise_m_s2: float = 0.02,
        gyro_noise_rad_s: float = 0.002,
        gyro_bias_rad_s: float = 0.0,
        beacons: Sequence[StationaryBeacon] = DEFAULT_BEACONS,
        beacon_period_s: float = 10.0,
        extras: bool = False,
        garbage_rate_hz: float = 0.0,
        garbage_bytes: tuple[int, int] = (8, 64),
        pause_on_request: bool = True,
        write_timeout_s: float = 0.02,
        on_fix: FixObserver | None = None,
        shadowed: ShadowTest | None = None,
        shadow_drop_rate: float = 0.8,
    ) -> None:
        if position_code not in (Code.POSITION_CM, Code.POSITION_MM, Code.POSITION_RT):
            raise ValueError(f"position_code must be 0x0001, 0x0011 or 0x0081, "
                             f"got 0x{position_code:04x}")
        if not 0.0 < position_rate_hz <= 100.0:
            raise ValueError(f"position_rate_hz must be in (0, 100], got {position_rate_hz}")
        if not 0.0 <= imu_rate_hz <= 1000.0:
            raise ValueError(f"imu_rate_hz must be in [0, 1000], got {imu_rate_hz}")
        if noise_m < 0 or latency_s < 0 or jitter_s < 0:
            raise ValueError("noise_m, latency_s and jitter_s must be >= 0")
        for name, rate in (("fail_rate", fail_rate), ("outlier_rate", outlier_rate),
                           ("shadow_drop_rate", shadow_drop_rate)):
            if not 0.0 <= rate <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {rate}")
        self.device = device
        self.position_rate_hz = position_rate_hz
        self.imu_rate_hz = imu_rate_hz
        self.noise_m = noise_m
        self.latency_s = latency_s
        self.dropout = tuple(dropout)
        self.fail_rate = fail_rate
        self.outlier_rate = outlier_rate
        self.outlier_range_m = outlier_range_m
        self.position_code = int(position_code)
        self.pose_source = pose_source or _still
        self.address = address
        self.jitter_s = jitter_s
        self.clock_offset_s = clock_offset_s
        self.clock_drift_ppm = clock_drift_ppm
        self.unix_start_ms = unix_start_ms
        self.raw_imu = raw_imu
        self.fused_imu = fused_imu
        self.acc_noise_m_s2 = acc_noise_m_s2
        self.gyro_noise_rad_s = gyro_noise_rad_s
        self.gyro_bias_rad_s = gyro_bias_rad_s
        self.beacons = tuple(beacons)
        self.beacon_period_s = beacon_period_s
        self.extras = extras
        self.garbage_rate_hz = garbage_rate_hz
        self.garbage_bytes = garbage_bytes
        self.pause_on_request = pause_on_request
        self.write_timeout_s = write_timeout_s
        self.on_fix = on_fix
        self.shadowed = shadowed
        self.shadow_drop_rate = shadow_drop_rate
        self._rng = random.Random(seed)
        self._t0: float | None = None
        self._paused_until = -math.inf
        self._stalled_until = -math.inf
        self._events: list[tuple[float, int, str, Any]] = []
        self._seq = 0
        self.counters = dict(frames_sent=0, positions_sent=0, imu_sent=0, failed_fixes=0,
                             outliers=0, garbage_bytes=0, dropped_frames=0, request_pauses=0,
                             stalls=0, shadowed_fixes=0)

    @property
    def realtime(self) -> bool:
        return self.position_code == Code.POSITION_RT

    @property
    def stats(self) -> dict[str, int]:
        return dict(self.counters)

    def device_time_s(self, loop_t: float) -> float:
        """The device clock (seconds since its wake-up) at loop time ``loop_t``."""
        if self._t0 is None:
            raise RuntimeError("the simulator has not started")
        return self.clock_offset_s + (loop_t - self._t0) * (1.0 + self.clock_drift_ppm * 1e-6)

    def host_time_s(self, device_time_s: float) -> float:
        """The loop time at which the device clock read ``device_time_s`` (ground truth)."""
        if self._t0 is None:
            raise RuntimeError("the simulator has not started")
        return self._t0 + (device_time_s - self.clock_offset_s) / (
            1.0 + self.clock_drift_ppm * 1e-6)

    def _stamp(self, loop_t: float, *, ticks: bool = False) -> int:
        dev = self.device_time_s(loop_t)
        if self.realtime:
            return self.unix_start_ms + round((dev - self.clock_offset_s) * 1000.0)
        return int(dev * 64.0) & 0xFFFFFFFF if ticks else int(dev * 1000.0) & 0xFFFFFFFF

    def _push(self, t: float, kind: str, arg: Any = None) -> None:
        self._seq += 1
        heapq.heappush(self._events, (t, self._seq, kind, arg))

    async def serve(self) -> None:
        """Stream until cancelled. Serving again restarts the device clock and the schedule."""
        loop = asyncio.get_running_loop()
        self._t0 = t0 = loop.time()
        self._events.clear()
        self._push(t0, "fix")
        if self.imu_rate_hz > 0 and (self.raw_imu or self.fused_imu):
            self._push(t0, "imu")
        if self.beacons and self.beacon_period_s > 0:
            self._push(t0 + 0.5, "beacons")
        if self.garbage_rate_hz > 0:
            self._push(t0 + self._rng.expovariate(self.garbage_rate_hz), "garbage")
        while True:
            t, _, kind, arg = heapq.heappop(self._events)
            delay = t - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            await getattr(self, f"_on_{kind}")(t, arg)

    async def _on_fix(self, t: float, _arg: Any) -> None:
        period = 1.0 / self.position_rate_hz
        self._push(t + period + self._rng.uniform(-self.jitter_s, self.jitter_s), "fix")
        truth = self.pose_source(t)
        since_start = t - (t if self._t0 is None else self._t0)
        outage = next((o for o in self.dropout if o.covers(since_start)), None)
        if outage is not None and outage.silent:
            return
        flags = 0 if self.position_code == Code.POSITION_CM else PositionFlags.TIMESTAMP_MS
        x, y, z = truth.x_m, truth.y_m, truth.z_m
        shadow = (self.shadowed is not None and self.shadowed(truth)
                  and self._rng.random() < self.shadow_drop_rate)
        if shadow:
            self.counters["shadowed_fixes"] += 1
        if shadow or outage is not None or self._rng.random() < self.fail_rate:
            flags |= PositionFlags.COORDS_UNAVAILABLE
            x = y = z = 0.0
            self.counters["failed_fixes"] += 1
        else:
            g = self._rng.gauss
            x, y, z = x + g(0, self.noise_m), y + g(0, self.noise_m), z + g(0, self.noise_m)
            if self._rng.random() < self.outlier_rate:
                r = self._rng.uniform(*self.outlier_range_m)
                a = self._rng.uniform(-math.pi, math.pi)
                x, y = x + r * math.cos(a), y + r * math.sin(a)
                self.counters["outliers"] += 1
        res = 100 if self.position_code == Code.POSITION_CM else 1000
        frame = HedgehogPosition(
            self.position_code, self._stamp(t, ticks=self.position_code == Code.POSITION_CM),
            round(x * res) / res, round(y * res) / res, round(z * res) / res, int(flags),
            self.address, 0x2000, round(self.latency_s * 1000))
        if self.on_fix is not None:
            self.on_fix(t, truth, frame)
        frames: list[Frame] = [frame]
        if self.extras:
            frames += self._extras(t, truth)
        self._push(t + self.latency_s, "send", frames)

    def _extras(self, t: float, truth: TruePose) -> list[Frame]:
        slots = []
        for b in self.beacons[:4]:
            d = math.dist((truth.x_m, truth.y_m, truth.z_m), (b.x_m, b.y_m, b.z_m))
            slots.append(Distance(b.address, max(0.0, d + self._rng.gauss(0, self.noise_m))))
        slots += [Distance(0, 0.0)] * (4 - len(slots))
        code = Code.DISTANCES_RT if self.realtime else Code.DISTANCES
        return [
            RawDistances(code, self.address, tuple(slots), self._stamp(t),  # type: ignore[arg-type]
                         round(self.latency_s * 1000)),
            Telemetry(3.95, -55, self.address),
            Quality(self.address, 95, 0),
        ]

    async def _on_imu(self, t: float, _arg: Any) -> None:
        self._push(t + 1.0 / self.imu_rate_hz, "imu")
        p = self.pose_source(t)
        g = self._rng.gauss
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        stamp = self._stamp(t)
        frames: list[Frame] = []
        if self.raw_imu:
            acc_n = self.acc_noise_m_s2
            ax_b = _saturate(c * p.ax_m_s2 + s * p.ay_m_s2 + g(0, acc_n), ACC_RANGE_M_S2)
            ay_b = _saturate(-s * p.ax_m_s2 + c * p.ay_m_s2 + g(0, acc_n), ACC_RANGE_M_S2)
            frames.append(RawImu(
                Code.RAW_IMU_RT if self.realtime else Code.RAW_IMU,
                ax_b, ay_b, G_M_S2 + g(0, acc_n),
                g(0, self.gyro_noise_rad_s), g(0, self.gyro_noise_rad_s),
                _saturate(p.yaw_rate_rad_s + self.gyro_bias_rad_s
                          + g(0, self.gyro_noise_rad_s), GYRO_RANGE_RAD_S),
                0.2 * c, -0.2 * s, -0.4, self.address, stamp, 0))
        if self.fused_imu:
            n = self.noise_m / 2
            frames.append(FusedImu(
                Code.FUSED_IMU_RT if self.realtime else Code.FUSED_IMU,
                p.x_m + g(0, n), p.y_m + g(0, n), p.z_m + g(0, n),
                math.cos(p.yaw_rad / 2), 0.0, 0.0, math.sin(p.yaw_rad / 2),
                p.vx_m_s, p.vy_m_s, 0.0, _saturate(p.ax_m_s2, FUSED_ACC_RANGE_M_S2),
                _saturate(p.ay_m_s2, FUSED_ACC_RANGE_M_S2), 0.0, self.address, stamp, 0))
        self.counters["imu_sent"] += len(frames)
        await self._send(frames)

    async def _on_beacons(self, t: float, _arg: Any) -> None:
        self._push(t + self.beacon_period_s, "beacons")
        code = Code.BEACONS_CM if self.position_code == Code.POSITION_CM else Code.BEACONS_MM
        await self._send([BeaconPositions(code, self.beacons)])

    async def _on_send(self, _t: float, frames: list[Frame]) -> None:
        if await self._send(frames):
            self.counters["positions_sent"] += 1

    async def _on_garbage(self, t: float, _arg: Any) -> None:
        self._push(t + self._rng.expovariate(self.garbage_rate_hz), "garbage")
        n = self._rng.randint(*self.garbage_bytes)
        junk = bytearray(self._rng.randbytes(n))
        if self._rng.random() < 0.5 and n >= 5:
            junk[:5] = bytes((0xFF, 0x47, 0x11, 0x00, 0x16))
        if await self._write(bytes(junk)):
            self.counters["garbage_bytes"] += n

    async def _send(self, frames: list[Frame]) -> bool:
        loop_t = asyncio.get_running_loop().time()
        if self.pause_on_request and self.device.is_open and self.device.discard_input():
            self._paused_until = loop_t + REQUEST_PAUSE_S
            self.counters["request_pauses"] += 1
        if loop_t < self._paused_until:
            self.counters["dropped_frames"] += len(frames)
            return False
        if await self._write(b"".join(encode(f) for f in frames)):
            self.counters["frames_sent"] += len(frames)
            return True
        self.counters["dropped_frames"] += len(frames)
        return False

    async def _write(self, data: bytes) -> bool:
        """Write or drop: a full pty (nobody reading) costs one short timeout per backoff."""
        now = asyncio.get_running_loop().time()
        if not self.device.is_open or now < self._stalled_until:
            return False
        try:
            async with asyncio.timeout(self.write_timeout_s):
                await self.device.write(data)
        except TimeoutError:
            self._stalled_until = now + STALL_BACKOFF_S
            self.counters["stalls"] += 1
            return False
        except PortLost:
            return False
        return True


def _outage(text: str) -> Outage:
    try:
        start, duration = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected START:DURATION in seconds, got {text!r}") from None
    return Outage(start, duration)


def _code(text: str) -> int:
    value = int(text, 0)
    if value not in (0x0001, 0x0011, 0x0081):
        raise argparse.ArgumentTypeError("must be 0x0001, 0x0011 or 0x0081")
    return value


def _number(lo: float, hi: float, *, lo_open: bool = False) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not ((lo < value) if lo_open else (lo <= value)) or not value <= hi:
            bracket = "(" if lo_open else "["
            raise argparse.ArgumentTypeError(f"must be in {bracket}{lo:g}, {hi:g}], got {text}")
        return value

    return parse


def build_arg_parser() -> argparse.ArgumentParser:
    ap = OneLineErrorParser(
        prog="python -m drivers.marvelmind.sim",
        description="Serve a simulated Marvelmind hedgehog on a pty; prints its path first.")
    ap.add_argument("--rate", type=_number(0, 100, lo_open=True), default=16.0,
                    help="position rate, Hz (default 16)")
    ap.add_argument("--imu-rate", type=_number(0, 1000), default=100.0,
                    help="IMU rate, Hz; 0 = off")
    ap.add_argument("--noise", type=_number(0, 10), default=0.02, help="position noise 1σ, m")
    ap.add_argument("--latency", type=_number(0, 10), default=0.06, help="fix latency, s")
    ap.add_argument("--code", type=_code, default=0x0011,
                    help="position code: 0x0001 (legacy cm), 0x0011 (mm), 0x0081 (FW ≥ 7.200)")
    ap.add_argument("--link", help="stable symlink to the pty (like a udev name)")
    ap.add_argument("--x", type=float, default=0.0, help="fixed true x, m")
    ap.add_argument("--y", type=float, default=0.0, help="fixed true y, m")
    ap.add_argument("--outage", type=_outage, action="append", default=[],
                    metavar="START:DURATION", help="a positioning outage (repeatable)")
    ap.add_argument("--fail-rate", type=_number(0, 1), default=0.0, help="fraction of failed fixes")
    ap.add_argument("--outlier-rate", type=_number(0, 1), default=0.0, help="fraction of outliers")
    ap.add_argument("--garbage-rate", type=_number(0, 1000), default=0.0,
                    help="garbage bursts per s")
    ap.add_argument("--extras", action="store_true", help="also send 0x0004/0x0006/0x0007")
    ap.add_argument("--seed", type=int, default=0)
    return ap


async def _main(args: argparse.Namespace) -> None:
    device = PtyDevice("hedgehog-sim", link=args.link)
    await device.open()
    pose = TruePose(args.x, args.y, 0.0)
    try:
        sim = HedgehogSim(device, position_rate_hz=args.rate, imu_rate_hz=args.imu_rate,
                          noise_m=args.noise, latency_s=args.latency, position_code=args.code,
                          dropout=args.outage, fail_rate=args.fail_rate,
                          outlier_rate=args.outlier_rate, garbage_rate_hz=args.garbage_rate,
                          extras=args.extras, seed=args.seed, pose_source=lambda _t: pose)
    except ValueError as exc:
        await device.close()
        raise SystemExit(f"error: {exc}") from None
    print(device.path, flush=True)
    task = asyncio.current_task()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, task.cancel)  # type: ignore[union-attr]
    try:
        await sim.serve()
    except asyncio.CancelledError:
        pass
    finally:
        await device.close()


def main(argv: list[str] | None = None) -> int:
    args = build_arg_parser().parse_args(argv)
    asyncio.run(_main(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
