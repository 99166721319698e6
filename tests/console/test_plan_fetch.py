"""The hub asks the robot (``get-plan``) for a plan a status names that the console never saw
(a replan the robot made around an obstacle), once per plan id; the command sender is faked at
the hub's seam (:meth:`raptor.console.hub.Hub.command`), the samples are real link messages."""

from __future__ import annotations

import asyncio
from typing import Any

from raptor.console.hub import Hub, PlanLibrary
from raptor.link import codec
from raptor.link.config import Mode, ZenohSettings
from raptor.link.errors import RemoteError
from tests.link.mini_runtime import small_plan


def _plan(length_m: float) -> dict[str, Any]:
    return {**small_plan(length_m), "camera": {"height_m": 0.2251, "fov_rad": 0.92412},
            "design": {"x_m": 0.0, "y_m": -0.0999, "alpha_rad": 0.0, "beta_rad": 0.5}}


class FakeRobot:
    """Answers ``get-plan`` from its stored plans like the runtime; records every ask."""

    def __init__(self, plans: list[dict[str, Any]]) -> None:
        self.plans = {PlanLibrary.plan_id(doc): doc for doc in plans}
        self.asked: list[tuple[str, str, dict[str, Any]]] = []

    async def command(self, robot: str, verb: str, args: dict[str, Any]) -> dict[str, Any]:
        self.asked.append((robot, verb, args))
        codec.check_command(verb, args)
        await asyncio.sleep(0)
        doc = self.plans.get(args["plan_id"])
        if doc is None:
            raise RemoteError("not-found", f"get-plan: no plan {args['plan_id']!r}")
        return {"plan_id": args["plan_id"], "plan": doc}


def _hub(fake: FakeRobot, known: tuple[dict[str, Any], ...] = ()) -> tuple[Hub, list]:
    hub = Hub(ZenohSettings(mode=Mode.CLIENT, connect=("tcp/127.0.0.1:1",)), "raptor")
    for doc in known:
        hub.plans.add(doc)
    hub.command = fake.command  # type: ignore[method-assign]
    sent: list[tuple[str | None, dict[str, Any]]] = []
    hub.emit = lambda robot, msg: sent.append((robot, msg))
    return hub, sent


_seq = iter(range(10_000))


def _state(hub: Hub, pid: str, state: str = "row", motion_index: int = 5) -> None:
    hub._on_sample("raptor/r1/state", codec.encode_message(
        "state", "r1", next(_seq), {"state": state, "reason": "", "plan_id": pid,
                                    "motion_index": motion_index}))


def _pose(hub: Hub, x_m: float) -> None:
    hub._on_sample("raptor/r1/pose", codec.encode_message(
        "pose", "r1", next(_seq), {"t_s": 0.0, "x_m": x_m, "y_m": 0.5, "yaw_rad": 0.0,
                                   "health": "ok"}))


async def _settle() -> None:
    for _ in range(5):
        await asyncio.sleep(0)


async def test_a_replanned_plan_is_fetched_once_and_drawn_with_its_coverage():
    original, replanned = _plan(3.0), _plan(2.0)
    fake = FakeRobot([original, replanned])
    hub, sent = _hub(fake, known=(original,))
    pid, new_pid = PlanLibrary.plan_id(original), PlanLibrary.plan_id(replanned)
    async with asyncio.TaskGroup() as tasks:
        hub._tasks = tasks
        _state(hub, pid)
        _pose(hub, 0.6)
        view = hub.views["r1"]
        assert view.coverage is not None and not fake.asked
        _state(hub, new_pid)  # the robot replanned around an obstacle
        assert view.plan_id == new_pid and view.coverage is None
        assert "asking r1 for it" in view.coverage_note
        _state(hub, new_pid)  # asked once, not per status
        await _settle()
    assert fake.asked == [("r1", "get-plan", {"plan_id": new_pid})]
    assert view.plan is not None and view.coverage is not None and view.coverage_note == ""
    assert hub.plans.get(new_pid) == replanned
    snaps = [m for _, m in sent if m["type"] == "snapshot"]
    assert snaps[-1]["plan_id"] == new_pid and snaps[-1]["coverage"] is not None
    _pose(hub, 0.9)
    assert view.coverage.fraction > 0


async def test_a_plan_the_robot_does_not_send_is_named_and_not_asked_again():
    fake = FakeRobot([])
    hub, sent = _hub(fake)
    async with asyncio.TaskGroup() as tasks:
        hub._tasks = tasks
        _state(hub, "0123456789abcdef")
        await _settle()
        view = hub.views["r1"]
        note = view.coverage_note
        assert "unknown to the console and r1 did not send it (not-found" in note, note
        assert sent[-1][1]["type"] == "snapshot" and sent[-1][1]["coverage_note"] == note
        _state(hub, "fedcba9876543210")
        _state(hub, "0123456789abcdef")
        await _settle()
    assert [a[2]["plan_id"] for a in fake.asked] == ["0123456789abcdef", "fedcba9876543210"]
    assert "did not send it" in hub.views["r1"].coverage_note


async def test_a_plan_id_that_cannot_be_sent_is_named_and_the_hub_keeps_running():
    hub, _ = _hub(FakeRobot([]))
    async with asyncio.TaskGroup() as tasks:
        hub._tasks = tasks
        _state(hub, "x" * 300)
        await _settle()
    assert "did not send it (get-plan.plan_id: must be a string of at most 200" in \
        hub.views["r1"].coverage_note


async def test_a_reply_with_another_plan_is_not_taken():
    other = _plan(2.0)
    fake = FakeRobot([])
    fake.plans["0123456789abcdef"] = other
    hub, _ = _hub(fake)
    async with asyncio.TaskGroup() as tasks:
        hub._tasks = tasks
        _state(hub, "0123456789abcdef")
        await _settle()
    view = hub.views["r1"]
    assert view.coverage is None and "sent another plan" in view.coverage_note
