"""A small self-made device pair and "runtime" for replay tests, independent of the real drivers.

* ``ToyController`` (the runtime): a 50 Hz loop on nominal tick times. Each tick it takes the
  latest beacon fix stamped at or before the tick, sends ``0x80 cmd arg_u16 sum`` to the
  controller device and waits for its 4-byte reply. The command depends on the beacon data, on the
  tick number and on ``gain``, so a change of control code changes the bytes sent. On a lost port
  it closes it and tries to reopen it once per tick.
* ``serve_controller``: the device side; it answers each request with its accumulated sum.
* ``serve_beacon``: an unsolicited 16 Hz stream of ``0xff n_u16 sum`` frames.
"""

from __future__ import annotations

import asyncio

from drivers.transport import PortLost, Transport

PERIOD_S = 0.02
REPLY_TIMEOUT_S = 0.05


def _sum(b: bytes) -> int:
    return sum(b) & 0xFF


def request(cmd: int, arg: int) -> bytes:
    body = bytes([0x80, cmd, arg >> 8, arg & 0xFF])
    return body + bytes([_sum(body)])


async def serve_controller(dev: Transport) -> None:
    """Answer requests forever (until cancelled); silent on a bad checksum."""
    acc, buf = 0, bytearray()
    while True:
        try:
            buf += await dev.read()
        except PortLost:
            await asyncio.sleep(0.005)
            continue
        while len(buf) >= 5:
            pkt, buf = bytes(buf[:5]), buf[5:]
            if pkt[0] != 0x80 or pkt[4] != _sum(pkt[:4]):
                buf.clear()
                break
            acc = (acc + (pkt[2] << 8 | pkt[3])) & 0xFFFF
            body = bytes([0x80, acc >> 8, acc & 0xFF])
            await dev.write(body + bytes([_sum(body)]))


async def serve_beacon(dev: Transport, period_s: float = 0.0625) -> None:
    loop = asyncio.get_running_loop()
    t0, n = loop.time(), 0
    while True:
        n += 1
        await asyncio.sleep(max(0.0, t0 + n * period_s - loop.time()))
        body = bytes([0xFF, (n >> 8) & 0xFF, n & 0xFF])
        await dev.write(body + bytes([_sum(body)]))


class ToyController:
    def __init__(self, rc: Transport, beacon: Transport, ticks: int, gain: int = 3) -> None:
        self.rc = rc
        self.beacon = beacon
        self.ticks = ticks
        self.gain = gain
        self.fixes: list[tuple[float, int]] = []
        self.results: list[tuple] = []
        self.tick_times: list[float] = []

    async def run(self) -> list[tuple]:
        await self.rc.open()
        await self.beacon.open()
        reader = asyncio.create_task(self._read_beacon())
        try:
            await self._control()
        finally:
            reader.cancel()
            try:
                await reader
            except asyncio.CancelledError:
                pass
            await self.rc.close()
            await self.beacon.close()
        return self.results

    async def _read_beacon(self) -> None:
        buf = bytearray()
        while True:
            buf += await self.beacon.read()
            t = self.beacon.last_rx_t_s  # the recorded time, not a later loop.time()
            while len(buf) >= 4:
                if buf[0] != 0xFF or buf[3] != _sum(buf[:3]):
                    del buf[0]
                    continue
                self.fixes.append((t, buf[1] << 8 | buf[2]))
                del buf[:4]

    async def _control(self) -> None:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        lost = False
        for k in range(self.ticks):
            t_k = t0 + (k + 1) * PERIOD_S
            await asyncio.sleep(max(0.0, t_k - loop.time()))
            self.tick_times.append(loop.time() - t0)
            if lost:
                try:
                    await self.rc.open()
                except PortLost:
                    self.results.append((k, "absent"))
                    continue
                lost = False
                self.results.append((k, "reopened"))
            fix = next((n for t, n in reversed(self.fixes) if t <= t_k), 0)
            arg = (fix * self.gain + k) & 0xFFFF
            try:
                await self.rc.write(request(0x25, arg))
                reply = await self._reply()
            except PortLost:
                await self.rc.close()
                lost = True
                self.results.append((k, arg, "lost"))
                continue
            except TimeoutError:
                self.rc.discard_input()
                self.results.append((k, arg, "timeout"))
                continue
            self.results.append((k, arg, reply))

    async def _reply(self) -> int:
        buf = bytearray()
        async with asyncio.timeout(REPLY_TIMEOUT_S):
            while len(buf) < 4:
                buf += await self.rc.read(4 - len(buf))
        if buf[3] != _sum(buf[:3]):
            return -1
        return buf[1] << 8 | buf[2]
