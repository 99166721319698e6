"""The console's message handling against a real robot link over loopback Zenoh."""

from __future__ import annotations

import asyncio
import json

import aiohttp
import pytest

from raptor.console.server import QUEUE_MAX, Client, Console, is_loopback, url_of
from tests.console.conftest import recv, running_console, wait_online
from tests.link.mini_runtime import small_plan

BAD_MESSAGES = [
    ("not json", "not JSON"),
    ("[1, 2]", "must be a JSON object"),
    ('{"type": "reboot", "id": 7}', "type: 'reboot'"),
    ('{"type": "command", "id": 8, "robot": "r1"}', "command.verb: missing"),
    ('{"type": "command", "id": 9, "robot": "r1", "verb": "plan", "args": {}}', "not one of"),
    ('{"type": "command", "id": 10, "robot": "r1/*", "verb": "stop"}', "robot name"),
    ('{"type": "command", "id": 11, "robot": "r1", "verb": "start", "args": {"spin": 1}}',
     "start.spin: unknown field"),
    ('{"type": "command", "id": 12, "robot": "r1", "verb": "set-pose", '
     '"args": {"x_m": "1", "y_m": 0, "yaw_rad": 0}}', "set-pose.x_m: must be a number"),
    ('{"type": "select", "id": 13, "robot": 5}', "select.robot: must be a string"),
    ('{"type": "design", "id": 14, "index": -1}', "design.index"),
    ('{"type": "plan", "id": 15, "request": {"pop": "many"}}', "plan.request.pop"),
    ('{"type": "ping", "id": "x"}', "id: must be an integer"),
    ('{"type": "select", "id": 16, "robot": "r1", "extra": true}', "select.extra: unknown"),
]


async def test_bad_messages_get_an_error_and_change_nothing(robot, console):
    ws = await console.http.ws_connect("/ws")
    hello = await recv(ws, "hello")
    assert hello["read_only"] is False
    for text, reason in BAD_MESSAGES:
        await ws.send_str(text)
        err = await recv(ws, "error")
        assert reason in err["error"]["reason"], (text, err)
        assert err["error"]["code"] == "bad-request"
        doc = json.loads(text) if text.startswith("{") else {}
        if isinstance(doc.get("id"), int):
            assert err["id"] == doc["id"]
    await ws.send_bytes(b"\x00\x01")
    assert "binary" in (await recv(ws, "error"))["error"]["reason"]
    await ws.send_str(json.dumps({"type": "ping", "pad": "x" * 70_000}))
    assert "limit" in (await recv(ws, "error"))["error"]["reason"]
    assert robot.runtime.log == []
    assert console.console.bad_messages == len(BAD_MESSAGES) + 2
    for i in range(50):
        await ws.send_str(json.dumps({"type": "select", "robot": f"nobody-{i}"}))
        assert (await recv(ws, "snapshot"))["online"] is None
    assert set(console.hub.views) <= {"r1"}, "selecting names does not invent robots"
    await ws.send_str('{"type": "ping", "id": 99}')
    assert (await recv(ws, "pong"))["id"] == 99
    await ws.send_str('{"type": "command", "id": 100, "robot": "r1", "verb": "status"}')
    reply = await recv(ws, "reply")
    assert reply["ok"] and reply["id"] == 100
    await ws.close()


async def test_commands_go_through_cmd_queryables_and_replies_come_back(robot, console):
    ws = await console.http.ws_connect("/ws")
    await wait_online(ws)
    await ws.send_str(json.dumps({"type": "command", "id": 1, "robot": "r1", "verb": "pause"}))
    reply = await recv(ws, "reply")
    assert reply == {"type": "reply", "id": 1, "verb": "pause", "robot": "r1", "ok": False,
                     "error": {"code": "invalid-state",
                               "reason": "pause: not allowed in state idle"}}
    pid = console.hub.plans.add(small_plan())
    robot.runtime.plans[pid] = object()
    await ws.send_str(json.dumps({"type": "command", "id": 2, "robot": "r1", "verb": "start",
                                  "args": {"plan_id": pid}}))
    reply = await recv(ws, "reply")
    assert reply["ok"] and reply["result"]["state"] == "running"
    await ws.send_str(json.dumps({"type": "command", "id": 3, "robot": "r1", "verb": "estop",
                                  "args": {"reason": "console e-stop"}}))
    reply = await recv(ws, "reply")
    assert reply["ok"] and reply["result"]["state"] == "estop"
    assert robot.runtime.state == "estop"
    assert [v for v, _ in robot.runtime.log] == ["pause", "start", "estop"]
    assert robot.runtime.log[-1][1] == {"reason": "console e-stop"}
    await ws.close()


async def test_a_command_to_an_absent_robot_is_reported_unreachable(console):
    ws = await console.http.ws_connect("/ws")
    await ws.send_str(json.dumps({"type": "command", "id": 5, "robot": "ghost", "verb": "stop"}))
    reply = await recv(ws, "reply")
    assert reply["ok"] is False and reply["error"]["code"] == "unreachable"
    assert "ghost" in reply["error"]["reason"]
    await ws.close()


async def test_read_only_console_refuses_commands_and_uploads(robot):
    async with running_console(robot.locator, read_only=True) as c:
        ws = await c.http.ws_connect("/ws")
        assert (await recv(ws, "hello"))["read_only"] is True
        await wait_online(ws)
        for msg in ({"type": "command", "id": 1, "robot": "r1", "verb": "estop"},
                    {"type": "upload", "id": 2, "robot": "r1", "index": 0}):
            await ws.send_str(json.dumps(msg))
            err = await recv(ws, "error")
            assert err["id"] == msg["id"] and err["error"]["code"] == "unauthorised"
        await ws.send_str(json.dumps({"type": "select", "id": 3, "robot": "r1"}))
        assert (await recv(ws, "snapshot"))["robot"] == "r1"
        assert robot.runtime.log == []
        assert c.hub._tokens == {}, "a read-only console is no operator"
        await ws.close()


async def test_token_and_origin_are_checked_before_the_upgrade(robot):
    token = "s3cret-token-0123456789"
    async with running_console(robot.locator, token=token) as c:
        for query in ("", "?token=wrong"):
            with pytest.raises(aiohttp.WSServerHandshakeError) as exc:
                await c.http.ws_connect(f"/ws{query}")
            assert exc.value.status == 403
        with pytest.raises(aiohttp.WSServerHandshakeError) as exc:
            await c.http.ws_connect(f"/ws?token={token}", origin="http://evil.example")
        assert exc.value.status == 403
        ws = await c.http.ws_connect(f"/ws?token={token}",
                                     origin=f"http://{c.http.host}:{c.http.port}")
        assert (await recv(ws, "hello"))["type"] == "hello"
        await ws.close()
        page = await c.http.get("/")
        assert page.status == 200 and "E-STOP" in await page.text()
        assert "default-src 'self'" in page.headers["Content-Security-Policy"]


async def test_static_assets_are_served_from_the_package(console):
    for name, kind in (("app.js", "application/javascript"), ("style.css", "text/css")):
        r = await console.http.get(f"/static/{name}")
        assert r.status == 200 and r.content_type == kind
    assert (await console.http.get("/static/..%2Fserver.py")).status == 404
    assert (await console.http.get("/static/nope.js")).status == 404


async def test_poses_reach_the_page_with_trail_and_growing_coverage(robot, console):
    plan = small_plan()
    plan["camera"] = {"height_m": 0.2251, "fov_rad": 0.92412}
    plan["design"] = {"x_m": 0.0, "y_m": -0.0999, "alpha_rad": 0.0, "beta_rad": 0.5}
    pid = console.hub.plans.add(plan)
    ws = await console.http.ws_connect("/ws")
    await wait_online(ws)
    await ws.send_str(json.dumps({"type": "select", "robot": "r1"}))
    snap = await recv(ws, "snapshot")
    assert snap["coverage"] is None and snap["coverage_note"] == "no plan yet"
    await asyncio.sleep(0.3)  # let the console's subscription reach the robot
    robot.link.publish_state({"state": "row", "reason": "", "plan_id": pid})
    snap = await recv(ws, "snapshot")
    assert snap["plan_id"] == pid and snap["coverage"]["fraction"] == 0.0
    fractions = []
    for i in range(20):
        robot.link.publish_pose({"t_s": i * 0.1, "x_m": 0.5 + 0.05 * i, "y_m": 0.5,
                                 "yaw_rad": 0.0, "health": "ok"})
        msg = await recv(ws, "pose")
        assert msg["pose"]["x_m"] == pytest.approx(0.5 + 0.05 * i)
        fractions.append(msg["covered_fraction"])
    assert fractions == sorted(fractions) and fractions[-1] > fractions[0] > 0
    assert msg["trail"] == [pytest.approx(0.5 + 0.05 * 19), 0.5]
    await ws.send_str(json.dumps({"type": "select", "robot": "r1"}))
    snap = await recv(ws, "snapshot")
    assert len(snap["trail"]) == 20
    assert snap["coverage"]["fraction"] == pytest.approx(fractions[-1])
    for state, index in (("paused", 3), ("row", 3)):  # a pause and resume keep the picture
        robot.link.publish_state({"state": state, "reason": "", "plan_id": pid,
                                  "motion_index": index})
        assert (await recv(ws, "state"))["state"]["state"] == state
    for state in ("done", "aligning"):  # the same plan started again: a new picture
        robot.link.publish_state({"state": state, "reason": "", "plan_id": pid,
                                  "motion_index": 0})
    snap = await recv(ws, "snapshot")
    assert snap["trail"] == [] and snap["coverage"]["fraction"] == 0.0
    await ws.close()


async def test_an_unknown_plan_is_named_and_a_bad_sample_is_skipped(robot, console):
    ws = await console.http.ws_connect("/ws")
    await wait_online(ws)
    await ws.send_str(json.dumps({"type": "select", "robot": "r1"}))
    await recv(ws, "snapshot")
    await asyncio.sleep(0.3)
    session = robot.link.session
    session.put("raptor/r1/pose", b'{"schema": "raptor.link/1", "kind": "pose"}')
    session.put("raptor/r1/pose", b"\xff garbage")
    robot.link.publish_state({"state": "row", "reason": "", "plan_id": "0123456789abcdef"})
    snap = await recv(ws, "snapshot")
    assert "unknown to the console" in snap["coverage_note"]
    # the pose key's samples and the state key's are delivered by different subscribers:
    # the state may overtake them
    for _ in range(100):
        if console.hub.stats.bad_samples >= 2:
            break
        await asyncio.sleep(0.02)
    assert console.hub.stats.bad_samples == 2
    await ws.close()


async def test_a_plan_made_on_the_robot_is_fetched_and_drawn(robot, console):
    plan = small_plan(2.0)
    plan["camera"] = {"height_m": 0.2251, "fov_rad": 0.92412}
    plan["design"] = {"x_m": 0.0, "y_m": -0.0999, "alpha_rad": 0.0, "beta_rad": 0.5}
    pid = robot.runtime._plan(plan)  # stored on the robot only, as a replan is
    ws = await console.http.ws_connect("/ws")
    await wait_online(ws)
    await ws.send_str(json.dumps({"type": "select", "robot": "r1"}))
    await recv(ws, "snapshot")
    await asyncio.sleep(0.3)
    robot.link.publish_state({"state": "row", "reason": "", "plan_id": pid})
    snap = await recv(ws, lambda m: m.get("type") == "snapshot" and m["coverage"] is not None)
    assert snap["plan_id"] == pid and snap["plan"] is not None
    assert robot.runtime.log[-1] == ("get-plan", {"plan_id": pid})
    await ws.close()


async def test_the_page_is_told_at_once_when_the_robot_and_the_zenoh_link_go(robot, console):
    ws = await console.http.ws_connect("/ws")
    await recv(ws, lambda m: m.get("type") == "link" and m["zenoh"])
    await wait_online(ws)
    robot.task.cancel()
    seen: list = []
    await recv(ws, lambda m: m.get("type") == "link" and not m["zenoh"], seen=seen)
    robots = [m for m in seen if m["type"] == "robots"]
    assert robots and not robots[-1]["robots"][0]["online"]
    await ws.close()


async def test_an_operator_token_is_held_while_a_commanding_page_is_open(robot, console):
    ws = await console.http.ws_connect("/ws")
    await wait_online(ws)
    async with asyncio.timeout(5):
        while robot.link.stats.operators != 1:
            await asyncio.sleep(0.05)
    await ws.close()
    async with asyncio.timeout(5):
        while robot.link.stats.operators != 0:
            await asyncio.sleep(0.05)
    assert robot.link.stats.link_losses == 1


def test_a_page_that_falls_behind_gets_a_snapshot_instead_of_a_backlog():
    client = Client(ws=None, may_command=True)  # type: ignore[arg-type]
    for i in range(QUEUE_MAX + 5):
        client.offer(f"m{i}")
    assert client.dropped == QUEUE_MAX
    items = [client.queue.get_nowait() for _ in range(client.queue.qsize())]
    assert items[0] == "resync" and items[1:] == [f"m{i}" for i in range(QUEUE_MAX + 1,
                                                                          QUEUE_MAX + 5)]


def test_bind_helpers():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    assert url_of("127.0.0.1", 8080, None) == "http://127.0.0.1:8080/"
    assert url_of("::", 9, "t") == "http://[::]:9/?token=t"
    assert Console.__doc__


async def test_planning_requests_without_a_planner_or_a_plan_are_answered(robot, console):
    ws = await console.http.ws_connect("/ws")
    await ws.send_str(json.dumps({"type": "design", "id": 1, "index": 0}))
    err = await recv(ws, "error")
    assert err["id"] == 1 and err["error"]["code"] == "not-found"
    await ws.send_str(json.dumps({"type": "upload", "id": 2, "robot": "r1", "index": 3}))
    reply = await recv(ws, "reply")
    assert reply["id"] == 2 and reply["error"]["code"] == "not-found"
    await ws.send_str(json.dumps({"type": "plan", "id": 3, "request": {"pop": 4}}))
    await ws.send_str(json.dumps({"type": "plan", "id": 4, "request": {"pop": 4}}))
    busy = await recv(ws, lambda m: m.get("id") == 4)
    assert busy["error"]["code"] == "busy"
    err = await recv(ws, lambda m: m.get("id") == 3, timeout_s=10)
    assert err["error"]["code"] == "unreachable" and "planner" in err["error"]["reason"]
    assert robot.runtime.log == []
    await ws.close()


async def test_the_planner_service_is_asked_with_progress_and_its_refusals_shown():
    from tests.link.test_planner_service import service

    async with service("tests.console.fake_planner:plan_request", workers=1) as (
            _svc, _session, locator), running_console(locator) as c:
        ws = await c.http.ws_connect("/ws")
        await ws.send_str(json.dumps({"type": "plan", "id": 1, "request": {"gens": 12}}))
        seen: list = []
        result = await recv(ws, "plan-result", timeout_s=20, seen=seen)
        progress = [m["fraction"] for m in seen if m["type"] == "progress"]
        assert progress and progress == sorted(progress)
        assert result["id"] == 1 and result["front"] == [] and result["index"] == 0
        assert result["plan"]["motions"][0]["row"] == 0
        assert result["coverage"] is None, "the fake planner's plan names no camera"
        await ws.send_str(json.dumps({"type": "plan", "id": 2, "request": {"pop": 0}}))
        err = await recv(ws, "error", timeout_s=20)
        assert err["id"] == 2 and err["error"]["code"] == "bad-request"
        assert err["error"]["reason"] == ("planner refused: pop: must be an integer in "
                                          "[1, 100000], got 0")
        await ws.close()


async def test_a_failure_inside_the_handler_is_answered_and_the_page_stays_connected(console):
    ws = await console.http.ws_connect("/ws")
    real = console.console.handle
    calls = []

    def broken(client, data, tg):
        calls.append(data)
        if len(calls) == 1:
            raise RuntimeError("boom")
        return real(client, data, tg)

    console.console.handle = broken
    await ws.send_str('{"type": "ping", "id": 1}')
    err = await recv(ws, "error")
    assert err["error"] == {"code": "internal", "reason": "RuntimeError: boom"}
    await ws.send_str('{"type": "ping", "id": 2}')
    assert (await recv(ws, "pong"))["id"] == 2
    await ws.close()


async def test_a_page_that_goes_takes_its_requests_with_it():
    from tests.link.test_planner_service import service

    async with service("tests.console.fake_planner:plan_request", workers=1) as (
            _svc, _session, locator), running_console(locator) as c:
        ws = await c.http.ws_connect("/ws")
        await ws.send_str(json.dumps({"type": "plan", "id": 1, "request": {"gens": 200}}))
        await recv(ws, "progress", timeout_s=10)
        await ws.close()
        async with asyncio.timeout(2):  # not the 10 s the planner still needs
            while c.console.clients:
                await asyncio.sleep(0.02)
