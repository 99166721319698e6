"""Marvelmind parser throughput against the highest data rate a hedgehog can produce.

The baseline is computed, not measured: a hedgehog on FW ≥ 7.200 at its fastest streams 16 Hz
of 0x0081 positions (33 B) plus raw IMU 0x0083 (43 B) and fused IMU 0x0085 (53 B) at 100 Hz
each: 216 frames/s, 10128 B/s. The stream parsed is exactly that mix, with varying values, fed
in 4096-byte chunks (a full transport read) and in 64-byte chunks (a typical live USB read), and
once more with 0.1 % of its bytes flipped (resynchronisation cost). A last figure is the
worst case: garbage made only of plausible headers, each forcing a CRC check.
"""

from __future__ import annotations

import math
import random
import time

from drivers.marvelmind import FusedImu, HedgehogPosition, MarvelmindParser, RawImu, encode
from tools.bench import Result

POSITION_HZ, IMU_HZ = 16, 100


def hedgehog_second(rng: random.Random, t_ms: int) -> bytes:
    """One second of the fastest stream, in send order."""
    out = []
    for i in range(IMU_HZ):
        ts = t_ms + 10 * i
        yaw = rng.uniform(-math.pi, math.pi)
        out.append(encode(RawImu(0x0083, rng.gauss(0, 0.2), rng.gauss(0, 0.2), 9.8,
                                 rng.gauss(0, 0.1), rng.gauss(0, 0.1), rng.gauss(0, 0.5),
                                 0.2, -0.1, -0.4, 7, ts, 0)))
        out.append(encode(FusedImu(0x0085, rng.uniform(0, 4), rng.uniform(0, 2), 0.2,
                                   math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2),
                                   rng.gauss(0, 0.2), rng.gauss(0, 0.2), 0.0, rng.gauss(0, 0.5),
                                   rng.gauss(0, 0.5), 0.0, 7, ts, 0)))
        if i * POSITION_HZ // IMU_HZ != (i + 1) * POSITION_HZ // IMU_HZ:
            out.append(encode(HedgehogPosition(0x0081, ts, rng.uniform(0, 4), rng.uniform(0, 2),
                                               0.2, 0x02, 7, 0x2000, 60)))
    return b"".join(out)


def _parse_rate(data: bytes, chunk: int, min_time_s: float) -> tuple[float, float, int]:
    """(bytes/s, frames/s, frames per pass) of the fastest of repeated whole passes.

    Each pass is timed in process CPU time and the best pass is kept, so that other processes
    sharing the cores (the figures are measured under load) inflate the result as little as
    possible.
    """
    chunks = [data[i:i + chunk] for i in range(0, len(data), chunk)]
    best, frames, spent = math.inf, 0, 0.0
    while spent < min_time_s or best is math.inf:
        parser = MarvelmindParser()
        feed = parser.feed
        t0 = time.process_time()
        for c in chunks:
            feed(c)
        dt = time.process_time() - t0
        spent += dt
        best = min(best, dt)
        frames = parser.stats.frames
    return len(data) / best, frames / best, frames


def run(quick: bool) -> list[Result]:
    rng = random.Random(1)
    seconds = 20 if quick else 120
    stream = b"".join(hedgehog_second(rng, 1_700_000_000_000 + 1000 * s) for s in range(seconds))
    device_bps = len(stream) / seconds
    device_fps = (2 * IMU_HZ + POSITION_HZ)
    min_time = 0.5 if quick else 2.0
    results = []
    for chunk in (4096, 64):
        bps, fps, per_pass = _parse_rate(stream, chunk, min_time)
        assert per_pass == device_fps * seconds, per_pass
        ratio = bps / device_bps
        results += [
            Result("marvelmind", f"parser throughput, {chunk} B chunks", bps / 1e6, "MB/s",
                   "hedgehog max (16 Hz pos + 2×100 Hz IMU)", device_bps / 1e6,
                   "≥ 1000× and ≥ 1 MB/s", ratio >= 1000 and bps >= 1e6),
            Result("marvelmind", f"parser frames/s, {chunk} B chunks", fps, "frames/s",
                   "hedgehog max frames/s", float(device_fps), "≥ 1000×",
                   fps / device_fps >= 1000),
        ]
    damaged = bytearray(stream)
    for i in rng.sample(range(len(damaged)), len(damaged) // 1000):
        damaged[i] ^= 1 << rng.randrange(8)
    bps, fps, _ = _parse_rate(bytes(damaged), 4096, min_time)
    results.append(Result("marvelmind", "parser throughput, 0.1 % bytes flipped", bps / 1e6,
                          "MB/s", "hedgehog max", device_bps / 1e6, "≥ 1000×",
                          bps / device_bps >= 1000))
    hostile = (b"\xff\x4a\x42\x02\xf0" + b"\xff\x47" * 20) * (2000 if quick else 10000)
    bps, _, _ = _parse_rate(hostile, 4096, min_time / 2)
    results.append(Result("marvelmind", "worst case: garbage of false headers", bps / 1e6, "MB/s",
                          "hedgehog max", device_bps / 1e6, "> 1× (never stalls)",
                          bps > device_bps))
    return results


if __name__ == "__main__":
    for r in run(quick=False):
        print(f"{r.metric}: {r.value:.4g} {r.unit} (×{r.ratio:.0f} of {r.baseline}) ok={r.ok}")
