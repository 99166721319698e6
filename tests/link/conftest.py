"""Fixtures: a real robot link on an ephemeral loopback port, and clients connected to it."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from dataclasses import dataclass

import pytest

from raptor.link.config import Mode, ZenohSettings, listening_locators, open_session
from raptor.link.keys import RobotKeys
from raptor.link.robot import LinkLossPolicy, ZenohRobotLink
from tests.link.mini_runtime import MiniRuntime


def robot_settings(**kw) -> ZenohSettings:
    return ZenohSettings(mode=Mode.PEER, listen=("tcp/127.0.0.1:0",), adminspace=True, **kw)


def client_settings(*connect: str, **kw) -> ZenohSettings:
    return ZenohSettings(mode=Mode.CLIENT, connect=connect, **kw)


@dataclass
class RobotUnderTest:
    link: ZenohRobotLink
    runtime: MiniRuntime
    locator: str
    task: asyncio.Task


@contextlib.asynccontextmanager
async def running_robot(name: str = "r1", settings: ZenohSettings | None = None,
                        link_loss: str = "continue",
                        runtime_class: type = MiniRuntime) -> AsyncIterator[RobotUnderTest]:
    link = ZenohRobotLink(RobotKeys(name), settings or robot_settings(),
                          link_loss=LinkLossPolicy(link_loss))
    runtime = runtime_class(link)
    task = asyncio.create_task(link.run(runtime))
    try:
        async with asyncio.timeout(10):
            await link.ready.wait()
        assert link.session is not None
        locators = await asyncio.to_thread(listening_locators, link.session)
        yield RobotUnderTest(link, runtime, locators[0], task)
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


@pytest.fixture
async def robot() -> AsyncIterator[RobotUnderTest]:
    async with running_robot() as r:
        yield r


@pytest.fixture
async def client(robot: RobotUnderTest):
    session = await asyncio.to_thread(open_session, client_settings(robot.locator))
    try:
        yield session
    finally:
        session.close()
