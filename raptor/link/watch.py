"""``raptor ctl watch``: the operator's live view, and the text rendering of a status reply.

On a terminal the view is redrawn in place (at most 5 times a second); piped, or with ``--json``,
every update is one JSON line (``{"kind": "pose", ...}`` or ``{"event": "online"}``) so that
scripts can follow it. While it runs, ``watch`` holds an operator liveliness token, which is what
the robot's link-loss policy watches.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import sys
from typing import Any

REDRAW_PERIOD_S = 0.2


def fmt_number(value: Any, fmt: str, unit: str = "") -> str:
    if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        return f"{value:{fmt}}{unit}"
    return "-"


def table(message: dict[str, Any], key: str) -> dict[str, Any]:
    """``message[key]`` when it is a JSON object, else an empty one: a field that is missing or
    of another type renders as '-' rather than failing the whole line."""
    value = message.get(key)
    return value if isinstance(value, dict) else {}


def _pose_line(p: dict[str, Any]) -> str:
    yaw = p.get("yaw_rad")
    yaw_deg = math.degrees(yaw) if isinstance(yaw, int | float) else None
    n = fmt_number
    return (f"x {n(p.get('x_m'), '.3f', ' m')}  y {n(p.get('y_m'), '.3f', ' m')}  "
            f"yaw {n(yaw_deg, '.1f', '°')}  v {n(p.get('v_m_s'), '.2f', ' m/s')}  "
            f"ω {n(p.get('omega_rad_s'), '.2f', ' rad/s')}  "
            f"σ {n(p.get('position_sigma_m'), '.3f', ' m')}  [{p.get('health', '-')}]")


def _state_line(s: dict[str, Any]) -> str:
    parts = [str(s.get("state", "?"))]
    if s.get("reason"):
        parts.append(f"({s['reason']})")
    if s.get("plan_id"):
        parts.append(f"plan {s['plan_id']}")
    if s.get("n_motions"):
        parts.append(f"motion {s.get('motion_index', 0)}/{s['n_motions']}")
    if s.get("n_rows"):
        row = s.get("row")
        parts.append(f"row {'-' if row is None else row}/{s['n_rows']}")
    if isinstance(s.get("rows_completed"), list):
        parts.append(f"{len(s['rows_completed'])} rows done")
    if s.get("n_cells"):
        cell = s.get("cell")
        parts.append(f"cell {'-' if cell is None else cell}/{s['n_cells']}")
    return "  ".join(parts)


def _energy_line(e: dict[str, Any]) -> str:
    """The mission's measured energy, the motion under way and the battery (status)."""
    n = fmt_number
    motion = table(e, "motion")
    bat = table(e, "battery")
    soc = bat.get("soc")
    here = (f"  motion {motion.get('index')} ({motion.get('role')}) "
            f"{n(motion.get('energy_j'), '.1f', ' J')}" if motion else "")
    return (f"mission {n(e.get('mission_j'), '.1f', ' J')}{here}  "
            f"row {n(e.get('row_j_per_m'), '.1f', ' J/m')}  "
            f"turn {n(e.get('turn_j_per_rad'), '.1f', ' J/rad')}  battery "
            f"{n(soc * 100 if isinstance(soc, int | float) else None, '.0f', ' %')} "
            f"({n(bat.get('have_j'), '.0f', ' J')} left)")


def _health_line(h: dict[str, Any]) -> str:
    est = table(h, "estimator")
    devices = table(h, "devices")
    dev = ", ".join(f"{name} {'ok' if isinstance(d, dict) and d.get('connected') else 'DOWN'}"
                    for name, d in devices.items()) or "-"
    holds = ", ".join(map(str, h.get("holds") or [])) or "-"
    fault = h.get("fault") or "-"
    return f"estimator {est.get('health', '-')}  devices {dev}  holds {holds}  fault {fault}"


def _telemetry_line(t: dict[str, Any]) -> str:
    battery = table(t, "battery_v")
    loop = table(t, "loop")
    bat = ", ".join(f"{k} {fmt_number(v, '.1f', ' V')}" for k, v in battery.items()) or "-"
    jitter_ms = loop.get("jitter_p99_s")
    jitter_ms = jitter_ms * 1e3 if isinstance(jitter_ms, int | float) else None
    return (f"battery {bat}  loop {fmt_number(loop.get('rate_hz'), '.1f', ' Hz')} "
            f"jitter p99 {fmt_number(jitter_ms, '.1f', ' ms')}  "
            f"overruns {loop.get('overruns', '-')}")


def render_status(robot: str, status: dict[str, Any]) -> str:
    lines = [f"robot   {robot}", f"state   {_state_line(status)}"]
    if isinstance(status.get("pose"), dict):
        lines.append(f"pose    {_pose_line(status['pose'])}")
    if isinstance(status.get("health"), dict):
        lines.append(f"health  {_health_line(status['health'])}")
        lines += _down_lines(status["health"])
        lines += _blocked_lines(status["health"])
    if isinstance(status.get("energy"), dict):
        lines.append(f"energy  {_energy_line(status['energy'])}")
    if isinstance(status.get("battery_stop"), dict):
        lines.append(f"battery {status['battery_stop'].get('reason', '-')}")
    return "\n".join(lines)


def _blocked_lines(health: dict[str, Any]) -> list[str]:
    """One line per keep-out a blocked robot marked, and the area its replans gave up."""
    b = health.get("blocked")
    if not isinstance(b, dict) or (not b.get("detections") and not b.get("obstacles")):
        return []
    lines = []
    for o in b.get("obstacles") or []:
        if isinstance(o, dict):
            lines.append(f"obstacle {o.get('index')}: {o.get('size_m')} m keep-out at "
                         f"({o.get('x_m', 0.0):.2f}, {o.get('y_m', 0.0):.2f}) m "
                         f"({o.get('motion')}, t {o.get('t_s', 0.0):.1f} s)")
    replans = b.get("replans") or []
    lines.append(f"blocked {b.get('detections', 0)} detection(s), {len(replans)} replan(s), "
                 f"given up {b.get('given_up_row_m', 0.0)} m of rows, "
                 f"{b.get('given_up_m2', 0.0)} m²")
    return lines


def _down_lines(health: dict[str, Any]) -> list[str]:
    """One line per device that is not up, with its last error (why it does not come up)."""
    devices = health.get("devices")
    if not isinstance(devices, dict):
        return []
    lines = []
    for name, d in devices.items():
        if isinstance(d, dict) and not d.get("connected"):
            why = d.get("last_error") or "not connected yet"
            lines.append(f"device  {name} {str(d.get('state') or 'down').upper()}: {why}")
    return lines


def _render_view(robot: str, online: bool | None, latest: dict[str, dict[str, Any]],
                 ages: dict[str, float]) -> str:
    presence = {None: "not seen yet", True: "online", False: "OFFLINE"}[online]
    lines = [f"robot      {robot}   {presence}"]
    for kind, fmt in (("state", _state_line), ("pose", _pose_line), ("health", _health_line),
                      ("telemetry", _telemetry_line)):
        body = fmt(latest[kind]) if kind in latest else "-"
        age = f"   ({ages[kind]:.1f} s ago)" if kind in ages else ""
        lines.append(f"{kind:<10} {body}{age}")
    return "\n".join(lines)


async def watch(session, keys, args: argparse.Namespace) -> int:
    import zenoh

    from raptor.link import codec
    from raptor.link.client import hand_over
    from raptor.link.errors import CodecError

    loop = asyncio.get_running_loop()
    events: asyncio.Queue[tuple[str, Any]] = asyncio.Queue()
    as_lines = args.json or not sys.stdout.isatty()
    latest: dict[str, dict[str, Any]] = {}
    seen_at: dict[str, float] = {}
    online: bool | None = None
    updates = 0
    bad = 0

    def on_sample(sample: zenoh.Sample) -> None:
        hand_over(loop, events.put_nowait, ("sample", sample.payload.to_bytes()))

    def on_alive(sample: zenoh.Sample) -> None:
        hand_over(loop, events.put_nowait, ("alive", sample.kind == zenoh.SampleKind.PUT))

    entities = [session.declare_subscriber(keys.topic(k), on_sample)
                for k in ("pose", "state", "health", "telemetry")]
    entities.append(session.liveliness().declare_subscriber(keys.alive, on_alive, history=True))
    entities.append(session.liveliness().declare_token(keys.operator(f"ctl-{os.getpid()}")))
    start = loop.time()
    end = start + args.duration if args.duration else math.inf
    warned = False
    next_draw = start
    try:
        while loop.time() < end and not (args.count and updates >= args.count):
            deadline = end if as_lines else min(end, next_draw)
            if online is None and not warned:
                deadline = min(deadline, start + args.timeout)
            timeout = None if math.isinf(deadline) else max(deadline - loop.time(), 0.0)
            try:
                kind, value = await asyncio.wait_for(events.get(), timeout)
            except TimeoutError:
                kind, value = "tick", None
            now = loop.time()
            if kind == "alive":
                online = value
                updates += 1
                if as_lines:
                    print(json.dumps({"event": "online" if value else "offline",
                                      "robot": keys.robot}), flush=True)
            elif kind == "sample":
                try:
                    msg = codec.decode_message(value)
                except CodecError:
                    bad += 1
                    continue
                latest[msg.kind], seen_at[msg.kind] = msg.fields, now
                updates += 1
                if as_lines:
                    print(json.dumps({"kind": msg.kind, "robot": msg.robot, "seq": msg.seq,
                                      **msg.fields}), flush=True)
            if online is None and not warned and now - start > args.timeout:
                warned = True
                print(f"raptor ctl: robot {keys.robot!r} not seen within {args.timeout:g} s; "
                      "still waiting (is it running, and is --connect right?)", file=sys.stderr)
            if not as_lines and now >= next_draw:
                ages = {k: now - t for k, t in seen_at.items()}
                sys.stdout.write("\x1b[H\x1b[2J" + _render_view(keys.robot, online, latest, ages)
                                 + "\n")
                sys.stdout.flush()
                next_draw = now + REDRAW_PERIOD_S
    except asyncio.CancelledError:
        pass
    finally:
        for entity in reversed(entities):
            entity.undeclare()
    if bad:
        print(f"raptor ctl: {bad} unreadable messages skipped", file=sys.stderr)
    return 0 if online is not None or latest else 3
