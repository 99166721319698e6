import asyncio
import functools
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
    # a loaded host wakes the loop late (in loop time, K x the wall's lateness): bound below
    assert loop_dt >= 1.0
    assert wall_dt < 0.5 and loop_dt == pytest.approx(20.0 * wall_dt, rel=0.02)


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


def test_paced_clock_is_held_to_k_times_the_wall_clock():
    async def main():
        loop = asyncio.get_running_loop()
        t0, w0 = loop.time(), time.monotonic()
        for _ in range(100):
            await asyncio.sleep(0.02)
        return loop.time() - t0, time.monotonic() - w0

    virtual_s, wall_s = clock.run(main(), clock.ClockSpec(clock.ClockKind.PACED, 10.0))
    assert virtual_s == pytest.approx(2.0)
    assert 0.19 <= wall_s < 0.6


def test_paced_clock_stands_still_while_a_task_computes_and_says_it_fell_behind():
    async def main():
        loop = asyncio.get_running_loop()
        stalls = []
        w0 = time.monotonic()
        for _ in range(20):
            t = loop.time()
            end = time.monotonic() + 0.01  # 10 ms of CPU for 20 ms of virtual time at K=10
            while time.monotonic() < end:
                pass
            stalls.append(loop.time() - t)
            await asyncio.sleep(0.02)
        return stalls, loop.time(), time.monotonic() - w0, loop.pace

    stalls, t_end, wall_s, pace = clock.run(main(), clock.ClockSpec(clock.ClockKind.PACED, 10.0))
    assert stalls == [0.0] * 20  # nothing is ever late on it
    assert t_end == pytest.approx(0.4)
    assert wall_s >= 0.2  # slower than the 0.04 s that K = 10 would take
    assert pace.late_waits >= 15 and pace.behind_s > 0.1


def test_paced_clock_takes_a_threads_hand_over_at_the_paced_time():
    import threading

    async def main():
        loop = asyncio.get_running_loop()
        got = loop.create_future()
        threading.Timer(0.1, lambda: loop.call_soon_threadsafe(got.set_result, loop.time())
                        ).start()
        async with asyncio.timeout(100.0):
            await got
        return loop.time()

    t = clock.run(main(), clock.ClockSpec(clock.ClockKind.PACED, 10.0))
    assert 0.9 <= t < 3.0  # 0.1 wall s at K = 10, not the 100 s timeout


def test_virtual_loop_busy_with_ready_callbacks_still_hears_other_threads():
    """With callbacks always ready the virtual loop polls its descriptors only every few
    iterations (a replay's loop runs ~10^5 of them); a hand-over from another thread, as a
    signal's, must still arrive while tasks only yield to each other."""
    import threading

    async def main() -> int:
        loop = asyncio.get_running_loop()
        heard = asyncio.Event()
        threading.Thread(target=lambda: loop.call_soon_threadsafe(heard.set)).start()
        spins = 0
        while not heard.is_set():
            spins += 1
            assert spins < 10_000_000
            await asyncio.sleep(0)
        return spins

    with asyncio.Runner(loop_factory=clock.VirtualEventLoop) as runner:
        assert runner.run(main()) > 0


def test_virtual_loop_polls_descriptors_only_every_few_iterations(monkeypatch):
    sel = clock._VirtualSelector()
    polls = []
    monkeypatch.setattr(clock.selectors.DefaultSelector, "select",
                        lambda self, timeout=None: polls.append(timeout) or [])
    for _ in range(10 * (sel.POLL_EVERY + 1)):
        sel.select(0)
    assert polls == [0] * 10
    for _ in range(sel.POLL_EVERY):  # about to wait: the clock jumps, polled as sparsely
        sel.select(0.5)
    assert len(polls) == 10 and sel.now_ns == sel.POLL_EVERY * 500_000_000
    sel.select(0.5)
    assert polls[-1] == 0 and sel.now_ns == (sel.POLL_EVERY + 1) * 500_000_000
    sel.threads_busy = 1  # a thread's result is awaited: polled every time
    sel.select(0)
    assert len(polls) == 12


def test_virtual_jump_if_idle_wakes_at_the_sleeps_very_ns_and_only_when_idle():
    """The shortcut a replayed write takes instead of a sleep: the same time comes out (to the
    ns, for delays off the ns grid too), and it is refused when something would run first."""
    delays = [1e-3, 2.5e-10, 0.0123456789123, 7.0, 3e-9 + 1e-12]

    async def slept() -> list[int]:
        loop = asyncio.get_running_loop()
        out = []
        for d in delays:
            await asyncio.sleep(d)
            out.append(loop._virtual.now_ns)
        return out

    async def jumped() -> list[int]:
        loop = asyncio.get_running_loop()
        out = []
        for d in delays:
            assert loop.jump_if_idle(d)
            out.append(loop._virtual.now_ns)
        return out

    async def refused() -> None:
        loop = asyncio.get_running_loop()
        handle = loop.call_later(0.5, lambda: None)
        assert not loop.jump_if_idle(0.6)  # a timer is due first
        assert loop.jump_if_idle(0.4)
        handle.cancel()
        loop.call_soon(lambda: None)
        assert not loop.jump_if_idle(0.01)  # a callback is ready
        await asyncio.sleep(0)

    for start in (0.0, 12.345678901):
        factory = functools.partial(clock.VirtualEventLoop, start)
        with asyncio.Runner(loop_factory=factory) as runner:
            a = runner.run(slept())
        with asyncio.Runner(loop_factory=factory) as runner:
            b = runner.run(jumped())
        assert a == b
    with asyncio.Runner(loop_factory=clock.VirtualEventLoop) as runner:
        runner.run(refused())
