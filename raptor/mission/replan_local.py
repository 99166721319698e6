"""Replan the rest of a plan on the robot, around what it found: pure, fast, checked.

Why: a blocked robot (:mod:`raptor.mission.blocked`) has marked a keep-out in its working copy
of the bed; without a laptop it must still finish what it can. :func:`replan_rest` gives up the
rest of the motion it was blocked on and looks, in plan order, for the first later motion ``j``
it can reach: the new plan starts at the robot's pose, drives straight to an optional detour
waypoint, and then runs ``plan.motions[j:]`` (their own approaches: the turn and drive onto
each motion, exactly as the mission drives them). Waypoints are tried nearest first: none, then
points beside the robot (perpendicular to its heading, either side, at the body's turning
radius plus clearance times 1…3) — a detour around the keep-out in the body's configuration
space, sideways off the row and then on. A candidate is accepted only when the whole new plan
passes the same exact check as any uploaded plan (:func:`raptor.geofence.check_fits_bed_exact`:
every placement, straight and turn, clear of everything the working bed forbids, keep-outs
included). ``None``: no admissible way on — the robot stops and asks for an operator.

Rows keep their numbers, so the rows completed before stay completed and the rows given up are
exactly the ones missing from the new plan (:attr:`LocalPlan.given_up_rows`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from raptor.bed import Bed
from raptor.geofence import DEFAULT_BODY, DEFAULT_CLEARANCE_M, BodyGeometry, check_fits_bed_exact
from raptor.plan import Plan, PlanError, Pose2D, Straight

#: detour offsets tried, in multiples of (turning radius + clearance)
DETOUR_STEPS = (1.0, 2.0, 3.0)


@dataclass(frozen=True)
class LocalPlan:
    """The new plan, the index in the old plan it resumes at, the waypoint (or None) and the
    rows of the old plan at or after ``blocked_index`` that it no longer drives."""

    plan: Plan
    resumes_at: int
    waypoint: tuple[float, float] | None
    given_up_rows: tuple[int, ...]


def replan_rest(plan: Plan, blocked_index: int, pose: Pose2D, bed: Bed,
                body: BodyGeometry = DEFAULT_BODY,
                clearance_m: float = DEFAULT_CLEARANCE_M) -> LocalPlan | None:
    """See the module docstring. ``bed`` is the working bed (with the keep-outs)."""
    step = body.turn_radius_m + clearance_m
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    waypoints: list[tuple[float, float] | None] = [None]
    for k in DETOUR_STEPS:
        for side in (1.0, -1.0):
            waypoints.append((pose.x_m - side * k * step * s, pose.y_m + side * k * step * c))
    rows_after = [m.row for m in plan.motions[blocked_index:]
                  if isinstance(m, Straight) and m.row is not None]
    for j in range(blocked_index + 1, len(plan.motions)):
        for w in waypoints:
            lead = () if w is None else (
                Straight((pose.x_m, pose.y_m), w, cell=plan.motions[j].cell),)
            candidate = replace(plan, start=pose, motions=lead + tuple(plan.motions[j:]),
                                bed_ref=None,
                                meta={**plan.meta, "replanned_from": blocked_index})
            try:
                check_fits_bed_exact(candidate, bed, body, clearance_m)
            except PlanError:
                continue
            kept = {m.row for m in candidate.motions if isinstance(m, Straight)}
            return LocalPlan(candidate, j, w, tuple(r for r in rows_after if r not in kept))
    return None
