import asyncio
import time

import pytest

from raptor import clock


def test_virtual_clock_jumps_to_timers_without_waiting():
    async def main():
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await asyncio.sleep(3600.0)
        return loop.time() - t0

    wall0 = time.monotonic()
    elapsed = clock.run(main(), clock.ClockSpec(clock.ClockKind.VIRTUAL))
    assert elapsed == pytest.approx(3600.0)
    assert time.monotonic() - wall0 < 1.0


def test_virtual_clock_is_deterministic_for_interleaved_tasks():
    async def main():
        order = []

        async def ticker(name, period):
            for _ in range(5):
                await asyncio.sleep(period)
                order.append((name, round(asyncio.get_running_loop().time(), 6)))

        async with asyncio.TaskGroup() as tg:
            tg.create_task(ticker("a", 0.02))
            tg.create_task(ticker("b", 0.03))
        return order

    spec = clock.ClockSpec(clock.ClockKind.VIRTUAL)
    assert clock.run(main(), spec) == clock.run(main(), spec)


def test_virtual_clock_timeouts_fire():
    async def main():
        never = asyncio.Event()
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(5.0):
                await never.wait()
        return asyncio.get_running_loop().time()

    assert clock.run(main(), clock.ClockSpec(clock.ClockKind.VIRTUAL)) == pytest.approx(5.0)


def test_scaled_clock_runs_k_times_faster():
    async def main():
        loop = asyncio.get_running_loop()
        t0, w0 = loop.time(), time.monotonic()
        await asyncio.sleep(1.0)
        return loop.time() - t0, time.monotonic() - w0

    loop_dt, wall_dt = clock.run(main(), clock.ClockSpec.from_speed(20.0))
    assert loop_dt == pytest.approx(1.0, abs=0.05)
    assert wall_dt < 0.5


def test_scaled_clocks_agree_across_loops():
    a, b = clock.ScaledEventLoop(10.0), clock.ScaledEventLoop(10.0)
    try:
        assert abs(a.time() - b.time()) < 0.01
    finally:
        a.close()
        b.close()


def test_clock_spec_rejects_nonsense_speed():
    with pytest.raises(ValueError):
        clock.ClockSpec.from_speed(0.0)
