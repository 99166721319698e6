"""Operator commands on the control core: argument checking and the core calls behind each verb.

The verbs and their arguments are documented in :mod:`raptor.runtime.api`. Every bad input is a
:class:`CommandError` (``bad-request`` for malformed arguments — unknown fields, wrong types, a
plan that does not parse or does not fit the bed; ``invalid-state`` when the mission state does
not allow it; ``not-found`` for an unknown verb or plan id). Nothing here blocks or reads a
clock: each command changes the core's state at ``now_s`` (the caller's loop time) and returns;
the control loop acts on it at its next tick — except ``estop``, whose reply the shell holds
until the controllers acknowledged the cut (:meth:`raptor.runtime.app.Runtime.handle_command`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from raptor.errors import PlanError
from raptor.mission.machine import AT_REST, MissionStateError, State
from raptor.plan import Plan, plan_hash
from raptor.runtime.api import COMMANDS, VERBS, ArgKind, CommandError, ErrorCode
from raptor.runtime.core import ControlCore


@dataclass(frozen=True)
class _Call:
    """One command being served: the core, the loop time it arrived, the status reader."""

    core: ControlCore
    now_s: float
    status: Callable[[], dict[str, Any]]

def _check_args(verb: str, args: dict[str, Any]) -> dict[str, Any]:
    """``args`` against the verb's row of :data:`raptor.runtime.api.COMMANDS`."""
    allowed = COMMANDS[verb]
    for key, value in args.items():
        arg = allowed.get(key)
        if arg is None:
            names = ", ".join(sorted(allowed)) or "none"
            raise CommandError(ErrorCode.BAD_REQUEST,
                               f"{verb}: unknown field {key!r} (allowed: {names})")
        ok = {
            ArgKind.NUMBER: isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value),
            ArgKind.STRING: isinstance(value, str),
            ArgKind.BOOLEAN: isinstance(value, bool),
            ArgKind.OBJECT: isinstance(value, dict),
        }[arg.kind]
        if not ok:
            raise CommandError(ErrorCode.BAD_REQUEST, f"{verb}: field {key!r} must be a "
                                                      f"{arg.kind.value}, got {value!r:.60}")
    missing = [k for k, arg in allowed.items() if arg.required and k not in args]
    if missing:
        raise CommandError(ErrorCode.BAD_REQUEST, f"{verb}: missing {', '.join(missing)}")
    return args


def _parse_plan(rt: ControlCore, doc: dict[str, Any]) -> Plan:
    """The plan, checked against the robot's bed (:meth:`raptor.runtime.ceiling.Ceiling.
    check_plan`: the rectangle, or the bed's polygons and hash)."""
    try:
        plan = rt.ceiling.parse(doc)
        rt.ceiling.check_plan(plan)
    except PlanError as exc:
        raise CommandError(ErrorCode.BAD_REQUEST, f"plan: {exc}") from exc
    return plan


def _reply(rt: ControlCore, **extra: Any) -> dict[str, Any]:
    return {"state": rt.mission.state.value, "reason": rt.mission.reason, **extra}


def _status(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    _check_args("status", args)
    return call.status()


def _plan(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    rt = call.core
    _check_args("plan", args)
    plan = _parse_plan(rt, args["plan"])
    pid = rt.store_plan(plan)
    return _reply(rt, plan_id=pid, n_rows=plan.n_rows, path_length_m=plan.path_length_m)


def _start(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    rt = call.core
    _check_args("start", args)
    if "plan" in args and "plan_id" in args:
        raise CommandError(ErrorCode.BAD_REQUEST, "start: give 'plan' or 'plan_id', not both")
    if rt.estimator is None:
        raise CommandError(ErrorCode.INVALID_STATE,
                           "start: no pose yet (waiting for the controllers and a beacon fix)")
    plan: Plan | None
    if "plan" in args:
        plan = _parse_plan(rt, args["plan"])
    elif "plan_id" in args:
        plan = rt.plans.get(args["plan_id"])
        if plan is None:
            raise CommandError(ErrorCode.NOT_FOUND, f"start: no plan {args['plan_id']!r}")
    elif rt.plan is not None:
        plan = rt.plan
    else:
        raise CommandError(ErrorCode.NOT_FOUND, "start: no plan loaded (upload one first)")
    if rt.mission.state not in (State.IDLE, State.DONE):
        raise CommandError(ErrorCode.INVALID_STATE,
                           f"start: not allowed in state {rt.mission.state.value} (stop first)")
    pid = rt.store_plan(plan)
    entry = rt.resumable_entry(plan) if args.get("resume", True) else None
    try:
        rt.start_plan(plan, call.now_s, resume_from=entry)
    except MissionStateError as exc:
        raise CommandError(ErrorCode.INVALID_STATE, f"start: {exc}") from exc
    except PlanError as exc:
        raise CommandError(ErrorCode.BAD_REQUEST, f"start: plan: {exc}") from exc
    return _reply(rt, plan_id=pid, resumed_at=None if entry is None else entry.resume_index)


def _mission_call(verb: str, call: Callable[[], None]) -> None:
    try:
        call()
    except MissionStateError as exc:
        raise CommandError(ErrorCode.INVALID_STATE, f"{verb}: {exc}") from exc


def _pause(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    rt = call.core
    _check_args("pause", args)
    reason = args.get("reason") or "operator pause"
    _mission_call("pause", lambda: rt.mission.pause(call.now_s, reason[:200]))
    return _reply(rt)


def _resume(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    rt = call.core
    _check_args("resume", args)
    if rt.mission.state is State.ESTOP:
        raise CommandError(ErrorCode.INVALID_STATE,
                           "resume: e-stop is latched; send stop to release it, then start "
                           "(the journal resumes after the last completed row)")
    _mission_call("resume", lambda: rt.resume(call.now_s))
    return _reply(rt)


def _stop(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    _check_args("stop", args)
    call.core.mission.stop(call.now_s)
    return _reply(call.core)


def _estop(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    _check_args("estop", args)
    call.core.estop(call.now_s, (args.get("reason") or "operator e-stop")[:200])
    return _reply(call.core)


def _set_pose(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    rt = call.core
    _check_args("set-pose", args)
    if rt.mission.state not in AT_REST:
        raise CommandError(ErrorCode.INVALID_STATE,
                           f"set-pose: only while nothing moves, not in {rt.mission.state.value}")
    if rt.estimator is None:
        raise CommandError(ErrorCode.INVALID_STATE, "set-pose: the estimator has not started")
    margin = rt.cfg.mission.bed_margin_m
    x, y = float(args["x_m"]), float(args["y_m"])
    bed = rt.ceiling.bed   # the rectangle, or bed_file's bed (its bounding box)
    x0, y0, x1, y1 = bed.bounds
    if not (x0 - margin <= x <= x1 + margin and y0 - margin <= y <= y1 + margin):
        raise CommandError(ErrorCode.BAD_REQUEST,
                           f"set-pose: ({x:g}, {y:g}) m is outside the {bed.length_m:g} x "
                           f"{bed.width_m:g} m bed")
    yaw = float(args["yaw_rad"])
    refusal = rt.set_pose_refusal(x, y, yaw)
    if refusal is not None:
        raise CommandError(ErrorCode.BAD_REQUEST, f"set-pose: {refusal}")
    rt.set_pose(call.now_s, x, y, yaw)
    return _reply(rt)


def _get_plan(call: _Call, args: dict[str, Any]) -> dict[str, Any]:
    """A stored plan's document, so that a console that never saw it (a replan made on the
    robot) can draw it; read only, allowed in every state. Like every reply it says the
    mission's state and reason."""
    rt = call.core
    _check_args("get-plan", args)
    if "plan_id" in args:
        pid = args["plan_id"]
        plan = rt.plans.get(pid)
        if plan is None:
            raise CommandError(ErrorCode.NOT_FOUND, f"get-plan: no plan {pid!r:.40}")
    elif rt.plan is not None:
        plan = rt.plan
        pid = plan_hash(plan)
    else:
        raise CommandError(ErrorCode.NOT_FOUND, "get-plan: no plan loaded")
    return _reply(rt, plan_id=pid, plan=plan.to_json())


HANDLERS: dict[str, Callable[[_Call, dict[str, Any]], dict[str, Any]]] = {
    "status": _status, "plan": _plan, "start": _start, "pause": _pause, "resume": _resume,
    "stop": _stop, "estop": _estop, "set-pose": _set_pose, "get-plan": _get_plan,
}


def dispatch(core: ControlCore, verb: str, args: Any, now_s: float,
             status: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """Run ``verb`` on ``core`` at loop time ``now_s``; ``status`` builds the status reply
    (it reads the device tasks, which the core does not know)."""
    handler = HANDLERS.get(verb)
    if handler is None:
        raise CommandError(ErrorCode.NOT_FOUND,
                           f"unknown command {verb!r:.40} (known: {', '.join(VERBS)})")
    if args is None:
        args = {}
    if not isinstance(args, dict):
        raise CommandError(ErrorCode.BAD_REQUEST, f"{verb}: arguments must be an object")
    return handler(_Call(core, now_s, status), args)
