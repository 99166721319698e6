"""The planner service's replan: the rest of a plan, from where a blocked robot stands, around
the keep-outs it marked — the ceiling planner's machinery with the plan's mount kept.

Why: a robot blocked by something the bed file does not show marks a keep-out and asks the
laptop (``<prefix>/planner/replan``, docs/link.md) for the rest of its coverage before it
falls back to its own local detour (:mod:`raptor.mission.replan_local`), which gives up the
rest of the blocked row and never returns to what lies beyond the obstacle.

Contract of :func:`replan_rest_cspace` (pure, no optimisation; the mount — the camera's
footprint — is the old plan's, so every row it keeps sees what it saw):

1. the C-space of the working bed (:class:`raptor.footprint.cspace.CSpace`) held to what the
   robot accepts: the surveyed bed's parts at the geofence's clearance plus its tracking
   margin (the robot's upload check, :func:`raptor.mission.geofence_guard.check_upload`), the
   keep-outs the robot marked (``found-<index>``) at the clearance alone (as its local replan
   holds them: the robot backs off only far enough for that);
2. the rows still to drive: every row motion from ``blocked_index`` on whose row is not in
   ``rows_completed``, the blocked one from the robot's projection on it, each cut to the
   stretch that still sees something the robot has not seen (``driven``: its coverage so far,
   :mod:`raptor.footprint.replan_seen`; a row seen whole is not driven again). Each is clipped to
   the pieces of its line where the row rectangle is clear (:meth:`CSpace.row_blocked`) and
   whose ends lie where the robot can turn in place (:meth:`CSpace.turn_intervals`); a row
   the keep-out crosses becomes two pieces with the same row number, and the part beyond the
   obstacle is driven;
3. the end-of-row scans are kept where they stand at a kept piece's end; every transition,
   connector and turn of the old plan is dropped and rebuilt;
4. the pieces in the old plan's order (its tour was optimised by the ceiling planner), except
   near the cut: there :func:`raptor.footprint.replan_order.reorder` (shared with the robot's
   local replan) orders them, each row either way, by the roadmap's connector lengths, so the
   robot finishes one side of the keep-out before crossing to the other; joined from the
   robot's pose by shortest paths in the turning C-space
   (:meth:`raptor.footprint.order.Roadmap.path`), with the turns onto each leg, and on to the
   old plan's end point;
5. the whole plan must pass :func:`raptor.geofence.check_fits_bed_exact` on the working bed
   and the robot's upload check on the surveyed bed; else :class:`PlanError` (the robot then
   replans locally).

The answer (:func:`replan_request`) is a ``raptor.plan/1`` document without a bed reference
(it is driven on the robot's working bed, not the surveyed one) whose ``replan`` field says
what was kept and given up.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely.geometry

from raptor.bed import Bed, BedError, bed_from_json
from raptor.body import DEFAULT_BODY, BodyGeometry
from raptor.errors import PlanError, UsageError
from raptor.footprint.cspace import CSpace, complement, to_bed, to_sweep
from raptor.footprint.order import Roadmap
from raptor.footprint.replan_order import reorder
from raptor.footprint.replan_seen import (
    Segment,
    plan_footprint,
    reversal_keeps_swath,
    seen_area,
    unseen_span,
)
from raptor.footprint.sweep import RobotBody
from raptor.geofence import DEFAULT_CLEARANCE_M, DEFAULT_TRACKING_M, check_fits_bed_exact
from raptor.plan import MotionRole, Plan, Pose2D, Rotate, Straight, plan_from_json, plan_hash

#: a clipped row piece shorter than this is not worth the turns onto it
MIN_PIECE_M = 0.05
#: two points this close are the same place (a scan at a row's end)
SAME_POINT_M = 1e-6
REQUEST_FIELDS = ("bed_file", "plan", "pose", "blocked_index", "rows_completed")
#: optional request fields: the straights the robot drove (docs/link.md)
OPTIONAL_FIELDS = ("driven_m",)
#: meta keys of the old plan not carried into the replan (the optimiser's front, the cells'
#: outlines: large, and about the old plan's search, not the new plan)
DROPPED_META = ("front", "cells", "unseeable", "zigzag", "objectives", "predicted",
                "true_coverage", "selection", "algorithm", "wall_s")


@dataclass(frozen=True)
class ServiceReplan:
    """The new plan and what it kept: the old row numbers it drives, those it gives up, those
    it split or shortened (``clipped_rows``), the row metres it drops around the keep-outs,
    and those it does not drive because the robot has seen what they would (``seen_row_m``,
    with the rows dropped whole for it: ``seen_rows``)."""

    plan: Plan
    kept_rows: tuple[int, ...]
    given_up_rows: tuple[int, ...]
    clipped_rows: tuple[int, ...]
    given_up_row_m: float
    seen_row_m: float = 0.0
    seen_rows: tuple[int, ...] = ()


def replan_request(request: Any, progress: Callable[[float], None] | None = None) -> dict:
    """The planner service's entry point (``planner/replan``): request fields
    :data:`REQUEST_FIELDS` (docs/link.md) in, the new plan document out."""
    plan, bed, pose, index, done, driven = parse_replan_request(request)
    res = replan_rest_cspace(plan, index, pose, done, bed, driven=driven)
    if progress is not None:
        progress(1.0)
    doc = res.plan.to_json()
    doc["replan"] = {"from_plan": plan_hash(plan), "blocked_index": index,
                     "kept_rows": list(res.kept_rows), "given_up_rows": list(res.given_up_rows),
                     "clipped_rows": list(res.clipped_rows),
                     "given_up_row_m": round(res.given_up_row_m, 3),
                     "seen_rows": list(res.seen_rows), "seen_row_m": round(res.seen_row_m, 3),
                     "method": "cspace"}
    return doc


def parse_replan_request(request: Any) -> tuple[Plan, Bed, Pose2D, int, tuple[int, ...],
                                                tuple[Segment, ...]]:
    """Validate a replan request; errors name the field (:class:`UsageError`)."""
    if not isinstance(request, dict):
        raise UsageError("request", "must be a JSON object")
    unknown = sorted(set(request) - set(REQUEST_FIELDS) - set(OPTIONAL_FIELDS) - {"schema"})
    if unknown:
        raise UsageError(unknown[0], f"unknown field; allowed: "
                                     f"{', '.join(REQUEST_FIELDS + OPTIONAL_FIELDS)}")
    for key in REQUEST_FIELDS:
        if key not in request:
            raise UsageError(key, "missing")
    try:
        bed = bed_from_json(request["bed_file"], "bed_file")
    except BedError as exc:
        raise UsageError("bed_file", str(exc)) from None
    try:
        plan = plan_from_json(request["plan"])
    except PlanError as exc:
        raise UsageError("plan", str(exc)) from None
    pose_doc = request["pose"]
    if not isinstance(pose_doc, dict) or set(pose_doc) != {"x_m", "y_m", "yaw_rad"} or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in pose_doc.values()):
        raise UsageError("pose", f"must be {{x_m, y_m, yaw_rad}} finite numbers, got "
                         f"{pose_doc!r:.80}")
    pose = Pose2D(float(pose_doc["x_m"]), float(pose_doc["y_m"]), float(pose_doc["yaw_rad"]))
    index = request["blocked_index"]
    if isinstance(index, bool) or not isinstance(index, int) or \
            not 0 <= index < len(plan.motions):
        raise UsageError("blocked_index", f"must be a motion index in [0, "
                         f"{len(plan.motions) - 1}], got {index!r}")
    done = request["rows_completed"]
    if not isinstance(done, list) or not all(
            isinstance(r, int) and not isinstance(r, bool) and r >= 0 for r in done):
        raise UsageError("rows_completed", f"must be a list of row numbers, got {done!r:.80}")
    return plan, bed, pose, index, tuple(done), _driven(request.get("driven_m", []))


def _driven(doc: Any) -> tuple[Segment, ...]:
    """``driven_m``: a list of straights ``[[x0, y0], [x1, y1]]`` (m)."""
    def point(p: Any) -> tuple[float, float] | None:
        if isinstance(p, list) and len(p) == 2 and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in p):
            return float(p[0]), float(p[1])
        return None

    out: list[Segment] = []
    for seg in doc if isinstance(doc, list) else [doc]:
        a = b = None
        if isinstance(seg, list) and len(seg) == 2:
            a, b = point(seg[0]), point(seg[1])
        if a is None or b is None:
            raise UsageError("driven_m", f"must be a list of straights [[x0, y0], [x1, y1]] "
                                         f"in metres, got {seg!r:.80}")
        out.append((a, b))
    return tuple(out)


def replan_rest_cspace(plan: Plan, blocked_index: int, pose: Pose2D,
                       rows_completed: tuple[int, ...], bed: Bed,
                       body: BodyGeometry = DEFAULT_BODY,
                       clearance_m: float = DEFAULT_CLEARANCE_M,
                       driven: tuple[Segment, ...] = ()) -> ServiceReplan:
    """See the module docstring. ``bed`` is the working bed (with the keep-outs), ``driven``
    the straights the robot drove so far."""
    half_length = max(body.front_m, body.back_m)
    surveyed, held = _beds(bed, DEFAULT_TRACKING_M)
    cs = CSpace.of(held, RobotBody(length_m=2 * half_length, width_m=2 * body.half_width_m),
                   clearance_m, DEFAULT_TRACKING_M)
    if not bool(cs.contains_turn(np.array([[pose.x_m, pose.y_m]]))[0]):
        raise PlanError(f"the robot at ({pose.x_m:.2f}, {pose.y_m:.2f}) m has no room to turn "
                        "in place there on the working bed")
    done = set(rows_completed)
    footprint = plan_footprint(plan) if driven else None
    seen = seen_area(footprint, driven) if footprint is not None else None
    target = bed.outline.difference(bed.openings)
    seen_m = 0.0
    seen_rows: set[int] = set()
    anchors: list[Straight | Rotate] = []
    remaining: dict[int, float] = {}
    driven_rows: dict[int, float] = {}
    clipped: set[int] = set()
    for i in range(blocked_index, len(plan.motions)):
        m = plan.motions[i]
        if isinstance(m, Straight) and m.row is not None and m.row not in done:
            a, b = _projection(m, pose) if i == blocked_index else m.from_m, m.to_m
            if footprint is not None and seen is not None and math.dist(a, b) > 0:
                span = unseen_span(a, b, footprint, seen, target)
                seen_m += math.dist(a, b) - (0.0 if span is None else math.dist(*span))
                if span is None:
                    seen_rows.add(m.row)
                    continue
                a, b = span
            remaining[m.row] = remaining.get(m.row, 0.0) + math.dist(a, b)
            pieces = _clip_row(cs, a, b)
            if i == blocked_index:
                pieces = _beyond_the_mark(bed, a, b, pieces)
            for pa, pb in pieces:
                anchors.append(Straight(pa, pb, m.row, m.cell, MotionRole.ROW))
                driven_rows[m.row] = driven_rows.get(m.row, 0.0) + math.dist(pa, pb)
            if pieces != [(a, b)]:
                clipped.add(m.row)
        elif isinstance(m, Rotate) and m.role is MotionRole.SCAN:
            anchors.append(m)
    anchors = _attached_scans(anchors)
    roadmap = Roadmap(cs.turn, cs.turn_base, cs.rod_octagons)
    end = _end_point(plan)
    if end is not None and not bool(cs.contains_turn(np.array([end]))[0]):
        end = None
    ordered = reorder(anchors, (pose.x_m, pose.y_m), end,
                      lambda pts: roadmap.distances(pts, pts), reversal_keeps_swath(plan))
    if ordered is not None:
        anchors = [m for _, m in ordered]
    motions: list[Straight | Rotate] = []
    pos, heading = (pose.x_m, pose.y_m), pose.yaw_rad
    for anchor in anchors:
        start = anchor.from_m if isinstance(anchor, Straight) else anchor.at_m
        pos, heading = _connect(roadmap, motions, pos, heading, start)
        if isinstance(anchor, Straight):
            pos, heading = _turn_and_drive(motions, pos, heading, anchor)
        else:
            motions.append(anchor)
            heading = anchor.heading_rad
    if end is not None:
        try:
            pos, heading = _connect(roadmap, motions, pos, heading, end)
        except PlanError:
            pass   # the old end is cut off: the plan ends where its last row does
    if not motions:
        raise PlanError("nothing of the plan is left to drive around the keep-outs")
    meta = {k: v for k, v in plan.meta.items() if k not in DROPPED_META}
    meta["replanned_from"] = blocked_index
    new = Plan(plan.bed_length_m, plan.bed_width_m, pose, tuple(motions), meta, None)
    check_fits_bed_exact(new, bed, body, clearance_m)
    check_fits_bed_exact(new, surveyed, body, clearance_m, DEFAULT_TRACKING_M)
    kept = tuple(sorted(driven_rows))
    return ServiceReplan(new, kept, tuple(r for r in remaining if r not in driven_rows),
                         tuple(sorted(clipped)),
                         max(sum(remaining.values()) - sum(driven_rows.values()), 0.0),
                         seen_m, tuple(sorted(seen_rows - set(driven_rows))))


def _beyond_the_mark(bed: Bed, a: tuple[float, float], b: tuple[float, float],
                     pieces: list[tuple[tuple[float, float], tuple[float, float]]]
                     ) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Of the blocked motion's pieces from ``a`` (the robot, backed off) to ``b``, those past
    the first mark on it: the robot drove it up to the contact, so a piece before the mark is
    the way it backed off over, seen already (driving it again only brings the body back to
    the obstacle to turn). Without a mark on it, all of them."""
    marks = [shapely.geometry.shape(f["geometry"]) for f in bed.doc["features"] if _is_mark(f)]
    line = shapely.geometry.LineString([a, b])
    hit = line.intersection(shapely.unary_union(marks)) if marks else None
    if hit is None or hit.is_empty:
        return pieces
    t_mark = min(line.project(shapely.geometry.Point(c)) for c in shapely.get_coordinates(hit))
    return [(pa, pb) for pa, pb in pieces if line.project(shapely.geometry.Point(pb)) > t_mark]


def _beds(bed: Bed, tracking_m: float) -> tuple[Bed, Bed]:
    """(the surveyed bed: without the robot's marks; the bed to plan on: the marks shrunk by
    ``tracking_m``, so that a C-space with that tracking margin holds them at the clearance)."""
    features = bed.doc["features"]
    marked = [f for f in features if _is_mark(f)]
    surveyed = dict(bed.doc, features=[f for f in features if not _is_mark(f)])
    held = dict(bed.doc, features=[f if not _is_mark(f) else _shrunk(f, tracking_m)
                                   for f in features])
    if not marked:
        return bed, bed
    return bed_from_json(surveyed, bed.name), bed_from_json(held, bed.name)


def _is_mark(feature: dict[str, Any]) -> bool:
    props = feature.get("properties") or {}
    return props.get("kind") == "keepout" and str(props.get("name", "")).startswith("found-")


def _shrunk(feature: dict[str, Any], by_m: float) -> dict[str, Any]:
    poly = shapely.geometry.shape(feature["geometry"]).buffer(-by_m, join_style="mitre")
    if poly.is_empty or poly.geom_type != "Polygon":
        return feature
    return dict(feature, geometry={"type": "Polygon", "coordinates": [
        [[float(x), float(y)] for x, y in poly.exterior.coords]]})


def _projection(m: Straight, pose: Pose2D) -> tuple[float, float]:
    """Where the robot stands along ``m`` (clamped to it)."""
    (ax, ay), (bx, by) = m.from_m, m.to_m
    n = max(m.length_m, 1e-12)
    ux, uy = (bx - ax) / n, (by - ay) / n
    s = min(max((pose.x_m - ax) * ux + (pose.y_m - ay) * uy, 0.0), m.length_m)
    return ax + s * ux, ay + s * uy


def _clip_row(cs: CSpace, a: tuple[float, float],
              b: tuple[float, float]) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The drivable pieces of the row a → b: row rectangle clear, both ends turnable."""
    if math.dist(a, b) < MIN_PIECE_M:
        return []
    phi = math.atan2(b[1] - a[1], b[0] - a[0])
    fr = cs.frame(phi)
    sw = to_sweep(np.array([a, b], float), phi)
    x0, x1, y = float(sw[0, 0]), float(sw[1, 0]), float(sw[0, 1])
    free = complement(cs.row_blocked(fr, [y])[0], x0, x1)
    turn = cs.turn_intervals(fr, [y])[0]
    out = []
    for lo, hi in free:
        ends = [(max(lo, t0), min(hi, t1)) for t0, t1 in turn if t1 >= lo and t0 <= hi]
        if not ends:
            continue
        s, e = ends[0][0], ends[-1][1]
        if e - s < MIN_PIECE_M:
            continue
        pa = a if abs(s - x0) < 1e-9 else _bed_point(s, y, phi)
        pb = b if abs(e - x1) < 1e-9 else _bed_point(e, y, phi)
        out.append((pa, pb))
    return out


def _bed_point(x: float, y: float, phi: float) -> tuple[float, float]:
    p = to_bed(np.array([[x, y]]), phi)[0]
    return float(p[0]), float(p[1])


def _attached_scans(anchors: list[Straight | Rotate]) -> list[Straight | Rotate]:
    """A scan is kept only where it stands at a kept row piece's end (or start): a row
    shortened by a keep-out does not drive back to its old end for the scan."""
    out: list[Straight | Rotate] = []
    for k, m in enumerate(anchors):
        if isinstance(m, Rotate):
            prev = next((a for a in reversed(anchors[:k]) if isinstance(a, Straight)), None)
            nxt = next((a for a in anchors[k + 1:] if isinstance(a, Straight)), None)
            if not ((prev is not None and math.dist(prev.to_m, m.at_m) < SAME_POINT_M)
                    or (nxt is not None and math.dist(nxt.from_m, m.at_m) < SAME_POINT_M)):
                continue
        out.append(m)
    return out


def _connect(roadmap: Roadmap, motions: list[Straight | Rotate], pos: tuple[float, float],
             heading: float, target: tuple[float, float]) -> tuple[tuple[float, float], float]:
    """Append the shortest path in the turning C-space from ``pos`` to ``target``."""
    if math.dist(pos, target) < SAME_POINT_M:
        return pos, heading
    try:
        path = roadmap.path(pos, target)
    except ValueError:
        raise PlanError(f"no connector from ({pos[0]:.2f}, {pos[1]:.2f}) to ({target[0]:.2f}, "
                        f"{target[1]:.2f}) m inside the turning space") from None
    for p, q in itertools.pairwise(path):
        if math.dist(p, q) < SAME_POINT_M:
            continue
        pos, heading = _turn_and_drive(motions, pos, heading,
                                       Straight(p, q, None, None, MotionRole.CONNECTOR))
    return pos, heading


def _turn_and_drive(motions: list[Straight | Rotate], pos: tuple[float, float],
                    heading: float, s: Straight) -> tuple[tuple[float, float], float]:
    """The turn onto ``s`` (when it changes the heading), then ``s``."""
    want = math.atan2(s.to_m[1] - s.from_m[1], s.to_m[0] - s.from_m[0])
    if abs(math.remainder(want - heading, math.tau)) > 1e-6:
        motions.append(Rotate(s.from_m, want, None, MotionRole.TURN))
    motions.append(s)
    return s.to_m, want


def _end_point(plan: Plan) -> tuple[float, float] | None:
    """Where the old plan ends (beside a hatch, for a ceiling plan)."""
    for m in reversed(plan.motions):
        if isinstance(m, Straight):
            return m.to_m
    return None
