"""The replan after a back-off, off the control tick: its request, its work, its result, and
what it gives up.

Why off the tick: on a big bed the exact plan check alone takes far longer than a 20 ms tick,
and asking the planner service waits on the network. The core (:mod:`raptor.runtime.core`)
stays I/O-free: when the back-off has ended in its pause it emits a :class:`ReplanRequest`;
the shell runs :func:`run_replan` in a worker thread (the planner service first when
``[blocked] replan = "service"``, waiting at most ``replan_timeout_s``, then the local replan
:func:`raptor.mission.replan_local.replan_rest`) and hands the :class:`ReplanResult` back to
the core as an input of a later tick, where the plan checks run and the mission drives on.
The robot holds still (paused, motors at zero) meanwhile. A capture records the result on
``/replan`` with the tick it entered, and a replay hands it in at that tick: a thread's timing
is not reproducible.

What is given up must be seen: a replan around a keep-out cuts the rows it crosses, and the
operator reads what that costs in ``raptor ctl status`` (``health.blocked.replans``).
Contract of :func:`given_up_by` (pure): the length is the row driving dropped — the rows of
the old plan from the blocked motion on (the blocked one from the robot's projection on it)
minus the row driving of the new plan; the rows given up are those with no row motion left in
the new plan. The area is that length times the plan's row spacing (the smallest distance
between two distinct parallel rows of the old plan): an estimate of the swaths not seen,
``None`` for a plan of one row.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from raptor.bed import Bed
from raptor.errors import RaptorError
from raptor.geofence import check_fits_bed_exact
from raptor.plan import Plan, Pose2D, Straight, plan_from_json

log = logging.getLogger("raptor.runtime")

#: a straight driven, from → to (m)
Segment = tuple[tuple[float, float], tuple[float, float]]

#: the planner service's blocking ask: (request document, timeout s) → the plan document;
#: raises a :class:`raptor.errors.RaptorError` when no plan comes (nothing serves, timeout,
#: an error reply)
AskPlanner = Callable[[dict[str, Any], float], dict[str, Any]]


@runtime_checkable
class PlannerClient(Protocol):
    """A link that can ask the planner service for a replan (blocking: a worker thread
    calls it): :meth:`raptor.link.robot.ZenohRobotLink.ask_replan`."""

    def ask_replan(self, request: dict[str, Any], timeout_s: float) -> dict[str, Any]: ...


@dataclass(frozen=True)
class ReplanRequest:
    """What the core hands the shell for a replan (``id`` counts the core's requests)."""

    id: int
    t_s: float
    plan: Plan
    blocked_index: int
    pose: Pose2D
    bed: Bed                       # the working bed, the keep-outs included
    rows_completed: tuple[int, ...]
    obstacle: int | None
    service: bool                  # ask the planner service first
    timeout_s: float
    #: the robot's coverage so far: the straights it drove this run, over every plan it
    #: drove, the blocked one up to where it stands (:func:`driven_before`)
    driven: tuple[Segment, ...] = ()

    def service_json(self) -> dict[str, Any]:
        """The ``planner/replan`` request (docs/link.md)."""
        return {"bed_file": self.bed.to_json(), "plan": self.plan.to_json(),
                "pose": {"x_m": self.pose.x_m, "y_m": self.pose.y_m,
                         "yaw_rad": self.pose.yaw_rad},
                "blocked_index": self.blocked_index,
                "rows_completed": list(self.rows_completed),
                "driven_m": [[[round(a[0], 4), round(a[1], 4)], [round(b[0], 4), round(b[1], 4)]]
                             for a, b in self.driven]}


def driven_before(plan: Plan, index: int, pose: Pose2D) -> tuple[Segment, ...]:
    """The straights of ``plan`` the mission drove before motion ``index`` (it drives them in
    order), and that one up to the robot's projection on it when it is a straight."""
    out = [(m.from_m, m.to_m) for m in plan.motions[:index]
           if isinstance(m, Straight) and m.length_m > 0]
    m = plan.motions[index] if 0 <= index < len(plan.motions) else None
    if isinstance(m, Straight) and m.length_m > 0:
        ux, uy = _unit(m)
        along = min(max((pose.x_m - m.from_m[0]) * ux + (pose.y_m - m.from_m[1]) * uy, 0.0),
                    m.length_m)
        if along > 0:
            out.append((m.from_m, (m.from_m[0] + ux * along, m.from_m[1] + uy * along)))
    return tuple(out)


@dataclass(frozen=True)
class ReplanResult:
    """The shell's answer to request ``request_id``: ``source`` ``"service"`` or ``"local"``
    with its ``plan``, or None (no admissible way on); ``resumes_at``/``waypoint``: the local
    replan's; ``note``: why the planner service's plan is not the one (empty when it is, or
    when it was not asked)."""

    request_id: int
    source: str | None
    plan: Plan | None
    resumes_at: int | None = None
    waypoint: tuple[float, float] | None = None
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"request_id": self.request_id, "source": self.source,
                "plan": None if self.plan is None else self.plan.to_json(),
                "resumes_at": self.resumes_at,
                "waypoint_m": None if self.waypoint is None else list(self.waypoint),
                "note": self.note}

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> ReplanResult:
        """A recorded result (the capture's ``/replan``), for a replay."""
        w = doc.get("waypoint_m")
        return cls(int(doc["request_id"]), doc.get("source"),
                   None if doc.get("plan") is None else plan_from_json(doc["plan"]),
                   doc.get("resumes_at"), None if w is None else (float(w[0]), float(w[1])),
                   str(doc.get("note", "")))


def run_replan(req: ReplanRequest, ask: AskPlanner | None,
               accept: Callable[[Plan], None] | None = None) -> ReplanResult:
    """The replan's work (in a worker thread; a plan that cannot be made is a result, not an
    error): the planner service's plan when asked and it passes :func:`check_fits_bed_exact`
    on the working bed and ``accept`` (the robot's own plan check, raising PlanError:
    :meth:`raptor.runtime.ceiling.Ceiling.check_plan`, whose exact check and corridors are
    long on a big bed and so are done here and remembered, not in the tick), else the local
    replan's (``accept`` run on it too, for the same reason), else none."""
    note = ""
    if req.service:
        if ask is None:
            note = "planner service: no link to ask one"
        else:
            try:
                plan = plan_from_json(ask(req.service_json(), req.timeout_s))
                check_fits_bed_exact(plan, req.bed)
                if accept is not None:
                    accept(plan)
                return ReplanResult(req.id, "service", plan)
            except RaptorError as exc:
                note = f"planner service: {exc}"
        log.warning("blocked: %s; replanning locally", note)
    # imported here: the local replanner (shapely cell geometry, the footprint ordering)
    # is needed only once a robot is blocked, and every `raptor run`/`replay` would pay for it
    from raptor.mission.replan_local import replan_rest

    local = replan_rest(req.plan, req.blocked_index, req.pose, req.bed)
    if local is None:
        return ReplanResult(req.id, None, None, note=note)
    if accept is not None:
        try:
            accept(local.plan)
        except RaptorError:
            pass                      # the core refuses it, with this reason, remembered
    return ReplanResult(req.id, "local", local.plan, local.resumes_at, local.waypoint, note)


@dataclass(frozen=True)
class Replan:
    """One replan (or the reason there was none) for the status and the obstacle topic;
    ``source``: ``"service"`` or ``"local"`` (None: no plan)."""

    t_s: float
    blocked_index: int
    obstacle: int | None
    resumes_at: int | None
    waypoint: tuple[float, float] | None
    given_up_rows: tuple[int, ...]
    given_up_row_m: float
    given_up_m2: float | None
    reason: str
    source: str | None = None

    def to_json(self) -> dict[str, object]:
        return {"t_s": self.t_s, "source": self.source, "blocked_index": self.blocked_index,
                "obstacle": self.obstacle, "resumes_at": self.resumes_at,
                "waypoint_m": None if self.waypoint is None else
                [round(self.waypoint[0], 3), round(self.waypoint[1], 3)],
                "given_up_rows": list(self.given_up_rows),
                "given_up_row_m": round(self.given_up_row_m, 3),
                "given_up_m2": None if self.given_up_m2 is None else round(self.given_up_m2, 3),
                "reason": self.reason}


def given_up_by(plan: Plan, blocked_index: int, pose: Pose2D,
                new: Plan) -> tuple[tuple[int, ...], float, float | None]:
    """(rows given up, row length given up in m, its area in m² or None) when ``new``
    replaces the rest of ``plan`` from ``blocked_index``; see the module docstring."""
    rest: dict[int, float] = {}
    for i, m in enumerate(plan.motions[blocked_index:], start=blocked_index):
        if not isinstance(m, Straight) or m.row is None:
            continue
        length = m.length_m
        if i == blocked_index:
            ux, uy = _unit(m)
            along = (pose.x_m - m.from_m[0]) * ux + (pose.y_m - m.from_m[1]) * uy
            length -= min(max(along, 0.0), m.length_m)
        rest[m.row] = rest.get(m.row, 0.0) + length
    rows = [m for m in new.motions if isinstance(m, Straight) and m.row is not None]
    kept = {m.row for m in rows}
    length = max(sum(rest.values()) - sum(m.length_m for m in rows), 0.0)
    spacing = row_spacing_m(plan)
    return (tuple(r for r in rest if r not in kept), length,
            None if spacing is None else length * spacing)



def row_spacing_m(plan: Plan) -> float | None:
    """The smallest distance between two distinct parallel rows of ``plan`` (None: none)."""
    lines: list[tuple[float, float, float]] = []   # heading mod pi, unit normal offset
    for m in plan.motions:
        if isinstance(m, Straight) and m.row is not None and m.length_m > 0:
            ux, uy = _unit(m)
            heading = math.atan2(uy, ux) % math.pi
            nx, ny = -math.sin(heading), math.cos(heading)
            lines.append((heading, nx * m.from_m[0] + ny * m.from_m[1], float(m.row)))
    best: float | None = None
    for i, (h1, o1, r1) in enumerate(lines):
        for h2, o2, r2 in lines[i + 1:]:
            dh = abs(h1 - h2)
            if r1 == r2 or min(dh, math.pi - dh) > 1e-3:
                continue
            d = abs(o1 - o2)
            if d > 1e-6 and (best is None or d < best):
                best = d
    return best


def _unit(m: Straight) -> tuple[float, float]:
    n = max(m.length_m, 1e-12)
    return (m.to_m[0] - m.from_m[0]) / n, (m.to_m[1] - m.from_m[1]) / n
