"""The robot link over a real Zenoh session on loopback, with a small real handler."""

from __future__ import annotations

import asyncio
import contextlib
import json

import pytest
import zenoh

from raptor.link import codec
from raptor.link.client import NoReply, ask
from raptor.link.config import open_session
from raptor.link.errors import RemoteError
from raptor.link.keys import RobotKeys
from tests.link.conftest import client_settings, running_robot
from tests.link.mini_runtime import small_plan

KEYS = RobotKeys("r1")


async def command(session, verb: str, args: dict | None = None, raw: bytes | None = None,
                  key: str | None = None) -> dict:
    payload = raw if raw is not None else codec.encode_request(verb, args)
    return await ask(session, key or KEYS.cmd(verb), payload, timeout_s=3.0)


async def test_status_round_trip(robot, client):
    result = await command(client, "status")
    assert result["state"] == "idle"
    assert result["pose"] == {"x_m": 0.5, "y_m": 0.5, "yaw_rad": 0.0}


async def test_mission_commands_change_state(robot, client):
    up = await command(client, "plan", {"plan": small_plan()})
    pid = up["plan_id"]
    assert (await command(client, "start", {"plan_id": pid}))["state"] == "running"
    assert (await command(client, "pause", {"reason": "coffee"}))["reason"] == "coffee"
    assert (await command(client, "resume"))["state"] == "running"
    assert (await command(client, "estop"))["state"] == "estop"
    assert (await command(client, "stop"))["state"] == "idle"
    await command(client, "set-pose", {"x_m": 1, "y_m": 1.5, "yaw_rad": 0.25})
    assert robot.runtime.pose == {"x_m": 1.0, "y_m": 1.5, "yaw_rad": 0.25}
    assert [v for v, _ in robot.runtime.log] == ["plan", "start", "pause", "resume", "estop",
                                                 "stop", "set-pose"]


async def test_empty_payload_means_no_arguments(robot, client):
    assert (await command(client, "status", raw=b""))["state"] == "idle"


@pytest.mark.parametrize(("verb", "raw", "fragment"), [
    ("pause", b"{not json", "not UTF-8 JSON"),
    ("pause", b"\xff\xfe", "not UTF-8 JSON"),
    ("pause", b"[1, 2]", "must be a JSON object"),
    ("pause", b'{"reason": "x"}', "schema"),
    ("pause", b'{"schema": "raptor.link/0"}', "schema"),
    ("pause", b'{"schema": "raptor.link/1", "reasn": "typo"}', "unknown field"),
    ("set-pose", b'{"schema": "raptor.link/1", "x_m": "1", "y_m": 0, "yaw_rad": 0}',
     "must be a number"),
    ("set-pose", b'{"schema": "raptor.link/1", "x_m": true, "y_m": 0, "yaw_rad": 0}',
     "must be a number"),
    ("set-pose", b'{"schema": "raptor.link/1", "x_m": 1, "y_m": 0}', "missing"),
    ("set-pose", b'{"schema": "raptor.link/1", "x_m": NaN, "y_m": 0, "yaw_rad": 0}',
     "must be a number"),
    ("start", b'{"schema": "raptor.link/1", "plan": {}, "plan_id": "x"}', "at most one"),
])
async def test_bad_requests_get_bad_request_replies(robot, client, verb, raw, fragment):
    with pytest.raises(RemoteError) as info:
        await command(client, verb, raw=raw)
    assert info.value.code == "bad-request"
    assert fragment in info.value.reason
    assert robot.runtime.log == []          # refused before the runtime saw it
    assert (await command(client, "status"))["state"] == "idle"   # and the robot still serves


async def test_plan_that_does_not_fit_the_bed_is_refused(robot, client):
    with pytest.raises(RemoteError) as info:
        await command(client, "plan", {"plan": small_plan(length_m=5.0)})
    assert info.value.code == "bad-request"
    assert "outside the configured 4.0 x 2.0 m bed" in info.value.reason


async def test_handler_errors_carry_their_code(robot, client):
    with pytest.raises(RemoteError) as info:
        await command(client, "resume")
    assert (info.value.code, info.value.reason) == (
        "invalid-state", "resume: not allowed in state idle")
    with pytest.raises(RemoteError) as info:
        await command(client, "start", {"plan_id": "nope"})
    assert info.value.code == "not-found"


async def test_unknown_verb_is_not_found(robot, client):
    with pytest.raises(RemoteError) as info:
        await command(client, "status", key="raptor/r1/cmd/dance")
    assert info.value.code == "not-found"


async def test_other_robot_does_not_answer(robot, client):
    with pytest.raises(NoReply):
        await ask(client, RobotKeys("r2").cmd("status"), b"", timeout_s=0.5)


async def test_publications_carry_envelope_and_counters(robot, client):
    loop = asyncio.get_running_loop()
    got: asyncio.Queue[bytes] = asyncio.Queue()
    sub = client.declare_subscriber(
        "raptor/r1/*", lambda s: loop.call_soon_threadsafe(got.put_nowait, s.payload.to_bytes()))
    try:
        await wait_for_subscriber(robot.link, client)
        robot.link.publish_pose({"t_s": 1.0, "x_m": 1.25, "y_m": 0.5, "yaw_rad": 0.1})
        robot.link.publish_telemetry({"t_s": 1.0, "battery_v": {"front": 12.1}})
        pose = codec.decode_message(await asyncio.wait_for(got.get(), 3), "pose")
        telemetry = codec.decode_message(await asyncio.wait_for(got.get(), 3), "telemetry")
    finally:
        sub.undeclare()
    assert pose.robot == "r1" and pose.fields["x_m"] == 1.25
    assert telemetry.fields["battery_v"] == {"front": 12.1}
    assert telemetry.fields["link"]["published"] == 1   # the counters as the pose left


async def wait_for_subscriber(link, client) -> None:
    """Wait until the client's subscriber has propagated to the robot (stack notes §1.3)."""
    for _ in range(150):
        if link._publishers["pose"].matching_status.matching:
            return
        await asyncio.sleep(0.02)
    raise AssertionError("subscriber never matched")


async def test_publishing_never_raises_and_counts_failures(robot):
    robot.link.publish_pose({"x_m": float("nan")})   # not JSON: counted, not raised
    assert robot.link.stats.publish_errors == 1


async def test_publishing_before_run_is_dropped_and_counted():
    from raptor.link.robot import ZenohRobotLink
    from tests.link.conftest import robot_settings
    link = ZenohRobotLink(KEYS, robot_settings())
    link.publish_pose({"x_m": 1.0})
    assert link.stats.not_running == 1


async def test_liveliness_token_appears_and_vanishes():
    async with running_robot("r7") as r:
        session = await asyncio.to_thread(open_session, client_settings(r.locator))
        try:
            tokens = await asyncio.to_thread(
                lambda: [str(x.ok.key_expr) for x in session.liveliness().get("raptor/*/alive",
                                                                              timeout=2)])
            assert tokens == ["raptor/r7/alive"]
            loop = asyncio.get_running_loop()
            gone = loop.create_future()

            def on_token(sample):
                if sample.kind == zenoh.SampleKind.DELETE:
                    loop.call_soon_threadsafe(lambda: gone.done() or gone.set_result(
                        str(sample.key_expr)))
            sub = session.liveliness().declare_subscriber("raptor/*/alive", on_token)
            await asyncio.sleep(0.2)
            r.task.cancel()
            assert await asyncio.wait_for(gone, 5) == "raptor/r7/alive"
            sub.undeclare()
        finally:
            session.close()


@pytest.mark.parametrize("policy", ["continue", "pause"])
async def test_link_loss_policy(policy):
    async with running_robot(link_loss=policy) as r:
        session = await asyncio.to_thread(open_session, client_settings(r.locator))
        try:
            await command(session, "plan", {"plan": small_plan()})
            await command(session, "start", {"plan": small_plan()})
            token = session.liveliness().declare_token(KEYS.operator("laptop1"))
            for _ in range(100):
                if r.link.stats.operators == 1:
                    break
                await asyncio.sleep(0.02)
            assert r.link.stats.operators == 1
            token.undeclare()
            for _ in range(100):
                if r.link.stats.link_losses == 1 and (policy == "continue"
                                                      or r.runtime.state == "paused"):
                    break
                await asyncio.sleep(0.02)
            assert r.link.stats.link_losses == 1
            assert r.runtime.state == ("paused" if policy == "pause" else "running")
            if policy == "pause":
                assert r.runtime.reason == "operator link lost"
        finally:
            session.close()


def test_payload_is_plain_json_any_client_can_send():
    body = json.loads(codec.encode_request("set-pose", {"x_m": 1, "y_m": 2, "yaw_rad": 0}))
    assert body == {"schema": "raptor.link/1", "x_m": 1, "y_m": 2, "yaw_rad": 0}


async def test_runtime_builds_the_link_from_its_config():
    import socket

    from raptor.link.robot import make_robot_link
    from raptor.runtime.api import LinkConfig
    from tests.link.mini_runtime import MiniRuntime

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = make_robot_link(LinkConfig(robot_name="r4", listen=(f"tcp/127.0.0.1:{port}",)))
    task = asyncio.create_task(link.run(MiniRuntime(link)))
    try:
        await asyncio.wait_for(link.ready.wait(), 10)
        session = await asyncio.to_thread(open_session,
                                          client_settings(f"tcp/127.0.0.1:{port}"))
        try:
            result = await ask(session, RobotKeys("r4").cmd("status"), b"", 3)
        finally:
            session.close()
        assert result["state"] == "idle"
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


class _BrokenRuntime:
    """A handler that fails in the ways a runtime bug would."""

    def __init__(self, sink) -> None:
        self.sink = sink

    async def handle_command(self, verb: str, args: dict) -> dict:
        if verb == "pause":
            await asyncio.sleep(5)
        if verb == "stop":
            return ["not", "a", "dict"]
        if verb == "estop":
            return {"t_s": float("nan")}
        raise ZeroDivisionError("boom")


async def test_runtime_failures_become_internal_errors(monkeypatch):
    import raptor.link.robot as robot_module
    monkeypatch.setattr(robot_module, "HANDLER_TIMEOUT_S", 0.2)
    async with running_robot(runtime_class=_BrokenRuntime) as r:
        session = await asyncio.to_thread(open_session, client_settings(r.locator))
        try:
            for verb, fragment in (("status", "ZeroDivisionError: boom"),
                                   ("pause", "did not answer within 0.2 s"),
                                   ("stop", "returned list"),
                                   ("estop", "ValueError")):
                with pytest.raises(RemoteError) as info:
                    await command(session, verb)
                assert info.value.code == "internal" and fragment in info.value.reason
            assert r.link.stats.command_errors == 4
        finally:
            session.close()


def test_command_budget_refills_at_its_rate():
    from raptor.link.robot import CommandBudget

    budget = CommandBudget(rate_per_s=10.0, burst=3.0)
    assert [budget.take(0.0) for _ in range(4)] == [True, True, True, False]
    assert not budget.take(0.05)
    assert budget.take(0.15)


async def test_a_command_flood_is_answered_busy_but_estop_goes_through(robot, client):
    from raptor.link.robot import CommandBudget

    robot.link.budget = CommandBudget(rate_per_s=5.0, burst=5.0)
    results = await asyncio.gather(*(command(client, "status") for _ in range(30)),
                                   return_exceptions=True)
    busy = [r for r in results if isinstance(r, RemoteError) and r.code == "busy"]
    ok = [r for r in results if isinstance(r, dict)]
    assert len(busy) >= 20 and 5 <= len(ok) <= 10
    assert robot.link.stats.busy == len(busy)
    assert (await command(client, "estop"))["state"] == "estop"


async def test_a_wildcard_query_keeps_its_verb(robot, client):
    result = await command(client, "status", key="raptor/*/cmd/status")
    assert result["state"] == "idle"
    with pytest.raises(RemoteError) as info:
        await command(client, "status", key="raptor/r1/cmd/*")
    assert info.value.code == "not-found"
    assert "names no single command" in info.value.reason and "None" not in info.value.reason


async def test_start_with_a_plan_request_and_no_planner_says_so(robot, client):
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    with pytest.raises(RemoteError) as info:
        await command(client, "start", {"plan_request": {"bed": {"length_m": 2, "width_m": 1}}})
    assert loop.time() - t0 < 5
    assert info.value.code == "internal"
    assert "no planner answered on raptor/planner/plan" in info.value.reason
    assert "300 s" not in info.value.reason
    assert robot.link.stats.command_errors == 1 and robot.link.stats.bad_requests == 0


async def test_a_burst_reaches_the_runtime_one_command_per_loop_iteration(robot, client):
    """So a due control tick waits behind one command at most, not behind a whole burst."""
    from raptor.link.robot import CommandBudget

    robot.link.budget = CommandBudget(rate_per_s=1000.0, burst=1000.0)  # all 40 reach it
    loop = asyncio.get_running_loop()
    iteration, counting = [0], [True]

    def count() -> None:
        iteration[0] += 1
        if counting[0]:
            loop.call_soon(count)

    seen: list[int] = []
    handle = robot.runtime.handle_command

    async def recording(verb, args):
        seen.append(iteration[0])
        return await handle(verb, args)

    robot.runtime.handle_command = recording
    loop.call_soon(count)
    try:
        results = await asyncio.gather(*(command(client, "status") for _ in range(40)))
    finally:
        counting[0] = False
    assert len(results) == 40 and len(seen) == 40
    assert len(set(seen)) == 40, f"{40 - len(set(seen))} commands shared a loop iteration"
