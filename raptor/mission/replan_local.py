"""Replan the rest of a plan on the robot, around what it found: pure, fast, checked.

Why: a blocked robot (:mod:`raptor.mission.blocked`) has marked a keep-out in its working copy
of the bed; without a laptop it must still finish what it can — the rows the keep-out cuts
included, not just the rows after them.

:func:`replan_rest` keeps the rest of the plan and cuts out only what the keep-outs forbid:

1. The rest is the blocked motion from the robot's projection on it, then every later motion.
2. Each straight is cut to the parts of it where the body (grown by clearance and the tracking
   margin) meets no keep-out (:func:`raptor.mission.replan_space.clear_intervals`, exact for
   polygons). A row keeps its parts (its number too), each cut end moved back to where the
   body can turn in place; a part shorter than :data:`MIN_PIECE_M` is dropped. A transition
   or connector the keep-outs cut is dropped whole, and so is an in-place turn whose disc
   meets one: the connectors below replace them.
3. The kept motions near the cut are put in a better order, each row either way
   (:func:`raptor.footprint.replan_order.reorder`, the costs
   :meth:`raptor.mission.replan_space.ReplanSpace.connector_lengths`): the robot finishes one
   side of the keep-out before crossing to the other, instead of detouring round it once per
   row it cuts. Then they are chained from the robot's pose: where one ends away from where the next
   begins and the straight between them meets a keep-out, a connector is inserted — the
   shortest path in the turning C-space of the working bed
   (:meth:`raptor.mission.replan_space.ReplanSpace.path`), off the row, past the keep-out and
   back onto the row's line. A motion no connector reaches is given up.
4. The whole new plan must pass :func:`raptor.geofence.check_fits_bed_exact` on the working
   bed (every placement, straight and turn, clear of everything it forbids). When a placement
   fails, the kept motion it belongs to (or that its connector leads to) is given up and the
   chain rebuilt, at most :data:`REPAIR_ROUNDS` times. A leg between two kept motions is
   driven straight only when the body along it keeps the keep-outs' margin and the bed's
   clearance from everything else (a rod, the outline:
   :func:`raptor.mission.replan_space.straight_clear`), else it is a connector. ``None``: no
   admissible way on — the robot stops and asks for an operator.

Rows keep their numbers, so the rows completed before stay completed. What is given up is
measured, not assumed: per row, its length in the rest of the old plan minus its length in the
new one (:attr:`LocalPlan.given_up_row_m`, :attr:`LocalPlan.given_up_rows`: the rows that lost
any length, :attr:`LocalPlan.lost_rows`: those not driven at all any more).
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from dataclasses import dataclass, replace

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon

from raptor.bed import Bed
from raptor.body import DEFAULT_TRACKING_M
from raptor.footprint.replan_order import reorder
from raptor.footprint.replan_seen import reversal_keeps_swath
from raptor.geofence import DEFAULT_BODY, DEFAULT_CLEARANCE_M, BodyGeometry, check_plan
from raptor.mission.replan_space import ReplanSpace, clear_intervals, keepouts, straight_clear
from raptor.plan import Motion, MotionRole, Plan, Pose2D, Rotate, Straight

#: a row part shorter than this is not worth the detour to it (m)
MIN_PIECE_M = 0.05
#: rounds of giving up a motion whose placement fails the exact check
REPAIR_ROUNDS = 8
_GAP_M = 1e-6


@dataclass(frozen=True)
class LocalPlan:
    """The new plan; the index in the old plan of the first motion it drives (in part or
    whole); the first bend of the detour from the robot (or None: straight on); the rows of
    the old plan at or after ``blocked_index`` that lost length (in part or whole), those
    of them not driven at all any more, and the row length given up (m)."""

    plan: Plan
    resumes_at: int
    waypoint: tuple[float, float] | None
    given_up_rows: tuple[int, ...]
    lost_rows: tuple[int, ...]
    given_up_row_m: float


@dataclass(frozen=True)
class _Kept:
    """A motion of the old plan (``index``) kept in the new one, maybe cut to a part."""

    index: int
    motion: Motion


def _start(m: Motion) -> tuple[float, float]:
    return m.at_m if isinstance(m, Rotate) else m.from_m


def _end(m: Motion) -> tuple[float, float]:
    return m.at_m if isinstance(m, Rotate) else m.to_m


def _point(a: tuple[float, float], b: tuple[float, float], t: float) -> tuple[float, float]:
    n = math.dist(a, b)
    return (float(a[0] + (b[0] - a[0]) * t / n), float(a[1] + (b[1] - a[1]) * t / n))


def _rest(plan: Plan, blocked_index: int, pose: Pose2D) -> list[_Kept]:
    """The blocked motion from the robot's projection on it, then every later motion."""
    out = []
    for i, m in enumerate(plan.motions[blocked_index:], start=blocked_index):
        if i == blocked_index and isinstance(m, Straight) and m.length_m > 0:
            ux, uy = ((m.to_m[0] - m.from_m[0]) / m.length_m,
                      (m.to_m[1] - m.from_m[1]) / m.length_m)
            along = (pose.x_m - m.from_m[0]) * ux + (pose.y_m - m.from_m[1]) * uy
            along = min(max(along, 0.0), m.length_m)
            m = replace(m, from_m=_point(m.from_m, m.to_m, along) if along > 0 else m.from_m)
        out.append(_Kept(i, m))
    return out


def _cut(rest: list[_Kept], keep: list[Polygon], space: ReplanSpace, body: BodyGeometry,
         grow_m: float) -> list[_Kept]:
    """Step 2 of the module docstring."""
    r_turn = body.turn_radius_m + grow_m
    reach = math.hypot(max(body.front_m, body.back_m) + grow_m, body.half_width_m + grow_m)
    geoms = [Point(m.at_m) if isinstance(m, Rotate) else
             LineString([m.from_m, m.to_m]) if m.length_m > 0 else Point(m.from_m)
             for m in (k.motion for k in rest)]
    away = shapely.distance(np.array(geoms, dtype=object), MultiPolygon(keep)) if keep \
        else np.full(len(rest), math.inf)
    out: list[_Kept] = []
    for k, d in zip(rest, away, strict=True):
        m = k.motion
        if isinstance(m, Rotate):
            if d >= r_turn:
                out.append(k)
            continue
        length = m.length_m
        if d >= reach or length < 1e-9:
            out.append(k)
            continue
        free = clear_intervals(m.from_m, m.to_m, keep, body, grow_m)
        if free == [(0.0, length)]:
            out.append(k)
            continue
        if m.row is None:
            continue
        turnable = space.turnable(m.from_m, m.to_m)
        for lo, hi in free:
            if lo > 0:
                lo = min((max(lo, a) for a, b in turnable if b >= lo), default=math.inf)
            if hi < length:
                hi = max((min(hi, b) for a, b in turnable if a <= hi), default=-math.inf)
            if hi - lo >= MIN_PIECE_M:
                out.append(_Kept(k.index, replace(m, from_m=_point(m.from_m, m.to_m, lo),
                                                  to_m=_point(m.from_m, m.to_m, hi))))
    return out


def _reordered(plan: Plan, kept: list[_Kept], pose: Pose2D, bed: Bed, keep: list[Polygon],
               space: ReplanSpace, body: BodyGeometry, clearance_m: float) -> list[_Kept]:
    """Step 3's order (the module docstring); the kept motions as they were when it gains
    nothing."""
    new = reorder([k.motion for k in kept], (pose.x_m, pose.y_m), None,
                  lambda pts: space.connector_lengths(pts, bed, keep, body, clearance_m),
                  reversal_keeps_swath(plan))
    return kept if new is None else [_Kept(kept[i].index, m) for i, m in new]


def _leg(p: tuple[float, float], q: tuple[float, float], bed: Bed, keep: list[Polygon],
         space: ReplanSpace, body: BodyGeometry, clearance_m: float
         ) -> list[tuple[float, float]] | None:
    """The way from ``p`` to ``q``: ``[p, q]`` when the straight between them is clear
    (:func:`straight_clear`: the mission drives it as it would have), else a connector in the
    C-space (from and to the nearest turning poses when an end lies outside it); None: none."""
    if math.dist(p, q) <= _GAP_M or straight_clear(p, q, bed, keep, body, clearance_m):
        return [p, q]
    a = p if space.covers(p) else space.nearest(p)
    b = q if space.covers(q) else space.nearest(q)
    mid = None if a is None or b is None else space.path(a, b)
    if mid is None:
        return None
    pts = [p, *mid, q]
    return [x for i, x in enumerate(pts) if i == 0 or math.dist(x, pts[i - 1]) > _GAP_M]


def _chain(kept: list[_Kept], pose: Pose2D, bed: Bed, keep: list[Polygon],
           space: ReplanSpace, body: BodyGeometry, clearance_m: float
           ) -> tuple[list[Motion], list[int], list[_Kept], tuple[float, float] | None]:
    """Step 3: the motions, the kept motion each belongs to, the kept motions reached and the
    first bend of the first connector."""
    motions: list[Motion] = []
    owner: list[int] = []
    reached: list[_Kept] = []
    waypoint: tuple[float, float] | None = None
    cur = (pose.x_m, pose.y_m)
    for k in kept:
        leg = _leg(cur, _start(k.motion), bed, keep, space, body, clearance_m)
        if leg is None:
            continue
        if len(leg) > 2:
            if not motions and waypoint is None:
                waypoint = leg[1]
            for a, b in itertools.pairwise(leg):
                motions.append(Straight(a, b, cell=k.motion.cell, role=MotionRole.CONNECTOR))
                owner.append(len(reached))
        motions.append(k.motion)
        owner.append(len(reached))
        reached.append(k)
        cur = _end(k.motion)
    return motions, owner, reached, waypoint


def _row_lengths(motions: list[Motion] | tuple[Motion, ...]) -> dict[int, float]:
    out: dict[int, float] = defaultdict(float)
    for m in motions:
        if isinstance(m, Straight) and m.row is not None:
            out[m.row] += m.length_m
    return out


def replan_rest(plan: Plan, blocked_index: int, pose: Pose2D, bed: Bed,
                body: BodyGeometry = DEFAULT_BODY,
                clearance_m: float = DEFAULT_CLEARANCE_M) -> LocalPlan | None:
    """See the module docstring. ``bed`` is the working bed (with the keep-outs)."""
    grow_m = clearance_m + DEFAULT_TRACKING_M
    space = ReplanSpace.of(bed, body, clearance_m)
    keep = keepouts(bed)
    rest = _rest(plan, blocked_index, pose)
    kept = _reordered(plan, _cut(rest, keep, space, body, grow_m), pose, bed, keep, space,
                      body, clearance_m)
    for _ in range(REPAIR_ROUNDS + 1):
        motions, owner, reached, waypoint = _chain(kept, pose, bed, keep, space, body,
                                                   clearance_m)
        if not motions:
            return None
        candidate = replace(plan, start=pose, motions=tuple(motions), bed_ref=None,
                            meta={**plan.meta, "replanned_from": blocked_index})
        bad = check_plan(candidate, bed, body, clearance_m)
        if not bad:
            break
        if any(v.motion is None for v in bad):
            return None
        drop = {id(reached[owner[v.motion]]) for v in bad if v.motion is not None}
        kept = [k for k in reached if id(k) not in drop]
    else:
        return None
    before = _row_lengths([k.motion for k in rest])
    after = _row_lengths(candidate.motions)
    lost = {r: max(before[r] - after.get(r, 0.0), 0.0) for r in before}
    given = tuple(sorted(r for r, d in lost.items() if d > 1e-3))
    return LocalPlan(candidate, reached[0].index, waypoint, given,
                     tuple(r for r in given if after.get(r, 0.0) <= 1e-9),
                     sum(d for r, d in lost.items() if r in given))
