"""A small real command handler for the link's tests: the runtime's seam, not the runtime.

It follows the contract of ``raptor.runtime.api`` (verbs, ``CommandError(code, reason)``,
replies carrying ``state``) with a four-state mission and plan validation against a
4 x 2 m bed, and publishes its state through the link's sink on every change.
"""

from __future__ import annotations

from typing import Any

from raptor.errors import PlanError
from raptor.plan import check_fits_bed, plan_from_json, plan_hash
from raptor.runtime.api import CommandError, ErrorCode

BED_M = (4.0, 2.0)


class MiniRuntime:
    def __init__(self, sink: Any = None) -> None:
        self.sink = sink
        self.state = "idle"
        self.reason = ""
        self.plans: dict[str, Any] = {}
        self.plan_id: str | None = None
        self.pose = {"x_m": 0.5, "y_m": 0.5, "yaw_rad": 0.0}
        self.log: list[tuple[str, dict[str, Any]]] = []

    def _set(self, state: str, reason: str = "") -> dict[str, Any]:
        changed = state != self.state
        self.state, self.reason = state, reason
        if changed and self.sink is not None:
            self.sink.publish_state(self.state_dict())
        return {"state": self.state, "reason": self.reason}

    def state_dict(self) -> dict[str, Any]:
        return {"state": self.state, "reason": self.reason, "plan_id": self.plan_id}

    def _plan(self, doc: dict[str, Any]) -> str:
        try:
            plan = plan_from_json(doc)
            check_fits_bed(plan, *BED_M)
        except PlanError as exc:
            raise CommandError(ErrorCode.BAD_REQUEST, f"plan: {exc}") from exc
        pid = plan_hash(plan)
        self.plans[pid] = plan
        return pid

    def _require(self, verb: str, state: str) -> None:
        if self.state != state:
            raise CommandError(ErrorCode.INVALID_STATE,
                               f"{verb}: not allowed in state {self.state}")

    async def handle_command(self, verb: str, args: dict[str, Any]) -> dict[str, Any]:
        self.log.append((verb, args))
        if verb == "status":
            return {**self.state_dict(), "pose": self.pose, "commands": len(self.log)}
        if verb == "plan":
            pid = self._plan(args["plan"])
            return {"state": self.state, "reason": self.reason, "plan_id": pid}
        if verb == "start":
            self._require("start", "idle")
            if "plan" in args:
                pid = self._plan(args["plan"])
            elif args.get("plan_id") in self.plans:
                pid = args["plan_id"]
            else:
                raise CommandError(ErrorCode.NOT_FOUND, f"start: no plan {args.get('plan_id')!r}")
            self.plan_id = pid
            return {**self._set("running"), "plan_id": pid}
        if verb == "pause":
            self._require("pause", "running")
            return self._set("paused", args.get("reason", "operator pause"))
        if verb == "resume":
            self._require("resume", "paused")
            return self._set("running")
        if verb == "stop":
            return self._set("idle")
        if verb == "estop":
            return self._set("estop", args.get("reason", "operator e-stop"))
        if verb == "set-pose":
            self.pose = {k: float(args[k]) for k in ("x_m", "y_m", "yaw_rad")}
            return {"state": self.state, "reason": self.reason}
        if verb == "get-plan":
            pid = args.get("plan_id", self.plan_id)
            if pid not in self.plans:
                raise CommandError(ErrorCode.NOT_FOUND, f"get-plan: no plan {pid!r}")
            return {"state": self.state, "reason": self.reason, "plan_id": pid,
                    "plan": self.plans[pid].to_json()}
        raise CommandError(ErrorCode.NOT_FOUND, f"unknown command {verb!r}")


def small_plan(length_m: float = 3.0) -> dict[str, Any]:
    """A one-row plan; longer than 4 m it no longer fits the bed."""
    return {"schema": "raptor.plan/1", "bed": {"length_m": 4.0, "width_m": 2.0},
            "start": {"x_m": 0.5, "y_m": 0.5, "yaw_rad": 0.0},
            "motions": [{"kind": "straight", "from_m": [0.5, 0.5], "to_m": [0.5 + length_m, 0.5],
                         "row": 0}]}
