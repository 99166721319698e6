"""Fixtures: a real robot link (tests.link's MiniRuntime behind a ZenohRobotLink) and the
console's web app connected to it over a real loopback Zenoh session."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

import pytest
from aiohttp.test_utils import TestClient, TestServer

from raptor.console.hub import Hub, PlanLibrary
from raptor.console.server import Console
from raptor.link.config import Mode, ZenohSettings
from tests.link.conftest import RobotUnderTest, running_robot


@dataclass
class ConsoleUnderTest:
    console: Console
    hub: Hub
    http: TestClient
    task: asyncio.Task


@contextlib.asynccontextmanager
async def running_console(locator: str, *, read_only: bool = False, token: str | None = None,
                          plans: tuple[str, ...] = ()) -> AsyncIterator[ConsoleUnderTest]:
    hub = Hub(ZenohSettings(mode=Mode.CLIENT, connect=(locator,)), "raptor", PlanLibrary(plans),
              command_timeout_s=1.0)
    console = Console(hub, read_only=read_only, token=token)
    task = asyncio.create_task(hub.run())
    http = TestClient(TestServer(console.app()))
    try:
        async with asyncio.timeout(10):
            await hub.ready.wait()
        await http.start_server()
        yield ConsoleUnderTest(console, hub, http, task)
    finally:
        await http.close()
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def recv(ws, want: str | Callable[[dict[str, Any]], bool], timeout_s: float = 5.0,
               seen: list | None = None) -> dict[str, Any]:
    """The next message of type ``want`` (or matching the predicate); others are skipped."""
    pred = want if callable(want) else (lambda m: m.get("type") == want)
    async with asyncio.timeout(timeout_s):
        while True:
            msg = json.loads(await ws.receive_str())
            if seen is not None:
                seen.append(msg)
            if pred(msg):
                return msg


async def wait_online(ws, robot: str = "r1") -> None:
    await recv(ws, lambda m: m.get("type") == "robots"
               and any(r["name"] == robot and r["online"] for r in m["robots"]))


@pytest.fixture
async def robot() -> AsyncIterator[RobotUnderTest]:
    async with running_robot() as r:
        yield r


@pytest.fixture
async def console(robot: RobotUnderTest) -> AsyncIterator[ConsoleUnderTest]:
    async with running_console(robot.locator) as c:
        yield c
