"""``raptor ctl --robot NAME VERB``: command and watch a robot over Zenoh.

Exit codes, for scripts:

* 0 — done (the robot answered ``ok``; ``watch`` ended normally)
* 1 — the robot (or planner) refused: the error code and reason are printed
* 2 — usage error (bad option), nothing was sent
* 3 — not reachable: no session to the endpoint, or no answer within ``--timeout``
* 4 — not permitted: the robot is online (its liveliness token is visible) but the command got
  no answer — what an access-control list that denies this identity looks like
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import sys
from typing import Any

from raptor.errors import PlanError, UsageError
from raptor.link.cli_common import DEFAULT_ENDPOINT, add_link_arguments, settings_from_args
from raptor.link.config import Mode

COMMAND_TIMEOUT_S = 3.0
PLAN_TIMEOUT_S = 600.0
EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_UNREACHABLE, EXIT_DENIED = 0, 1, 2, 3, 4
ROBOT_VERBS = ("status", "watch", "start", "pause", "resume", "stop", "estop", "upload",
               "set-pose")


def _common(p: argparse.ArgumentParser, default: object) -> None:
    p.add_argument("--robot", metavar="NAME", default=default,
                   help="the robot's name (all verbs except plan)")
    p.add_argument("--timeout", type=float, default=default, metavar="S",
                   help="seconds to wait for an answer (default 3; plan and start "
                        "--plan-request: 600)")
    p.add_argument("--json", action="store_true", default=default,
                   help="print replies and updates as JSON")


def add_arguments(p: argparse.ArgumentParser) -> None:
    _common(p, None)
    add_link_arguments(p, listen=False, connect=True)
    # the same options are accepted after the verb too (``raptor ctl status --robot r1``)
    after = argparse.ArgumentParser(add_help=False)
    _common(after, argparse.SUPPRESS)
    sub = p.add_subparsers(dest="verb", metavar="VERB", required=True)

    def verb(name: str, help: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, parents=[after], help=help)

    verb("status", help="print the robot's state, pose and health (without --robot: list "
                        "the robots online)")
    w = verb("watch", help="live view of state, pose and health")
    w.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    w.add_argument("--count", type=int, metavar="N", help="stop after N updates")
    s = verb("start", help="start a mission")
    src = s.add_mutually_exclusive_group()
    src.add_argument("--plan", metavar="FILE", help="a plan file (raptor plan --out)")
    src.add_argument("--plan-id", metavar="ID", help="a plan uploaded before")
    src.add_argument("--plan-request", metavar="FILE",
                     help="a planner request (JSON): the robot asks the planner service")
    s.add_argument("--no-resume", action="store_true",
                   help="start from the first motion even if a journal exists")
    for name, text in (("pause", "pause the mission (holds position)"),
                       ("estop", "emergency stop: cut the motors (latched)")):
        v = verb(name, help=text)
        v.add_argument("--reason", help="recorded with the state")
    verb("resume", help="resume a paused mission")
    verb("stop", help="bring the robot to rest; releases an e-stop")
    u = verb("upload", help="upload a plan file as the robot's current plan")
    u.add_argument("file", metavar="FILE")
    sp = verb("set-pose", help="reset the estimator's pose (robot at rest)")
    sp.add_argument("x_m", type=float)
    sp.add_argument("y_m", type=float)
    sp.add_argument("yaw_rad", type=float)
    pl = verb("plan", help="ask the planner service for a plan")
    pl.add_argument("--request", metavar="FILE", help="request fields as JSON (see docs/link.md)")
    pl.add_argument("--bed", metavar="LxB", help="bed size in metres, e.g. 4x2")
    pl.add_argument("--model", choices=("ceiling", "paper", "true"))
    pl.add_argument("--algorithm", choices=("nsga2", "moead"))
    pl.add_argument("--pop", type=int)
    pl.add_argument("--gens", type=int)
    pl.add_argument("--seed", type=int)
    pl.add_argument("--out", metavar="FILE", help="write the plan here")
    pl.add_argument("--upload", action="store_true", help="upload it to --robot")


def run(args: argparse.Namespace) -> int:
    listing = args.verb == "status" and not args.robot
    if ((args.verb in ROBOT_VERBS and not listing) or (args.verb == "plan" and args.upload)) \
            and not args.robot:
        raise UsageError("--robot", f"needed for {args.verb}")
    if args.timeout is None:
        planning = args.verb == "plan" or (args.verb == "start" and args.plan_request)
        args.timeout = PLAN_TIMEOUT_S if planning else COMMAND_TIMEOUT_S
    if not (0 < args.timeout <= 3600):
        raise UsageError("--timeout", f"must be in (0, 3600] seconds, got {args.timeout:g}")
    from raptor.link.keys import RobotKeys

    settings, prefix = settings_from_args(args, Mode.CLIENT,
                                          default_connect=(DEFAULT_ENDPOINT,))
    keys = None
    if args.robot:
        try:
            keys = RobotKeys(args.robot, prefix)
        except ValueError as exc:
            raise UsageError("--robot", str(exc).split(": ", 1)[1]) from exc
    request = _request(args)
    from raptor.interrupt import run_interruptible

    left = ("the command may have reached the robot: check with raptor ctl status"
            if request is not None and args.verb != "status" else "")
    return run_interruptible(_main(args, settings, prefix, keys, request), left)


def _load_json(path: str, option: str) -> dict[str, Any]:
    try:
        with open(path) as f:
            doc = json.load(f)
    except OSError as exc:
        raise UsageError(option, f"cannot read {path}: {exc.strerror}") from exc
    except ValueError as exc:
        raise UsageError(option, f"{path} is not JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise UsageError(option, f"{path} must hold a JSON object")
    return doc


def _plan_doc(path: str, option: str) -> dict[str, Any]:
    from raptor.plan import plan_from_json

    doc = _load_json(path, option)
    try:
        plan_from_json(doc)
    except PlanError as exc:
        raise UsageError(option, f"{path}: {exc}") from exc
    return doc


def _request(args: argparse.Namespace) -> tuple[str, dict[str, Any]] | None:
    """The command to send (verb, args), or None for watch/plan."""
    v = args.verb
    if v == "start":
        a: dict[str, Any] = {}
        if args.plan:
            a["plan"] = _plan_doc(args.plan, "--plan")
        elif args.plan_id:
            a["plan_id"] = args.plan_id
        elif args.plan_request:
            a["plan_request"] = _load_json(args.plan_request, "--plan-request")
        if args.no_resume:
            a["resume"] = False
        return "start", a
    if v in ("pause", "estop"):
        return v, {"reason": args.reason} if args.reason else {}
    if v == "upload":
        return "plan", {"plan": _plan_doc(args.file, "FILE")}
    if v == "set-pose":
        values = {"x_m": args.x_m, "y_m": args.y_m, "yaw_rad": args.yaw_rad}
        for k, x in values.items():
            if not math.isfinite(x):
                raise UsageError(k, "must be a finite number")
        return "set-pose", values
    if v in ("status", "resume", "stop"):
        return v, {}
    return None


def _planner_request(args: argparse.Namespace) -> dict[str, Any]:
    req = _load_json(args.request, "--request") if args.request else {}
    if args.bed:
        try:
            length_m, width_m = (float(x) for x in args.bed.lower().split("x"))
        except ValueError as exc:
            raise UsageError("--bed", f"must be LxB in metres like 4x2, got {args.bed!r}") from exc
        req["bed"] = {"length_m": length_m, "width_m": width_m}
    for name in ("model", "algorithm", "pop", "gens", "seed"):
        if (value := getattr(args, name)) is not None:
            req[name] = value
    return req


async def _main(args: argparse.Namespace, settings, prefix: str, keys, request) -> int:
    from raptor.link.config import open_session_async
    from raptor.link.errors import LinkUnreachable

    try:
        session = await open_session_async(settings)
    except LinkUnreachable as exc:
        who = f"robot {keys.robot!r}" if keys is not None else "the link"
        print(f"raptor ctl: {who} is not reachable: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    try:
        if keys is None and args.verb == "status":
            return await _list_robots(session, settings, prefix, args)
        if args.verb == "watch":
            from raptor.link.watch import watch
            return await watch(session, keys, args)
        if args.verb == "plan":
            return await _plan(session, prefix, keys, args)
        verb, cmd_args = request
        return await _command(session, keys, verb, cmd_args, args)
    finally:
        session.close()


async def _command(session, keys, verb: str, cmd_args: dict[str, Any],
                   args: argparse.Namespace) -> int:
    from raptor.link import codec
    from raptor.link.client import NoReply, ask
    from raptor.link.errors import CodecError, RemoteError

    try:
        result = await ask(session, keys.cmd(verb), codec.encode_request(verb, cmd_args),
                           args.timeout)
    except RemoteError as exc:
        print(f"raptor ctl: {keys.robot} {verb}: refused: {exc.code}: {exc.reason}",
              file=sys.stderr)
        return EXIT_REFUSED
    except CodecError as exc:
        print(f"raptor ctl: {keys.robot} {verb}: unreadable reply: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except NoReply:
        return await _explain_silence(session, keys, verb, args.timeout)
    if args.json:
        print(json.dumps(result, indent=2))
    elif verb == "status":
        from raptor.link.watch import render_status
        print(render_status(keys.robot, result))
    else:
        extra = "".join(f"  {k} {result[k]}" for k in ("plan_id", "n_rows", "path_length_m")
                        if result.get(k) is not None)
        reason = f" ({result['reason']})" if result.get("reason") else ""
        print(f"{keys.robot} {verb}: ok -> {result.get('state', '?')}{reason}{extra}")
    return EXIT_OK


async def _list_robots(session, settings, prefix: str, args: argparse.Namespace) -> int:
    """``status`` without ``--robot``: the robots (and whether a planner) this session sees,
    by their liveliness tokens."""
    from raptor.link.keys import all_alive

    def names() -> list[str]:
        replies = session.liveliness().get(all_alive(prefix), timeout=min(args.timeout, 2.0))
        keys = [str(r.ok.key_expr) for r in replies if r.ok is not None]
        return sorted({k[len(prefix) + 1:].rsplit("/", 1)[0] for k in keys})

    seen = await asyncio.to_thread(names)
    robots = [n for n in seen if n != "planner"]
    where = ", ".join(settings.connect or settings.listen)
    if args.json:
        print(json.dumps({"robots": robots, "planner": "planner" in seen, "via": where}))
    elif robots:
        print(f"robots seen via {where}: {', '.join(robots)}"
              f"{' (and a planner)' if 'planner' in seen else ''}; "
              f"`raptor ctl --robot NAME status` for one")
    if not robots:
        print(f"raptor ctl: no robot seen via {where} (is one running, and is --connect "
              "right?); give --robot NAME to ask one directly", file=sys.stderr)
        return EXIT_UNREACHABLE
    return EXIT_OK


async def _explain_silence(session, keys, verb: str, timeout_s: float) -> int:
    alive = await asyncio.to_thread(
        lambda: [r for r in session.liveliness().get(keys.alive, timeout=min(timeout_s, 1.0))
                 if r.ok is not None])
    if alive:
        print(f"raptor ctl: {keys.robot} is online but did not answer {verb}: this identity "
              "is not permitted to send it (access control)", file=sys.stderr)
        return EXIT_DENIED
    print(f"raptor ctl: robot {keys.robot!r} is not reachable: no answer on {keys.cmd(verb)} "
          f"within {timeout_s:g} s (is it running, and is --connect right?)", file=sys.stderr)
    return EXIT_UNREACHABLE


async def _plan(session, prefix: str, keys, args: argparse.Namespace) -> int:
    from raptor.link import codec
    from raptor.link.client import NoReply, ask
    from raptor.link.errors import RemoteError
    from raptor.link.keys import planner_plan

    timeout_s = args.timeout
    show = sys.stderr.isatty() and not args.json

    def on_progress(fraction: float) -> None:
        if show:
            print(f"\rplanning {fraction * 100:5.1f} %", end="", file=sys.stderr, flush=True)

    try:
        plan = await ask(session, planner_plan(prefix), codec.encode(_planner_request(args)),
                         timeout_s, on_progress)
    except RemoteError as exc:
        print(f"\nraptor ctl: planner refused: {exc.code}: {exc.reason}", file=sys.stderr)
        return EXIT_REFUSED
    except NoReply as exc:
        within = "" if not exc.served else f" within {timeout_s:g} s"
        print(f"\nraptor ctl: no planner answered on {planner_plan(prefix)}{within} "
              "(is `raptor planner serve` running?)", file=sys.stderr)
        return EXIT_UNREACHABLE
    if show:
        print(file=sys.stderr)
    if args.out:
        tmp = f"{args.out}.tmp{os.getpid()}"
        with open(tmp, "w") as f:
            json.dump(plan, f, indent=1)
        os.replace(tmp, args.out)
    from raptor.link.watch import fmt_number, table
    obj = table(plan, "objectives")
    if args.json:
        print(json.dumps({"out": args.out, "n_motions": len(plan.get("motions", [])),
                          "objectives": obj} if args.out else plan))
    else:
        print(f"plan: {len(plan.get('motions', []))} motions, path "
              f"{fmt_number(obj.get('path_length_m'), '.3f', ' m')}, area missed "
              f"{fmt_number(obj.get('area_missed_m2'), '.4f', ' m²')}"
              + (f" -> {args.out}" if args.out else ""))
    if args.upload:
        return await _command(session, keys, "plan", {"plan": plan}, args)
    return EXIT_OK
