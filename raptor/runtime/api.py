"""The seam between the robot runtime and its links (Zenoh, the console, tests).

The runtime owns the robot; a link only translates. It gives the link two things and takes one:

* a :class:`CommandHandler` — ``await handler.handle_command(verb, args)`` runs one operator
  command on the runtime's event loop and returns a JSON-able reply dict, or raises
  :class:`CommandError` with a :class:`ErrorCode`. A link running Zenoh callbacks in Zenoh's
  threads hands the call over with ``asyncio.run_coroutine_threadsafe(..., loop)``.
* a :class:`TelemetrySink` the link implements — plain (non-async) ``publish_*`` methods the
  control loop calls; they must return at once (queue or drop, never block, never raise), so a
  slow or absent subscriber costs the loop nothing.
* a :class:`RobotLink` — the link's own task: ``await link.run(handler)`` until cancelled.
  The program that builds the runtime (``raptor run``: :mod:`raptor.programs.run`) builds
  it with ``raptor.link.robot.make_robot_link(config: LinkConfig)`` and hands it in; the
  runtime runs it under its TaskGroup. A link that fails is reported and
  restarted by the runtime; it never takes the motors with it.

Verbs and their ``args`` (every reply but ``get-plan``'s has at least ``state``: the mission
state after the command, and ``reason``):

=============  ==============================================================================
``status``     ``{}`` → the full status (see :func:`status` fields below).
``plan``       ``{"plan": <plan JSON, schema raptor.plan/1>}`` → stores it as the current plan;
               reply adds ``plan_id`` (:func:`raptor.plan.plan_hash`), ``n_rows``,
               ``path_length_m``. ``bad-request`` if it does not parse or does not fit the bed.
``start``      ``{"plan": <plan JSON>}`` or ``{"plan_id": str}`` (an uploaded plan) or ``{}``
               (the current plan); optional ``"resume": bool`` (default true: continue after
               the last completed row when the journal belongs to this plan). Allowed from
               ``idle`` and ``done``; ``invalid-state`` otherwise, ``not-found`` for an
               unknown plan id or when no plan is loaded.
``pause``      ``{}`` or ``{"reason": str}`` → ``paused`` (holds position).
``resume``     ``{}`` → continues the motion it was on. ``invalid-state`` unless paused by an
               operator (a hold for a health reason resumes by itself when it clears).
``stop``       ``{}`` → brings the robot to rest (``stopping`` then ``idle``); from ``estop``
               or ``fault`` it resets to ``idle`` (the latch is released, nothing moves).
``estop``      ``{}`` → cuts the motors at once → ``estop``, latched. The reply waits until
               every connected controller acknowledged the stop (at most
               ``device_timeout_s``) and says so in ``motors_stopped`` (bool).
``set-pose``   ``{"x_m": float, "y_m": float, "yaw_rad": float}`` → resets the estimator.
               Only while nothing moves (``idle``, ``paused``, ``done``, ``estop``, ``fault``).
``get-plan``   ``{}`` (the current plan) or ``{"plan_id": str}`` (a stored one: uploaded,
               started or replanned) → ``{"plan_id": str, "plan": <plan JSON>}`` (no
               ``state``); ``not-found`` for an unknown id or when no plan is loaded.
=============  ==============================================================================

``status`` reply fields: ``state``, ``reason``, ``plan_id`` (or null), ``motion_index``,
``n_motions``, ``row`` (or null), ``n_rows``, ``distance_along_row_m``, ``rows_completed``
(list of row numbers actually driven end to end), ``pose`` (as published), ``health``
(as published), ``t_s``.

Published dicts (the link adds its schema version and robot name; units are in the names):

* pose (``pose_rate_hz``): ``t_s``, ``x_m``, ``y_m``, ``yaw_rad``, ``v_m_s``,
  ``omega_rad_s``, ``position_sigma_m``, ``health`` ("ok" | "degraded" | "lost").
* state (on every change and at ``state_rate_hz``): ``t_s``, ``state``, ``reason``,
  ``plan_id``, ``motion_index``, ``n_motions``, ``row``, ``n_rows``,
  ``distance_along_row_m``, ``rows_completed``.
* health (``telemetry_rate_hz``): ``t_s``, ``estimator`` {``health``, ``position_sigma_m``,
  ``beacon_age_s``, counters}, ``devices`` {name: {``connected``, ``last_ok_age_s``,
  ``firmware``}}, ``holds`` (list of active hold reasons), ``fault`` (reason or null).
* telemetry (``telemetry_rate_hz``): ``t_s``, ``battery_v`` {device: volts},
  ``currents_a`` {device: [m1, m2]}, ``temperature_c`` {device: °C}, ``drivers``
  {device: driver counters}, ``estimator`` (its counters), ``loop`` {``rate_hz``,
  ``period_p50_s``, ``jitter_p50_s``, ``jitter_p99_s``, ``overruns``, ``ticks``}.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, Protocol

from raptor.config import LinkAuth, LinkConfig, LinkLossPolicy, LinkTls, ZenohMode
from raptor.errors import RaptorError

__all__ = ["COMMANDS", "VERBS", "Arg", "ArgKind", "CommandError", "CommandHandler", "ErrorCode",
           "LinkAuth", "LinkConfig", "LinkLossPolicy", "LinkTls", "NullSink", "RobotLink",
           "TelemetrySink", "ZenohMode"]

class ArgKind(enum.StrEnum):
    """A command argument's JSON type (``number``: finite, not a boolean)."""

    NUMBER = "number"
    STRING = "string"
    BOOLEAN = "boolean"
    OBJECT = "object"


@dataclass(frozen=True)
class Arg:
    kind: ArgKind
    required: bool = False


#: The command table, declared once: verb -> {argument: Arg}. The runtime checks commands
#: against it (:mod:`raptor.runtime.commands`); the link's codec decodes requests with it, plus
#: the arguments the link resolves itself (``start``'s ``plan_request``).
COMMANDS: dict[str, dict[str, Arg]] = {
    "status": {},
    "plan": {"plan": Arg(ArgKind.OBJECT, required=True)},
    "start": {"plan": Arg(ArgKind.OBJECT), "plan_id": Arg(ArgKind.STRING),
              "resume": Arg(ArgKind.BOOLEAN)},
    "pause": {"reason": Arg(ArgKind.STRING)},
    "resume": {},
    "stop": {},
    "estop": {"reason": Arg(ArgKind.STRING)},
    "set-pose": {name: Arg(ArgKind.NUMBER, required=True)
                 for name in ("x_m", "y_m", "yaw_rad")},
    "get-plan": {"plan_id": Arg(ArgKind.STRING)},
}
VERBS = tuple(COMMANDS)


class ErrorCode(enum.StrEnum):
    """Why a command was refused; the link sends the value as the reply's error code."""

    BAD_REQUEST = "bad-request"  # malformed args: unknown field, wrong type, bad plan
    INVALID_STATE = "invalid-state"  # not allowed in the current mission state
    NOT_FOUND = "not-found"  # unknown verb or plan id, no plan loaded
    UNAUTHORISED = "unauthorised"  # raised by the link itself (ACL), never by the runtime
    INTERNAL = "internal"  # the runtime could not carry it out (device down, …)


class CommandError(RaptorError):
    """A refused command: ``code`` for programs, ``reason`` (one line) for people."""

    def __init__(self, code: ErrorCode, reason: str) -> None:
        super().__init__(f"{code.value}: {reason}")
        self.code = code
        self.reason = reason

    def to_json(self) -> dict[str, str]:
        return {"code": self.code.value, "reason": self.reason}


class CommandHandler(Protocol):
    async def handle_command(self, verb: str, args: dict[str, Any]) -> dict[str, Any]:
        """Run one command; return the reply or raise :class:`CommandError`."""
        ...


class TelemetrySink(Protocol):
    """Implemented by a link; called from the control loop, so each call returns at once."""

    def publish_pose(self, pose: dict[str, Any]) -> None: ...

    def publish_state(self, state: dict[str, Any]) -> None: ...

    def publish_health(self, health: dict[str, Any]) -> None: ...

    def publish_telemetry(self, telemetry: dict[str, Any]) -> None: ...

    def publish_obstacle(self, obstacle: dict[str, Any]) -> None: ...


class RobotLink(TelemetrySink, Protocol):
    async def run(self, handler: CommandHandler) -> None:
        """Serve commands and publish until cancelled; clean up on cancellation."""
        ...


class NullSink:
    """The sink when no link is configured: drops everything."""

    def publish_pose(self, pose: dict[str, Any]) -> None:
        pass

    def publish_state(self, state: dict[str, Any]) -> None:
        pass

    def publish_health(self, health: dict[str, Any]) -> None:
        pass

    def publish_telemetry(self, telemetry: dict[str, Any]) -> None:
        pass

    def publish_obstacle(self, obstacle: dict[str, Any]) -> None:
        pass
