"""The command seam: every bad input is a typed CommandError, never a crash."""

from __future__ import annotations

import json
import math

import pytest

from raptor.estimation import PoseEstimator
from raptor.runtime.api import VERBS, CommandError, ErrorCode
from raptor.runtime.app import Runtime
from raptor.runtime.commands import HANDLERS
from raptor.runtime.notify import Notifier
from tests.mission.util import two_row_plan
from tests.runtime.harness import make_config


@pytest.fixture
def rt(tmp_path):
    return Runtime(make_config(tmp_path, tmp_path / "dev"), notifier=Notifier({}),
                   journal_fsync=False)


def _with_pose(rt: Runtime) -> Runtime:
    rt.core.estimator = PoseEstimator(rt.cfg.estimator, 0.0, (0.3, 0.3, 0.0))
    return rt


async def _err(rt: Runtime, verb: str, args) -> CommandError:
    with pytest.raises(CommandError) as info:
        await rt.handle_command(verb, args)
    assert "\n" not in info.value.reason
    return info.value


def test_every_verb_has_a_handler():
    assert set(HANDLERS) == set(VERBS)


async def test_unknown_verb_and_non_object_args(rt):
    assert (await _err(rt, "fly", {})).code is ErrorCode.NOT_FOUND
    assert (await _err(rt, "pause", [1, 2])).code is ErrorCode.BAD_REQUEST
    assert (await _err(rt, "status", {"verbose": True})).code is ErrorCode.BAD_REQUEST


async def test_plan_upload_validates_and_stores(rt, tmp_path):
    bad = await _err(rt, "plan", {"plan": {"schema": "nope"}})
    assert bad.code is ErrorCode.BAD_REQUEST and "schema" in bad.reason
    assert (await _err(rt, "plan", {})).code is ErrorCode.BAD_REQUEST
    assert (await _err(rt, "plan", {"plan": "x"})).code is ErrorCode.BAD_REQUEST
    too_big = two_row_plan(length_m=5.0).to_json()
    err = await _err(rt, "plan", {"plan": too_big})
    assert err.code is ErrorCode.BAD_REQUEST and "5 x 1 m bed" in err.reason
    outside = {**two_row_plan(length_m=5.0).to_json(), "bed": {"length_m": 2, "width_m": 1}}
    err = await _err(rt, "plan", {"plan": outside})
    assert err.code is ErrorCode.BAD_REQUEST and "outside" in err.reason
    reply = await rt.handle_command("plan", {"plan": two_row_plan().to_json()})
    assert reply["n_rows"] == 2 and len(reply["plan_id"]) == 16
    stored = json.loads((tmp_path / "state" / "plan.json").read_text())
    assert stored["motions"] == two_row_plan().to_json()["motions"]


async def test_start_needs_a_pose_a_plan_and_the_right_state(rt):
    err = await _err(rt, "start", {})
    assert err.code is ErrorCode.INVALID_STATE and "no pose yet" in err.reason
    _with_pose(rt)
    assert (await _err(rt, "start", {})).code is ErrorCode.NOT_FOUND
    assert (await _err(rt, "start", {"plan_id": "0123"})).code is ErrorCode.NOT_FOUND
    assert (await _err(rt, "start", {"resume": "yes"})).code is ErrorCode.BAD_REQUEST
    reply = await rt.handle_command("start", {"plan": two_row_plan().to_json()})
    assert reply["state"] == "aligning" and reply["resumed_at"] is None
    assert (await _err(rt, "start", {})).code is ErrorCode.INVALID_STATE
    assert (await rt.handle_command("pause", {"reason": "coffee"}))["reason"] == "coffee"
    assert (await rt.handle_command("resume", {}))["state"] == "aligning"


async def test_estop_latches_and_set_pose_rules(rt):
    _with_pose(rt)
    await rt.handle_command("start", {"plan": two_row_plan().to_json()})
    err = await _err(rt, "set-pose", {"x_m": 1.0, "y_m": 0.5, "yaw_rad": 0.0})
    assert err.code is ErrorCode.INVALID_STATE  # not while moving
    assert (await rt.handle_command("estop", {}))["state"] == "estop"
    err = await _err(rt, "resume", {})
    assert err.code is ErrorCode.INVALID_STATE and "latched" in err.reason
    assert (await _err(rt, "set-pose", {"x_m": 1.0})).code is ErrorCode.BAD_REQUEST
    err = await _err(rt, "set-pose", {"x_m": 9.0, "y_m": 0.5, "yaw_rad": 0.0})
    assert err.code is ErrorCode.BAD_REQUEST and "outside" in err.reason
    err = await _err(rt, "set-pose", {"x_m": math.nan, "y_m": 0.5, "yaw_rad": 0.0})
    assert err.code is ErrorCode.BAD_REQUEST
    await rt.handle_command("set-pose", {"x_m": 1.0, "y_m": 0.5, "yaw_rad": 1.0})
    assert rt.estimator.estimate(1.0).x_m == pytest.approx(1.0, abs=1e-6)
    assert (await rt.handle_command("stop", {}))["state"] == "idle"


async def test_status_is_json(rt):
    status = await rt.handle_command("status", {})
    assert status["state"] == "idle" and status["pose"] is None
    json.dumps(status)


async def test_a_plan_made_for_a_larger_bed_is_refused_with_both_sizes(rt):
    doc = {**two_row_plan().to_json(), "bed": {"length_m": 10.0, "width_m": 10.0}}
    err = await _err(rt, "plan", {"plan": doc})  # every point inside the 2 x 1 m bed
    assert err.code is ErrorCode.BAD_REQUEST
    assert err.reason == ("plan: made for a 10 x 10 m bed, larger than the configured "
                          "2 x 1 m bed")
    smaller = {**two_row_plan().to_json(), "bed": {"length_m": 1.9, "width_m": 1.0}}
    assert (await rt.handle_command("plan", {"plan": smaller}))["n_rows"] == 2


async def test_get_plan_returns_the_current_or_a_stored_plan(rt):
    err = await _err(rt, "get-plan", {})
    assert err.code is ErrorCode.NOT_FOUND and "no plan loaded" in err.reason
    first = two_row_plan()
    pid = (await rt.handle_command("plan", {"plan": first.to_json()}))["plan_id"]
    second = two_row_plan(length_m=1.5)
    pid2 = (await rt.handle_command("plan", {"plan": second.to_json()}))["plan_id"]
    assert pid2 != pid
    current = await rt.handle_command("get-plan", {})
    state = {"state": rt.mission.state.value, "reason": rt.mission.reason}
    assert current == {**state, "plan_id": pid2, "plan": second.to_json()}
    older = await rt.handle_command("get-plan", {"plan_id": pid})
    assert older == {**state, "plan_id": pid, "plan": first.to_json()}
    json.dumps(older)
    err = await _err(rt, "get-plan", {"plan_id": "0123456789abcdef"})
    assert err.code is ErrorCode.NOT_FOUND and "0123456789abcdef" in err.reason
    assert (await _err(rt, "get-plan", {"plan_id": 7})).code is ErrorCode.BAD_REQUEST
    assert (await _err(rt, "get-plan", {"id": pid})).code is ErrorCode.BAD_REQUEST
