"""Payloads: JSON objects carrying ``"schema": "raptor.link/1"`` (pure; no I/O, no Zenoh).

Any Zenoh client can read and send them. Decoding is strict — malformed JSON, a missing or other
schema, unknown fields and wrong types raise a :class:`~raptor.link.errors.CodecError` subclass
naming the field — because a typo in an operator command must be refused, not ignored.

* Publications (pose, state, health, telemetry): the runtime's dict, flat, plus the envelope
  fields ``schema``, ``kind`` (the topic), ``robot`` and ``seq`` (per topic, from 0).
* Command requests (``cmd/<verb>``): the verb's arguments, flat (see :data:`COMMAND_ARGS`);
  an empty payload means "no arguments".
* Replies: ``{"ok": true, "result": {...}}``, ``{"ok": false, "error": {"code", "reason"}}``
  or, from the planner while it works, ``{"ok": true, "progress": 0.42}``.
* Planner requests (``planner/plan``): the planner's request fields, flat; checked by the
  planner itself.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from raptor.link.errors import (
    MalformedJson,
    MissingField,
    RemoteError,
    SchemaMismatch,
    UnknownField,
    WrongType,
)
from raptor.runtime.api import COMMANDS

SCHEMA = "raptor.link/1"
ENVELOPE = ("schema", "kind", "robot", "seq")

#: verb -> {field: (type, required)}; types are JSON types ("number" means finite). The
#: runtime's command table (:data:`raptor.runtime.api.COMMANDS`) plus what the link resolves
#: itself: ``start``'s ``plan_request`` (sent to the planner service first).
COMMAND_ARGS: dict[str, dict[str, tuple[str, bool]]] = {
    verb: {name: (arg.kind.value, arg.required) for name, arg in args.items()}
    for verb, args in COMMANDS.items()}
COMMAND_ARGS["start"]["plan_request"] = ("object", False)
_PLAN_SOURCES = ("plan", "plan_id", "plan_request")
MAX_STRING = 200


def _is(kind: str, value: Any) -> bool:
    if kind == "number":
        return (isinstance(value, int | float) and not isinstance(value, bool)
                and math.isfinite(value))
    if kind == "string":
        return isinstance(value, str) and len(value) <= MAX_STRING
    if kind == "boolean":
        return isinstance(value, bool)
    if kind == "object":
        return isinstance(value, dict)
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    raise AssertionError(kind)


def check_fields(doc: dict[str, Any], spec: dict[str, tuple[str, bool]], where: str) -> None:
    for key, value in doc.items():
        if key not in spec:
            allowed = ", ".join(sorted(spec)) or "none"
            raise UnknownField(f"{where}.{key}", f"unknown field (allowed: {allowed})")
        kind = spec[key][0]
        if not _is(kind, value):
            extra = f" of at most {MAX_STRING} characters" if kind == "string" else ""
            raise WrongType(f"{where}.{key}", f"must be a {kind}{extra}, got {value!r:.60}")
    for key, (_, required) in spec.items():
        if required and key not in doc:
            raise MissingField(f"{where}.{key}", "missing")


def encode(doc: dict[str, Any]) -> bytes:
    """``doc`` plus the schema as compact JSON; raises ValueError for NaN/inf (not JSON)."""
    return json.dumps({"schema": SCHEMA, **doc}, separators=(",", ":"),
                      allow_nan=False).encode()


def decode(data: bytes, where: str = "payload") -> dict[str, Any]:
    """Parse one JSON object of this schema; returns it without ``schema``."""
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise MalformedJson(where, f"not UTF-8 JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise MalformedJson(where, f"must be a JSON object, got {type(doc).__name__}")
    schema = doc.pop("schema", None)
    if schema != SCHEMA:
        raise SchemaMismatch(f"{where}.schema", f"must be {SCHEMA!r}, got {schema!r:.40}")
    return doc


# ---- publications -----------------------------------------------------------------------------

@dataclass(frozen=True)
class Message:
    kind: str
    robot: str
    seq: int
    fields: dict[str, Any]


def encode_message(kind: str, robot: str, seq: int, fields: dict[str, Any]) -> bytes:
    """The envelope wins over a field of the same name (they are reserved)."""
    return encode({**fields, "kind": kind, "robot": robot, "seq": seq})


def decode_message(data: bytes, kind: str | None = None) -> Message:
    doc = decode(data, kind or "message")
    where = kind or "message"
    check_fields({k: doc[k] for k in ENVELOPE[1:] if k in doc},
                 {"kind": ("string", True), "robot": ("string", True),
                  "seq": ("integer", True)}, where)
    if kind is not None and doc["kind"] != kind:
        raise WrongType(f"{where}.kind", f"must be {kind!r}, got {doc['kind']!r:.40}")
    fields = {k: v for k, v in doc.items() if k not in ENVELOPE}
    return Message(doc["kind"], doc["robot"], doc["seq"], fields)


# ---- commands -----------------------------------------------------------------------------------

def check_command(verb: str, args: dict[str, Any]) -> dict[str, Any]:
    """Check ``args`` against the verb's fields; returns them unchanged."""
    spec = COMMAND_ARGS.get(verb)
    if spec is None:
        raise UnknownField("verb", f"{verb!r:.40} is not one of {', '.join(COMMAND_ARGS)}")
    check_fields(args, spec, verb)
    if verb == "start" and sum(k in args for k in _PLAN_SOURCES) > 1:
        raise WrongType("start", "give at most one of plan, plan_id, plan_request")
    return args


def encode_request(verb: str, args: dict[str, Any] | None = None) -> bytes:
    return encode(check_command(verb, dict(args or {})))


def decode_request(verb: str, data: bytes) -> dict[str, Any]:
    if not data.strip():
        return check_command(verb, {})
    return check_command(verb, decode(data, verb))


# ---- replies ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Reply:
    """An ``ok`` reply: a final ``result``, or a planner's intermediate ``progress`` (0..1)."""

    result: dict[str, Any] | None = None
    progress: float | None = None


def encode_ok(result: dict[str, Any]) -> bytes:
    return encode({"ok": True, "result": result})


def encode_progress(fraction: float) -> bytes:
    return encode({"ok": True, "progress": round(min(max(float(fraction), 0.0), 1.0), 4)})


def encode_error(code: str, reason: str) -> bytes:
    return encode({"ok": False, "error": {"code": str(code), "reason": str(reason)[:500]}})


def decode_reply(data: bytes, where: str = "reply") -> Reply:
    """A :class:`Reply`, or raise :class:`RemoteError` for an error reply."""
    doc = decode(data, where)
    ok = doc.get("ok")
    if ok is False:
        check_fields(doc, {"ok": ("boolean", True), "error": ("object", True)}, where)
        err = doc["error"]
        code, reason = err.get("code"), err.get("reason")
        if set(err) != {"code", "reason"} or not isinstance(code, str) \
                or not isinstance(reason, str):
            raise WrongType(f"{where}.error", "must be {code: string, reason: string}")
        raise RemoteError(code, reason)
    if "progress" in doc:
        check_fields(doc, {"ok": ("boolean", True), "progress": ("number", True)}, where)
        return Reply(progress=float(doc["progress"]))
    check_fields(doc, {"ok": ("boolean", True), "result": ("object", True)}, where)
    if ok is not True:
        raise WrongType(f"{where}.ok", f"must be true or false, got {ok!r:.40}")
    return Reply(result=doc["result"])
