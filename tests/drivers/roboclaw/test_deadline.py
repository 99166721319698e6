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
