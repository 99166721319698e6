"""RoboClaw client throughput and overhead over a real pty against the simulator.

The simulator runs as its own process (``python -m drivers.roboclaw.sim``), as in the real
system. Two loops send the same 2-byte read-both-encoders request (78) and take its 10-byte
reply: a bare ``write`` + ``read`` on the transport (the baseline), and
``RoboclawClient.read_encoders()`` (lock, flush, timeout, CRC check, typed decode, counters).
They strictly alternate, one transaction each, so load on the machine hits both alike, and the
medians are compared. Throughput is measured back-to-back in alternating blocks of 100.
"""

from __future__ import annotations

import asyncio
import statistics
import sys
import time

from drivers.roboclaw.client import RoboclawClient
from drivers.roboclaw.codec import Cmd, encode_reply, encode_request
from drivers.roboclaw.parser import ReplyDecoder
from drivers.transport import SerialTransport
from tools.bench import Result, rate_per_s

BENCH = "roboclaw"


async def _bare_once(transport: SerialTransport, request: bytes) -> None:
    await transport.write(request)
    got = 0
    while got < 10:
        got += len(await transport.read(10 - got))


async def _paired(transport: SerialTransport, client: RoboclawClient, request: bytes,
                  n: int) -> tuple[list[float], list[float]]:
    """Per-transaction times, bare and client strictly alternating (same machine load)."""
    clock = time.perf_counter
    bare, wrapped = [], []
    for _ in range(n):
        t0 = clock()
        await _bare_once(transport, request)
        t1 = clock()
        await client.read_encoders()
        t2 = clock()
        bare.append(t1 - t0)
        wrapped.append(t2 - t1)
    return bare, wrapped


async def _throughput(transport: SerialTransport, client: RoboclawClient, request: bytes,
                      n: int, block: int = 100) -> tuple[float, float]:
    """Back-to-back rates (1/s), bare and client, in alternating blocks of ``block``."""
    clock = time.perf_counter
    bare_s = client_s = 0.0
    for _ in range(max(1, n // block)):
        t0 = clock()
        for _ in range(block):
            await _bare_once(transport, request)
        t1 = clock()
        for _ in range(block):
            await client.read_encoders()
        bare_s += t1 - t0
        client_s += clock() - t1
    total = max(1, n // block) * block
    return total / bare_s, total / client_s


async def _measure(quick: bool) -> tuple[float, float, float, float, dict[str, int]]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "drivers.roboclaw.sim", stdout=asyncio.subprocess.PIPE)
    try:
        assert proc.stdout is not None
        path = (await asyncio.wait_for(proc.stdout.readline(), 10)).decode().strip()
        transport = SerialTransport(path, 38400)
        client = RoboclawClient(transport)
        await client.open()
        request = encode_request(0x80, Cmd.READ_ENCODERS)
        n = 2000 if quick else 10000
        await _paired(transport, client, request, 200)
        bare, wrapped = await _paired(transport, client, request, n)
        bare_rate, client_rate = await _throughput(transport, client, request, n)
        stats = client.stats.as_dict()
        await client.close()
        return (statistics.median(bare), statistics.median(wrapped), bare_rate, client_rate,
                stats)
    finally:
        proc.terminate()
        await proc.wait()


def run(quick: bool) -> list[Result]:
    bare_s, client_s, bare_rate, rate, stats = asyncio.run(_measure(quick))
    request = encode_request(0x80, Cmd.READ_ENCODERS)
    reply = encode_reply(0x80, Cmd.READ_ENCODERS, 12345, -2)

    def codec_round() -> None:
        encode_request(0x80, Cmd.READ_ENCODERS)
        ReplyDecoder(0x80, Cmd.READ_ENCODERS).feed(reply)

    assert request and reply
    codec_rate = rate_per_s(codec_round, min_time_s=0.2 if quick else 0.5)
    errors = stats["crc_errors"] + stats["timeouts"] + stats["bad_acks"]
    return [
        Result(BENCH, "read_encoders transactions/s (client back-to-back, pty, sim process)",
               rate, "1/s", "bare write+read, back-to-back", bare_rate, "≥ 1000/s",
               rate >= 1000),
        Result(BENCH, "median time per transaction (client, paired with bare)",
               client_s * 1e6, "µs", "bare write+read", bare_s * 1e6,
               "ratio ≤ 1.5 (≤ 50 % overhead)", client_s / bare_s <= 1.5),
        Result(BENCH, "codec encode+decode of cmd 78", codec_rate, "1/s"),
        Result(BENCH, "client errors during the run (crc+timeouts+acks; load can cause some)",
               errors, "count"),
    ]
