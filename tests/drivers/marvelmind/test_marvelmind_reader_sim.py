"""The reader against the simulated hedgehog over real pseudo-terminals."""

import asyncio
import math
import os
import signal
import statistics
import subprocess
import sys

import pytest

from drivers.marvelmind import (
    BeaconPositions,
    FusedImu,
    HedgehogPosition,
    RawDistances,
    RawImu,
    TimestampKind,
)
from drivers.marvelmind.reader import MarvelmindReader
from drivers.marvelmind.sim import HedgehogSim, Outage, TruePose
from drivers.transport import PtyDevice, SerialTransport
from raptor.clock import ClockSpec
from raptor.clock import run as run_on_clock


class Recorder:
    def __init__(self):
        self.frames = []

    def __call__(self, frame, rx_time_s):
        self.frames.append((frame, rx_time_s))

    def of(self, cls):
        return [(f, t) for f, t in self.frames if isinstance(f, cls)]


def circle(t: float) -> TruePose:
    w = 0.5
    return TruePose(2.0 + math.cos(w * t), 1.0 + math.sin(w * t), 0.3, w * t + math.pi / 2,
                    -w * math.sin(w * t), w * math.cos(w * t), w)


async def run_pair(duration_s, tmp_path, **sim_kwargs):
    """Serve a sim on a pty and read it for ``duration_s`` of loop time."""
    device = PtyDevice("hedgehog-sim", link=tmp_path / "hedgehog")
    await device.open()
    fixes = {}
    sim = HedgehogSim(device, on_fix=lambda t, truth, f: fixes.setdefault(f.timestamp_raw,
                                                                          (t, truth, f)),
                      **sim_kwargs)
    reader = MarvelmindReader(SerialTransport(device.path, 500000), reconnect_delay_s=0.05)
    rec = Recorder()
    async with asyncio.TaskGroup() as tg:
        reader_task = tg.create_task(reader.run(rec))
        await asyncio.sleep(0.05)
        sim_task = tg.create_task(sim.serve())
        await asyncio.sleep(duration_s)
        sim_task.cancel()
        started = sim.host_time_s(sim.clock_offset_s)
        sim.elapsed_s = asyncio.get_running_loop().time() - started  # for rate checks
        await asyncio.sleep(0.1)  # let the reader take what is still in the pty
        reader_task.cancel()
    await device.close()
    return sim, reader, rec, fixes


async def test_reader_gets_the_simulated_stream_with_latency_and_device_clock(tmp_path):
    sim, reader, rec, fixes = await run_pair(1.6, tmp_path, pose_source=circle, seed=1)
    positions = rec.of(HedgehogPosition)
    assert len(positions) == sim.stats["positions_sent"]
    assert abs(len(positions) - 16 * (sim.elapsed_s - 0.06)) <= 2
    assert abs(len(rec.of(RawImu)) - 100 * sim.elapsed_s) <= 3
    assert len(rec.of(FusedImu)) == len(rec.of(RawImu))
    assert len(rec.of(BeaconPositions)) == 1
    stats = reader.stats
    assert stats["crc_errors"] == 0 and stats["bytes_skipped"] == 0
    assert stats["frames"] == len(rec.frames) and stats["connected"] is False
    errs, lags = [], []
    for frame, rx_t in positions:
        t_meas, truth, sent = fixes[frame.timestamp_raw]
        assert frame == sent and frame.position_valid
        assert frame.timestamp_kind is TimestampKind.LOCAL_MS and frame.latency_ms == 60
        # timestamps follow the device's drifting clock, not the host's
        assert frame.device_time_s == pytest.approx(sim.device_time_s(t_meas), abs=1e-3)
        assert abs(frame.device_time_s - t_meas) > 1.0
        lags.append(rx_t - t_meas)
        errs += [frame.x_m - truth.x_m, frame.y_m - truth.y_m]
    assert min(lags) >= 0.06 - 1e-3 and statistics.median(lags) < 0.06 + 0.05
    assert 0.01 < statistics.pstdev(errs) < 0.035
    imu = [f for f, _ in rec.of(RawImu)]
    assert statistics.fmean(f.gyro_z_rad_s for f in imu) == pytest.approx(0.5, abs=0.01)
    assert statistics.fmean(f.acc_z_m_s2 for f in imu) == pytest.approx(9.80665, abs=0.02)
    for f, rx_t in rec.of(FusedImu):
        t_meas = sim.host_time_s(f.device_time_s)
        assert t_meas <= rx_t
        assert abs(math.remainder(f.yaw_rad - circle(t_meas).yaw_rad, math.tau)) < 0.005


async def test_reader_reconnects_after_unplug_and_replug(tmp_path):
    device = PtyDevice("hedgehog-sim", link=tmp_path / "hedgehog")
    await device.open()
    sim = HedgehogSim(device, imu_rate_hz=0, seed=2)
    reader = MarvelmindReader(SerialTransport(device.path), reconnect_delay_s=0.05)
    rec = Recorder()
    async with asyncio.TaskGroup() as tg:
        reader_task = tg.create_task(reader.run(rec))
        await asyncio.sleep(0.05)
        sim_task = tg.create_task(sim.serve())
        await asyncio.sleep(0.5)
        before = len(rec.of(HedgehogPosition))
        await device.unplug()
        await asyncio.sleep(0.3)
        assert not os.path.exists(device.path)
        during = len(rec.of(HedgehogPosition))
        await device.replug()
        await asyncio.sleep(0.6)
        after = len(rec.of(HedgehogPosition))
        sim_task.cancel()
        reader_task.cancel()
    await device.close()
    assert before >= 5 and after - during >= 5
    s = reader.stats
    assert s["port_lost"] == 1 and s["reconnects"] == 1 and s["open_failures"] >= 1
    assert s["crc_errors"] == 0
    assert sim.stats["dropped_frames"] >= 3


async def test_faults_outage_outliers_garbage_are_survived_and_counted(tmp_path):
    sim, reader, rec, fixes = await run_pair(
        2.0, tmp_path, imu_rate_hz=50, seed=3, outlier_rate=0.2, garbage_rate_hz=8,
        dropout=(Outage(0.5, 0.4), Outage(1.2, 0.3, silent=True)), fail_rate=0.05)
    positions = [f for f, _ in rec.of(HedgehogPosition)]
    assert len(positions) == sim.stats["positions_sent"]  # garbage never costs a good frame
    garbage = sim.stats["garbage_bytes"]
    assert garbage > 0 and reader.stats["bytes_skipped"] + reader.parser.pending_bytes == garbage
    assert reader.stats["frames"] == len(rec.frames)
    # a fix measured in the last latency_s before the stop was counted but never sent
    invalid = [f for f in positions if not f.position_valid]
    assert len(invalid) >= 5 and sim.stats["failed_fixes"] - len(invalid) in (0, 1, 2)
    jumps = [f for f in positions if f.position_valid and math.hypot(f.x_m, f.y_m) > 0.3]
    assert jumps and sim.stats["outliers"] - len(jumps) in (0, 1, 2)
    start = min(t for t, _, _ in fixes.values())
    since_start = [fixes[f.timestamp_raw][0] - start for f in positions]
    assert not any(1.2 <= t < 1.5 for t in since_start)  # the silent outage sent nothing
    in_outage = [f for f, t in zip(positions, since_start, strict=True) if 0.5 <= t < 0.9]
    assert len(in_outage) >= 5 and not any(f.position_valid for f in in_outage)


@pytest.mark.parametrize(("code", "kind"), [(0x0001, TimestampKind.LOCAL_TICKS_64),
                                            (0x0081, TimestampKind.UNIX_MS)])
async def test_firmware_modes(tmp_path, code, kind):
    sim, reader, rec, fixes = await run_pair(0.6, tmp_path, position_code=code, extras=True,
                                             imu_rate_hz=20, seed=4)
    positions = [f for f, _ in rec.of(HedgehogPosition)]
    assert positions and all(p.code == code and p.timestamp_kind is kind for p in positions)
    for p in positions:
        t_meas = fixes[p.timestamp_raw][0]
        expected = sim.device_time_s(t_meas)
        if kind is TimestampKind.UNIX_MS:
            expected = sim.unix_start_ms / 1000 + expected - sim.clock_offset_s
        assert p.device_time_s == pytest.approx(expected, abs=1 / 64)
    imu = [f for f, _ in rec.of(RawImu)]
    assert imu and all((f.code & 0x80 != 0) == (code == 0x0081) for f in imu)
    dists = [f for f, _ in rec.of(RawDistances)]
    assert len(dists) == len(positions) and all(d.distances[0].valid for d in dists)
    assert reader.stats["crc_errors"] == 0 and reader.stats["unknown_codes"] == 0


def test_scaled_clock_speeds_the_stream_up(tmp_path):
    async def main():
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        _, _, rec, _ = await run_pair(4.0, tmp_path, imu_rate_hz=0, seed=5)
        return loop.time() - t0, rec

    import time

    wall0 = time.monotonic()
    loop_s, rec = run_on_clock(main(), ClockSpec.from_speed(8.0))
    wall = time.monotonic() - wall0
    assert wall < loop_s / 3
    n = len(rec.of(HedgehogPosition))
    assert 50 <= n <= 70  # 16 Hz of loop time over ~4 s


async def test_a_host_request_pauses_streaming(tmp_path):
    device = PtyDevice("hedgehog-sim")
    await device.open()
    sim = HedgehogSim(device, imu_rate_hz=0, seed=6)
    client = SerialTransport(device.path)
    await client.open()
    task = asyncio.create_task(sim.serve())
    try:
        await asyncio.sleep(0.3)
        await client.write(b"\x00")
        await asyncio.sleep(0.3)
        client.discard_input()
        await asyncio.sleep(0.5)
        assert client.discard_input() == 0
        assert sim.stats["request_pauses"] == 1
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await client.close()
        await device.close()


@pytest.mark.slow
def test_sim_cli_prints_path_and_stops_on_sigterm(tmp_path):
    link = tmp_path / "hh"
    proc = subprocess.Popen([sys.executable, "-m", "drivers.marvelmind.sim", "--link", str(link),
                             "--code", "0x0081", "--imu-rate", "0"],
                            stdout=subprocess.PIPE, text=True, cwd=os.getcwd())
    try:
        path = proc.stdout.readline().strip()
        assert path == str(link)

        async def read_some():
            reader = MarvelmindReader(SerialTransport(path))
            rec = Recorder()
            task = asyncio.create_task(reader.run(rec))
            await asyncio.sleep(0.6)
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            return rec

        rec = asyncio.run(read_some())
        assert len(rec.of(HedgehogPosition)) >= 5
        assert all(f.code == 0x0081 for f, _ in rec.of(HedgehogPosition))
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(5) == 0
    assert not link.exists()


def test_unread_sim_never_stalls_and_a_late_reader_gets_fresh_frames(tmp_path):
    async def main():
        loop = asyncio.get_running_loop()
        device = PtyDevice("hedgehog-sim")
        await device.open()
        sim = HedgehogSim(device, imu_rate_hz=200, extras=True, seed=7)
        rec = Recorder()
        reader = MarvelmindReader(SerialTransport(device.path))
        async with asyncio.TaskGroup() as tg:
            sim_task = tg.create_task(sim.serve())
            await asyncio.sleep(4.0)  # ~18 kB/s into a ~20 KB pty buffer nobody reads
            opened_at = loop.time()
            reader_task = tg.create_task(reader.run(rec))
            await asyncio.sleep(1.0)
            sim_task.cancel()
            reader_task.cancel()
        await device.close()
        return sim, reader, rec, opened_at

    sim, reader, rec, opened_at = run_on_clock(main(), ClockSpec.from_speed(4.0))
    assert sim.stats["stalls"] >= 1 and sim.stats["dropped_frames"] > 0
    positions = [f for f, _ in rec.of(HedgehogPosition)]
    assert len(positions) >= 10
    first = positions[0].device_time_s
    assert first >= sim.device_time_s(opened_at) - 0.06 - 0.1  # no stale backlog
    assert reader.stats["crc_errors"] <= 1  # a write cut by the stall timeout
