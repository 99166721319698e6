import asyncio

import pytest

from drivers.roboclaw.deadline import ReusableDeadline


async def test_expiry_raises_timeout_and_the_timer_is_reused():
    deadline = ReusableDeadline()
    loop = asyncio.get_running_loop()
    for _ in range(50):  # quick waits share one pending timer
        async with deadline.after(0.05):
            await asyncio.sleep(0)
    t0 = loop.time()
    with pytest.raises(TimeoutError):
        async with deadline.after(0.03):
            await asyncio.sleep(1)
    assert 0.025 <= loop.time() - t0 < 0.5
    async with deadline.after(0.05):  # usable again after an expiry
        await asyncio.sleep(0.01)


async def test_a_later_deadline_rearms_an_earlier_timer():
    deadline = ReusableDeadline()
    async with deadline.after(0.01):
        pass
    async with deadline.after(0.08):
        await asyncio.sleep(0.04)  # the old 10 ms timer fires early and re-arms; no timeout


async def test_outside_cancel_is_not_a_timeout():
    deadline = ReusableDeadline()

    async def waiter():
        async with deadline.after(1.0):
            await asyncio.sleep(10)

    task = asyncio.create_task(waiter())
    await asyncio.sleep(0.01)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task


async def test_waits_on_the_bound_loop_ask_asyncio_for_nothing(monkeypatch):
    """In Python 3.11 ``asyncio.get_running_loop()`` is a getpid() system call (1.4 µs on the
    team's machine) and ``current_task()`` makes one too: once bound to its loop, a deadline
    makes neither per wait (a replay makes tens of thousands of waits)."""
    deadline = ReusableDeadline()
    async with deadline.after(0.05):
        pass
    calls = []
    real = asyncio.get_running_loop
    monkeypatch.setattr(asyncio, "get_running_loop", lambda: calls.append(1) or real())
    for _ in range(20):
        async with deadline.after(0.05):
            await asyncio.sleep(0)
    assert calls == []


def test_a_deadline_binds_to_each_new_loop():
    """A client used under one ``asyncio.run`` after another (its loop stopped) rebinds."""
    deadline = ReusableDeadline()

    async def wait_out() -> float:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        with pytest.raises(TimeoutError):
            async with deadline.after(0.02):
                await asyncio.sleep(1)
        return loop.time() - t0

    assert 0.015 <= asyncio.run(wait_out()) < 0.5
    assert 0.015 <= asyncio.run(wait_out()) < 0.5
