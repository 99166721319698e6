"""Device-task bookkeeping that the end-to-end tests cannot pin down exactly."""

from __future__ import annotations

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
    from drivers.marvelmind.frames import HedgehogPosition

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
