"""A fix's receive stamp is read once, by the reader, from the transport, and travels from there.

Issue 18: the hedgehog device used to re-read ``reader.transport.last_rx_t_s`` over the stamp
it was handed, and the reader fell back on ``loop.time()`` when a transport gave none — two
sources for one time that a replay must reproduce exactly.
"""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import pytest

from drivers.marvelmind import HedgehogPosition, MarvelmindReader, encode
from drivers.marvelmind.reader import MissingRxStamp
from drivers.transport import Transport
from raptor.runtime.devices import HedgehogDevice
from tests.mission.util import example_config

FIX = HedgehogPosition(code=0x0011, timestamp_raw=1000, x_m=1.0, y_m=2.0, z_m=0.0,
                       flags=0x02, address=5)


class ScriptedTransport(Transport):
    """Returns each scripted read once, stamped as told (``None``: not stamped), then is lost."""

    def __init__(self, reads: list[tuple[bytes, float | None]]) -> None:
        self.name = "scripted"
        self._reads = list(reads)
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    async def open(self) -> None:
        self._open = True

    async def close(self) -> None:
        self._open = False

    async def write(self, data: bytes) -> None:
        raise AssertionError("the reader never writes")

    async def read(self, max_bytes: int = 4096) -> bytes:
        await asyncio.sleep(0.001)
        if not self._reads:
            raise asyncio.CancelledError  # ends the reader's run
        data, stamp = self._reads.pop(0)
        if stamp is not None:
            self.last_rx_t_s = stamp
        return data

    def discard_input(self) -> int:
        return 0


async def test_the_reader_hands_on_the_transports_stamp_of_the_completing_read():
    wire = encode(FIX)
    transport = ScriptedTransport([(wire[:5], 10.0), (wire[5:] + wire, 12.5)])
    got: list[tuple[object, float]] = []
    with pytest.raises(asyncio.CancelledError):
        await MarvelmindReader(transport).run(lambda f, t: got.append((f, t)))
    assert [t for _, t in got] == [12.5, 12.5]  # both completed by the second read
    assert all(f == FIX for f, _ in got)


async def test_a_transport_that_returns_bytes_without_a_stamp_is_a_bug_not_a_loop_time():
    transport = ScriptedTransport([(encode(FIX), None)])
    got: list[float] = []
    with pytest.raises(MissingRxStamp,
                       match=r"scripted: ScriptedTransport\.read\(\) returned bytes without"):
        await MarvelmindReader(transport).run(lambda f, t: got.append(t))
    assert got == []


def test_the_hedgehog_device_uses_the_stamp_it_is_handed():
    cfg = example_config().devices.hedgehog
    # a transport whose stamp has moved on since the read that completed the frame
    reader = SimpleNamespace(stats={}, transport=SimpleNamespace(last_rx_t_s=99.0),
                             last_error="", connected=True)
    hh = HedgehogDevice(cfg, reader, SimpleNamespace(to_host=lambda d, rx: rx - 0.1),
                        SimpleNamespace(to_host=lambda d, rx: rx))
    hh._types = (HedgehogPosition, type(None), type(None))
    hh._on_frame(FIX, 1.0)
    (fix,) = hh.queue
    assert fix.rx_t_s == 1.0 and fix.t_s == pytest.approx(0.9)
    assert hh.last_fix_rx_s == 1.0

