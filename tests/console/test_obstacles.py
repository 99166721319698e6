"""The console follows ``raptor/<robot>/obstacle``: the page gets every keep-out marked."""

from __future__ import annotations

import asyncio
import json

from raptor.console.hub import CONSOLE_TOPICS, RobotView
from tests.console.conftest import recv, wait_online

OBSTACLE = {"index": 0, "x_m": 1.5, "y_m": 0.35, "size_m": 0.3, "t_s": 12.0,
            "motion": "travel", "evidence": "beacon lags the wheels",
            "pose": [1.3, 0.35, 0.0]}


def test_the_obstacle_topic_is_subscribed_and_kept_by_index() -> None:
    assert "obstacle" in CONSOLE_TOPICS
    view = RobotView("r1", 0.01)
    view.on_obstacle({"action": "backed-off", "obstacle": OBSTACLE})
    view.on_obstacle({"action": "fault", "obstacle": None})          # no mark
    view.on_obstacle({"action": "replanned", "replan": {"given_up_m2": 0.8}})
    view.on_obstacle({"action": "backed-off", "obstacle": OBSTACLE})  # the same, once
    assert list(view.obstacles) == [0]
    assert view.snapshot(0.0)["obstacles"] == [OBSTACLE]


async def test_a_published_obstacle_reaches_the_page(robot, console):
    ws = await console.http.ws_connect("/ws")
    await wait_online(ws)
    await ws.send_str(json.dumps({"type": "select", "robot": "r1"}))
    await recv(ws, "snapshot")
    await asyncio.sleep(0.3)
    robot.link.publish_obstacle({"t_s": 12.0, "action": "backed-off", "detections": 1,
                                 "obstacle": OBSTACLE})
    msg = await recv(ws, "obstacle")
    assert msg["robot"] == "r1" and msg["obstacles"] == [OBSTACLE]
    await ws.send_str(json.dumps({"type": "select", "robot": "r1"}))
    assert (await recv(ws, "snapshot"))["obstacles"] == [OBSTACLE]
    await ws.close()
