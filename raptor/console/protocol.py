"""The WebSocket protocol between the page and ``raptor console`` (pure: no I/O).

Every message is one JSON object with a ``type``. The page's requests carry an ``id`` (an
integer it chooses) that the server's answer repeats, so the page can show each reply next to
the button that caused it.

Page → server (:func:`parse`; anything else is answered ``{"type": "error"}`` and dropped):

=================================================  ============================================
``{"type": "select", "robot": NAME}``              follow this robot (a snapshot follows)
``{"type": "command", "robot", "verb", "args"}``   a ``cmd/<verb>`` query (:data:`PAGE_VERBS`)
``{"type": "plan", "request": {...}}``             ask the planner service (progress follows)
``{"type": "design", "index": I}``                 front member I of the last plan answer
``{"type": "upload", "robot", "index": I}``        upload member I (``cmd/plan``)
``{"type": "ping"}``                               answered ``pong`` (the page's link check)
=================================================  ============================================

Server → page: ``hello``, ``robots``, ``link``, ``snapshot``, ``pose``, ``state``, ``health``,
``telemetry``, ``obstacle`` (the robot's message and every keep-out marked so far),
``reply`` (``ok`` with ``result`` or ``error`` {``code``, ``reason``}),
``progress``, ``plan-result``, ``design-result``, ``error``, ``pong``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from raptor.link import codec
from raptor.link.errors import CodecError
from raptor.link.keys import check_name

#: What the page may send; ``plan`` goes through ``upload`` (a plan the console built or got).
PAGE_VERBS = ("status", "start", "pause", "resume", "stop", "estop", "set-pose")
MUTATING = frozenset({"command", "upload"})
MAX_MESSAGE_BYTES = 64 * 1024
MAX_ID = 2**53
PLANNER_FIELDS = {"bed": "object", "model": "string", "algorithm": "string", "pop": "integer",
                  "gens": "integer", "seed": "integer", "select": "string",
                  "max_path_m": "number", "evaluate": "boolean", "camera": "object",
                  "robot": "object", "bounds": "object", "rows": "string"}


class BadMessage(ValueError):
    """A page message the server refuses; ``reason`` names the field."""

    code = "bad-request"

    def __init__(self, reason: str, msg_id: int | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.msg_id = msg_id


@dataclass(frozen=True)
class Request:
    type: str
    id: int | None
    robot: str | None = None
    verb: str | None = None
    args: dict[str, Any] = field(default_factory=dict)
    index: int | None = None


_FIELDS: dict[str, dict[str, tuple[str, bool]]] = {
    "select": {"robot": ("string", True)},
    "command": {"robot": ("string", True), "verb": ("string", True), "args": ("object", False)},
    "plan": {"request": ("object", True)},
    "design": {"index": ("integer", True)},
    "upload": {"robot": ("string", True), "index": ("integer", True)},
    "ping": {},
}


def _id_of(doc: dict[str, Any]) -> int | None:
    value = doc.get("id")
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_ID:
        raise BadMessage(f"id: must be an integer in [0, 2^53], got {value!r:.40}")
    return value


def parse(text: str | bytes) -> Request:
    """Check one page message; raise :class:`BadMessage` naming what is wrong."""
    if isinstance(text, bytes):
        raise BadMessage("binary messages are not understood; send JSON text")
    if len(text) > MAX_MESSAGE_BYTES:
        raise BadMessage(f"message of {len(text)} bytes is over the {MAX_MESSAGE_BYTES} limit")
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise BadMessage(f"not JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise BadMessage(f"must be a JSON object, got {type(doc).__name__}")
    msg_id = _id_of(doc)
    kind = doc.get("type")
    if not isinstance(kind, str) or kind not in _FIELDS:
        raise BadMessage(f"type: {kind!r:.40} is not one of {', '.join(_FIELDS)}", msg_id)
    spec = _FIELDS[kind]
    body = {k: v for k, v in doc.items() if k not in ("type", "id")}
    try:
        codec.check_fields(body, spec, kind)
    except CodecError as exc:
        raise BadMessage(exc.reason, msg_id) from exc
    robot = body.get("robot")
    if robot is not None:
        try:
            check_name(robot)
        except ValueError as exc:
            raise BadMessage(f"{kind}.{exc}", msg_id) from exc
    if "index" in body and not 0 <= body["index"] < 100_000:
        raise BadMessage(f"{kind}.index: must be in [0, 100000), got {body['index']}", msg_id)
    if kind == "command":
        verb, args = body["verb"], body.get("args", {})
        if verb not in PAGE_VERBS:
            raise BadMessage(f"command.verb: {verb!r:.40} is not one of {', '.join(PAGE_VERBS)}",
                             msg_id)
        try:
            codec.check_command(verb, args)
        except CodecError as exc:
            raise BadMessage(exc.reason, msg_id) from exc
        if verb == "start" and set(args) & {"plan", "plan_request"}:
            raise BadMessage("start: from the page, start the robot's current plan "
                             "(upload a plan first) or give plan_id", msg_id)
        return Request("command", msg_id, robot=robot, verb=verb, args=args)
    if kind == "plan":
        return Request("plan", msg_id, args=check_planner_request(body["request"], msg_id))
    return Request(kind, msg_id, robot=robot, index=body.get("index"))


def check_planner_request(req: dict[str, Any], msg_id: int | None = None) -> dict[str, Any]:
    """Types only; the planner itself checks ranges and answers ``bad-request``."""
    for key, value in req.items():
        kind = PLANNER_FIELDS.get(key)
        if kind is None:
            raise BadMessage(f"plan.request.{key}: unknown field (allowed: "
                             f"{', '.join(sorted(PLANNER_FIELDS))})", msg_id)
        ok = (isinstance(value, dict) if kind == "object"
              else isinstance(value, str) and len(value) <= 40 if kind == "string"
              else isinstance(value, bool) if kind == "boolean"
              else isinstance(value, int) and not isinstance(value, bool) if kind == "integer"
              else isinstance(value, int | float) and not isinstance(value, bool)
              and math.isfinite(value))
        if not ok:
            raise BadMessage(f"plan.request.{key}: must be a {kind}, got {value!r:.40}", msg_id)
    return req


def error(reason: str, msg_id: int | None = None, code: str = "bad-request") -> dict[str, Any]:
    return {"type": "error", "id": msg_id, "error": {"code": code, "reason": reason[:500]}}


def reply_ok(msg_id: int | None, verb: str, robot: str | None,
             result: dict[str, Any]) -> dict[str, Any]:
    return {"type": "reply", "id": msg_id, "verb": verb, "robot": robot, "ok": True,
            "result": result}


def reply_error(msg_id: int | None, verb: str, robot: str | None, code: str,
                reason: str) -> dict[str, Any]:
    return {"type": "reply", "id": msg_id, "verb": verb, "robot": robot, "ok": False,
            "error": {"code": code, "reason": reason[:500]}}


def dumps(msg: dict[str, Any]) -> str:
    """Compact JSON; non-finite numbers (never valid JSON) become null."""
    try:
        return json.dumps(msg, separators=(",", ":"), allow_nan=False)
    except ValueError:
        return json.dumps(_finite(msg), separators=(",", ":"), allow_nan=False)


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
