"""A blocked robot's replan over real Zenoh: ``planner/replan`` on the planner service, and the
robot's blocking ask from its replan worker — the local fallback when nothing serves the key
or the planner does not answer within ``replan_timeout_s``."""

from __future__ import annotations

import asyncio
import time

import pytest

from raptor.bed import rectangle
from raptor.link import codec
from raptor.link.client import ask
from raptor.link.config import open_session
from raptor.link.errors import RemoteError
from raptor.link.keys import planner_replan
from raptor.plan import Pose2D, Straight, plan_from_json
from raptor.runtime.blocked_replan import ReplanRequest, run_replan
from tests.footprint.test_replan import BOX, with_keepout
from tests.link.conftest import client_settings, running_robot
from tests.link.test_planner_service import service
from tests.mission.util import three_rows


def request(timeout_s: float) -> ReplanRequest:
    return ReplanRequest(1, 10.0, three_rows(), 0, Pose2D(1.18, 0.35, 0.0),
                         with_keepout(rectangle(3.0, 1.8), *BOX), (), 0, True, timeout_s)


async def test_nothing_serves_the_key_so_the_robot_replans_locally_at_once():
    async with running_robot() as r:
        t0 = time.monotonic()
        res = await asyncio.to_thread(run_replan, request(20.0), r.link.ask_replan)
        assert time.monotonic() - t0 < 5.0
    assert res.source == "local" and res.plan is not None
    assert res.note == "planner service: no planner answered on raptor/planner/replan"


async def test_a_planner_that_does_not_answer_in_time_is_given_up_for_the_local_replan():
    async with running_robot() as r:
        held: list = []
        session = await asyncio.to_thread(open_session, client_settings(r.locator))
        try:
            silent = session.declare_queryable(planner_replan(), held.append)
            await asyncio.sleep(0.5)        # the declaration reaches the robot
            t0 = time.monotonic()
            res = await asyncio.to_thread(run_replan, request(0.8), r.link.ask_replan)
            waited_s = time.monotonic() - t0
            silent.undeclare()
        finally:
            for q in held:
                q.drop()
            session.close()
    assert held, "the query never reached the silent planner"
    assert 0.7 <= waited_s < 5.0, waited_s
    assert res.source == "local"
    assert res.note == "planner service: no plan from raptor/planner/replan within 0.8 s"


async def test_the_planner_service_answers_a_replan_and_names_a_bad_field():
    async with service("tests.link.fake_planner:plan_request", workers=1) as (_, session, _l):
        doc = request(20.0).service_json()
        plan = plan_from_json(await ask(session, planner_replan(), codec.encode(doc), 60))
        rows = [m.row for m in plan.motions if isinstance(m, Straight) and m.row is not None]
        assert rows == [0, 1, 2]
        with pytest.raises(RemoteError) as info:
            await ask(session, planner_replan(), codec.encode({**doc, "blocked_index": -1}), 60)
        assert info.value.code == "bad-request"
        assert info.value.reason.startswith("blocked_index: must be a motion index")
