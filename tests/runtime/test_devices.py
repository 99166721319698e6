"""Device-task bookkeeping that the end-to-end tests cannot pin down exactly."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

from raptor.runtime.devices import HedgehogDevice, RoboclawDevice
from raptor.runtime.measurements import BeaconFix, ImuRate
from raptor.runtime.mixing import Mixer
from tests.mission.util import example_config

CFG = example_config()


def _device() -> RoboclawDevice:
    client = SimpleNamespace(transport=SimpleNamespace(last_rx_t_s=None))
    return RoboclawDevice(CFG.devices.roboclaw_front, client, Mixer(CFG.geometry, CFG.limits),
                          1.0, 0.25, 0.02)


def test_counts_stay_continuous_across_a_controller_reset_and_wrap_around():
    dev = _device()  # m1 left +1, m2 right -1
    dev._accumulate(1000, -1000, 0.0)
    dev._accumulate(1100, -1150, 0.02)
    assert dev.reading_at(0.02).left_counts == 100
    assert dev.reading_at(0.02).right_counts == 150
    dev._raw_prev = None  # a reconnection: the power-cycled controller restarts from 0
    dev._accumulate(0, 0, 1.0)
    dev._accumulate(10, -20, 1.02)
    r = dev.reading_at(1.02)
    assert (r.left_counts, r.right_counts) == (110, 170)
    dev._accumulate(2**31 - 5, 0, 1.04)  # a jump is taken modulo 2**32 (signed)
    dev._accumulate(-(2**31) + 5, 0, 1.06)
    assert dev.reading_at(1.06).left_counts - dev.reading_at(1.04).left_counts == 10


def test_reading_at_ignores_what_arrived_after_the_tick():
    dev = _device()
    dev._accumulate(0, 0, 1.0)
    dev._accumulate(50, 0, 1.03)
    assert dev.reading_at(1.02).t_s == 1.0
    assert dev.reading_at(0.5) is None


def test_status_polls_are_counted_in_cycles():
    dev = _device()
    assert dev._status_every == round(1.0 / 4 / 0.02)


def test_hedgehog_take_needs_measured_and_received_by_the_tick():
    hh = HedgehogDevice(CFG.devices.hedgehog, SimpleNamespace(stats={}), None, None)
    hh.queue.extend([BeaconFix(0.90, 1.0, 2.0, 0.96),
                     ImuRate(0.97, 0.1, 12.0, 0.975),
                     BeaconFix(0.94, 1.1, 2.0, 1.01)])  # arrives after 1.0
    taken = hh.take(1.0)
    assert [m.t_s for m in taken] == [0.90, 0.97]
    assert [m.t_s for m in hh.take(1.02)] == [0.94]
    assert not hh.queue


def test_hedgehog_firmware_is_inferred_from_the_position_stream():
    from drivers.marvelmind.codec import HedgehogPosition

    reader = SimpleNamespace(stats={}, transport=SimpleNamespace(last_rx_t_s=None),
                             last_error="", connected=True)
    hh = HedgehogDevice(CFG.devices.hedgehog, reader,
                        SimpleNamespace(to_host=lambda d, rx: rx), None)
    hh._types = (HedgehogPosition, type(None), type(None))
    assert hh.snapshot(0.0)["firmware"] is None
    hh._on_frame(HedgehogPosition(code=0x0011, timestamp_raw=1000, x_m=1.0, y_m=2.0, z_m=0.0,
                                  flags=0x02, address=5), 1.0)
    snap = hh.snapshot(1.0)
    assert snap["firmware"] == "5.20 or later (position 0x0011, ms timestamps)"
    assert snap["state"] == "up" and snap["fixes"] == 1


def test_duty_and_currents_are_polled_at_25_hz_while_moving_and_handed_over_once():
    """Issue 15: ≥ 10 Hz per controller while moving. Counted in cycles (a replay polls on the
    same ones): every 2nd cycle at 50 Hz while a set-point moves the motors and for 1 s after,
    then only in the status round (currents turn, once a second)."""
    import asyncio

    from raptor.runtime.energy_watch import SampleKind

    class Client:
        def __init__(self) -> None:
            self.t = 0.0
            self.transport = SimpleNamespace(last_rx_t_s=None)
            self.calls: list[str] = []

        def _rx(self) -> None:
            self.t += 0.001
            self.transport.last_rx_t_s = self.t

        async def write_due(self) -> None:
            pass

        async def set_speeds(self, *a, **k) -> None:
            self._rx()

        async def stop(self) -> None:
            self._rx()

        async def read_encoders(self):
            self._rx()
            return SimpleNamespace(m1_counts=0, m2_counts=0)

        async def read_pwms(self):
            self.calls.append("48")
            self._rx()
            return SimpleNamespace(m1_fraction=0.5, m2_fraction=-0.25)

        async def read_currents(self):
            self.calls.append("49")
            self._rx()
            return SimpleNamespace(m1_a=1.5, m2_a=-0.2)

        async def read_status(self):
            self._rx()

        async def read_main_battery_v(self):
            self._rx()
            return 11.1

        async def read_temperature_c(self):
            self._rx()
            return 30.0

    client = Client()
    dev = RoboclawDevice(CFG.devices.roboclaw_front, client, Mixer(CFG.geometry, CFG.limits),
                         1.0, 0.25, 0.02)
    assert dev.energy_every == 2

    async def cycles(n: int) -> None:
        for _ in range(n):
            client.t = round(client.t + 0.02, 6)
            await dev._cycle()

    dev.command(100, 100)
    asyncio.run(cycles(50))                      # 1 s moving
    assert client.calls.count("49") == 25 and client.calls.count("48") == 25
    got = dev.take_energy(math.inf)
    assert [s.kind for s in got[:2]] == [SampleKind.DUTY, SampleKind.CURRENTS]
    assert (got[0].m1, got[0].m2) == (16384, -8192) and (got[1].m1, got[1].m2) == (150, -20)
    assert all(a.t_s < b.t_s for a, b in itertools.pairwise(got))
    assert dev.take_energy(math.inf) == ()       # handed over once
    dev.cut()
    client.calls.clear()
    asyncio.run(cycles(50))                      # braking: still polled for 1 s
    assert 24 <= client.calls.count("49") <= 25
    client.calls.clear()
    asyncio.run(cycles(100))                     # at rest: the status round's turn only
    assert client.calls.count("49") == 2
