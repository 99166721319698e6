"""A capture stores loop time in whole nanoseconds; a replay is bit-exact only if every time the
drivers stamped comes back from those nanoseconds as the very same float."""


import pytest

from raptor.clock import ScaledEventLoop


@pytest.mark.parametrize("speed", [3.0, 5.0, 0.7, 2.0])
def test_scaled_loop_time_survives_the_capture_ns_round_trip(speed):
    loop = ScaledEventLoop(speed)
    try:
        times = []
        for _ in range(200):
            times.append(loop.time())
        # what the recorder stores (round(t * 1e9)) and what the reader returns (ns / 1e9)
        assert [round(t * 1e9) / 1e9 for t in times] == times
        assert times == sorted(times)
    finally:
        loop.close()
