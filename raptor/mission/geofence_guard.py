"""The runtime geofence on a real ceiling: never drive the body over an opening or into a part.

Why: the plan was checked on upload, but the robot does not drive the plan exactly — it tracks
its lines within a few centimetres, aligns to a resumed motion from wherever it stands, and
the estimate can be wrong. So each tick the command is checked against the bed before it is
sent: the body is predicted along the command and, if it would come closer than
``clearance_m`` to anything the bed forbids (outside the outline, an outline hole, a void, a
hatch, an obstacle, a rod, a keep-out — :func:`raptor.geofence.check_plan`'s parts), the
command is refused with a reason naming the feature, before the body gets there.

Contract (pure, no clock; build one :class:`GeofenceGuard` per bed, reuse it every tick):

* :func:`check_upload` — at plan upload: the plan was made for this bed (its hash) and its
  body, with clearance and tracking margin, keeps clear at every placement
  (:func:`raptor.geofence.check_fits_bed_exact`); raises PlanError naming the first violation.
* :meth:`GeofenceGuard.check_command` — per tick, for a body command ``(v, ω)`` at a pose: the
  body is swept along the arc the command drives for ``react_s`` (the loop's latency) and then
  braking at the limits' decelerations to rest — the whole stopping distance — as the convex
  hull of the body at poses along that arc (each grown by the arc's sagitta between poses, so
  the hull never misses a corner's path). ``ok`` False: do not send it; stop.
  The common case (well clear) is one prepared ``contains`` test against the bed's free region
  eroded by the clearance; only a near case measures exact distances to the parts (STRtree)
  to decide and to name the part. A zero command is always allowed, and so is, when the body
  is already too close (the estimate moved), a command that only moves it away: a sweep no
  closer than the body is now, ending farther.
* :meth:`GeofenceGuard.prepare` — once per plan: the corridors the body may sweep along
  each of its motions and keep the clearance (from the placements' exact clearances); with
  them and the machine's motion index, the common case of :meth:`check_command` is a few
  dozen point-in-rectangle tests in plain arithmetic, without building any geometry.
* :meth:`GeofenceGuard.check_approach` — before entering a motion from wherever the robot is
  (a resume, a restart): the turn in place there, the straight to the motion's start and the
  turn onto it, as the machine's aligning drives them — exactly (turns as discs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from raptor import geofence
from raptor.bed import Bed
from raptor.geofence import DEFAULT_BODY, BodyGeometry, check_fits_bed_exact
from raptor.plan import Plan, Pose2D, Rotate

#: clearance the runtime stops at: plans keep DEFAULT_CLEARANCE_M + DEFAULT_TRACKING_M (5 cm),
#: so a body tracking within its margin never comes near this; estimate noise has 4 cm of room
DEFAULT_STOP_CLEARANCE_M = 0.01
_MAX_STEP_RAD = 0.1
_MAX_STEP_M = 0.05
#: which way each of BodyGeometry.corners() moves when the rectangle grows
_OUTWARD = ((1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0))


@dataclass(frozen=True)
class GuardVerdict:
    """``ok``: the command may be sent. ``clearance_m``: the predicted sweep's least distance
    to the part named by ``hit`` (``math.inf`` / None when the fast test found it well
    clear). ``reason``: one line for STATUS=, the state topic and the journal."""

    ok: bool
    clearance_m: float = math.inf
    hit: str | None = None
    reason: str | None = None


OK = GuardVerdict(True)


@dataclass(frozen=True)
class PlanCorridors:
    """:meth:`GeofenceGuard.prepare`'s result: per plan motion (−1: the start pose), rectangles
    ``(x0, y0, ax, ay, bx, by, l1, l2, grow)`` — a corner, the unit sides, their lengths,
    the growth — and discs ``(x, y, radius)``."""

    plan: Plan
    rects: tuple[tuple[int, tuple[float, ...]], ...]
    discs: tuple[tuple[int, tuple[float, float, float]], ...]


def check_upload(plan: Plan, bed: Bed, body: BodyGeometry = DEFAULT_BODY,
                 clearance_m: float = geofence.DEFAULT_CLEARANCE_M,
                 margin_m: float = geofence.DEFAULT_TRACKING_M) -> None:
    """Refuse (PlanError) a plan made for another bed or whose body comes too close to a
    forbidden part anywhere; see the module docstring."""
    check_fits_bed_exact(plan, bed, body, clearance_m, margin_m)


class GeofenceGuard:
    """See the module docstring. ``decel_m_s2`` / ``decel_rad_s2``: how the robot brakes
    (the runtime's ``max_accel_m_s2`` / ``max_alpha_rad_s2``)."""

    def __init__(self, bed: Bed, body: BodyGeometry = DEFAULT_BODY,
                 clearance_m: float = DEFAULT_STOP_CLEARANCE_M, *, react_s: float = 0.1,
                 decel_m_s2: float = 0.5, decel_rad_s2: float = 3.0) -> None:
        if not (clearance_m >= 0 and react_s >= 0 and decel_m_s2 > 0 and decel_rad_s2 > 0):
            raise ValueError("geofence guard: clearance and react_s ≥ 0, decelerations > 0")
        self.bed, self.body, self.clearance_m = bed, body, clearance_m
        self.react_s, self.decel_m_s2, self.decel_rad_s2 = react_s, decel_m_s2, decel_rad_s2
        self._parts = geofence._parts(bed)
        # the fast test is conservative: erode a little more than the clearance (the buffer's
        # arcs are inscribed polygons), an exact measure decides near cases
        grow = clearance_m / math.cos(math.pi / 32) + 1e-4
        allowed = bed.free.buffer(-grow, quad_segs=8)
        shapely.prepare(allowed)
        self._allowed = allowed
        self._corners = body.corners()
        self._names = {f.label: f"{f.label} {f.name!r}" for f in bed.features if f.name}
        self._search_m = clearance_m + float(self._parts.inflate_m.max(initial=0.0)) + 1e-6

    # ---- per tick ---------------------------------------------------------------------------

    def _travel(self, v_m_s: float, omega_rad_s: float) -> tuple[float, float]:
        """(distance, angle) the command drives before the robot is at rest."""
        s = v_m_s * self.react_s + math.copysign(v_m_s * v_m_s / (2 * self.decel_m_s2), v_m_s)
        th = (omega_rad_s * self.react_s
              + math.copysign(omega_rad_s * omega_rad_s / (2 * self.decel_rad_s2), omega_rad_s))
        return s, th

    def sweep_end(self, pose: Pose2D, v_m_s: float, omega_rad_s: float) -> Pose2D:
        """Where the command leaves the robot at rest."""
        s, th = self._travel(v_m_s, omega_rad_s)
        if abs(th) > 1e-9:
            r = s / th
            yaw = pose.yaw_rad + th
            return Pose2D(pose.x_m + r * (math.sin(yaw) - math.sin(pose.yaw_rad)),
                          pose.y_m - r * (math.cos(yaw) - math.cos(pose.yaw_rad)), yaw)
        return Pose2D(pose.x_m + s * math.cos(pose.yaw_rad),
                      pose.y_m + s * math.sin(pose.yaw_rad), pose.yaw_rad)

    def sweep_points(self, pose: Pose2D, v_m_s: float, omega_rad_s: float
                     ) -> list[tuple[float, float]]:
        """The corners of the body (grown by the sagitta) at poses along the stopping arc;
        their convex hull is :meth:`sweep`."""
        s, th = self._travel(v_m_s, omega_rad_s)
        n = max(1, math.ceil(max(abs(th) / _MAX_STEP_RAD, abs(s) / _MAX_STEP_M)))
        # a corner runs on a circle of radius ≤ |R| + turn radius about the arc's centre; the
        # hull's chords between poses miss at most that circle's sagitta: grow the corners
        sagitta = ((abs(s / th) + self.body.turn_radius_m) * (1 - math.cos(abs(th) / n / 2))
                   if abs(th) > 1e-9 else 0.0)
        corners = [(cx + ox * sagitta, cy + oy * sagitta)
                   for (cx, cy), (ox, oy) in zip(self._corners, _OUTWARD, strict=True)]
        pts: list[tuple[float, float]] = []
        x0, y0, yaw0 = pose.x_m, pose.y_m, pose.yaw_rad
        for k in range(n + 1):
            u = k / n
            yaw = yaw0 + th * u
            if abs(th) > 1e-9:
                r = s / th
                x = x0 + r * (math.sin(yaw) - math.sin(yaw0))
                y = y0 - r * (math.cos(yaw) - math.cos(yaw0))
            else:
                x, y = x0 + s * u * math.cos(yaw0), y0 + s * u * math.sin(yaw0)
            c, sn = math.cos(yaw), math.sin(yaw)
            pts += [(x + c * px - sn * py, y + sn * px + c * py) for px, py in corners]
        return pts

    def sweep(self, pose: Pose2D, v_m_s: float, omega_rad_s: float) -> Polygon:
        """The body's predicted sweep (without clearance) for the command at ``pose``."""
        hull = shapely.convex_hull(shapely.multipoints(
            np.array(self.sweep_points(pose, v_m_s, omega_rad_s))))
        if not isinstance(hull, Polygon):
            raise ValueError("geofence guard: degenerate sweep")
        return hull

    # ---- a plan's corridors -----------------------------------------------------------------

    def prepare(self, plan: Plan) -> PlanCorridors:
        """The plan's corridors (once per plan, at upload): for each placement of the body
        the plan makes (:func:`raptor.geofence.placements`) whose exact clearance c exceeds
        the guard's, the convex region the body may sweep and still keep the guard's
        clearance — a straight's rectangle grown by (c − clearance)/√2 on each side, a
        turn's disc by c − clearance. A tick whose sweep points all lie in one corridor of
        the current motion (or its neighbours) is clear without touching the bed."""
        items = geofence.placements(plan, self.body)
        rects: list[tuple[int, tuple[float, ...]]] = []
        discs: list[tuple[int, tuple[float, float, float]]] = []
        for p in items:
            key = -1 if p.motion is None else p.motion
            grow = self._clearance(p.geometry, p.inflate_m) - self.clearance_m
            if not grow > 0:
                continue
            if p.kind is geofence.Sweep.TURN:
                discs.append((key, (p.at_m[0], p.at_m[1], p.inflate_m + grow)))
                continue
            assert isinstance(p.geometry, Polygon)
            (x0, y0), (x1, y1), (x2, y2) = list(p.geometry.exterior.coords)[:3]
            l1, l2 = math.hypot(x1 - x0, y1 - y0), math.hypot(x2 - x1, y2 - y1)
            if l1 < 1e-9 or l2 < 1e-9 or len(p.geometry.exterior.coords) != 5:
                continue
            e = grow / math.sqrt(2.0)
            rects.append((key, (x0, y0, (x1 - x0) / l1, (y1 - y0) / l1, (x2 - x1) / l2,
                                (y2 - y1) / l2, l1, l2, e)))
        return PlanCorridors(plan, tuple(rects), tuple(discs))

    def _in_corridor(self, pts: list[tuple[float, float]], corridors: PlanCorridors,
                     motion_index: int) -> bool:
        near = (motion_index - 1, motion_index, motion_index + 1)
        for key, (x0, y0, ax, ay, bx, by, l1, l2, e) in corridors.rects:
            if key in near and all(
                    -e <= (x - x0) * ax + (y - y0) * ay <= l1 + e
                    and -e <= (x - x0) * bx + (y - y0) * by <= l2 + e for x, y in pts):
                return True
        for key, (cx, cy, r) in corridors.discs:
            if key in near and all((x - cx) ** 2 + (y - cy) ** 2 <= r * r for x, y in pts):
                return True
        return False

    def check_command(self, pose: Pose2D, v_m_s: float, omega_rad_s: float,
                      corridors: PlanCorridors | None = None,
                      motion_index: int | None = None) -> GuardVerdict:
        """May the command be sent? See the module docstring; ``corridors`` (from
        :meth:`prepare`) and the machine's ``motion_index`` make the common case cheaper."""
        if v_m_s == 0.0 and omega_rad_s == 0.0:
            return OK
        pts = self.sweep_points(pose, v_m_s, omega_rad_s)
        if (corridors is not None and motion_index is not None
                and self._in_corridor(pts, corridors, motion_index)):
            return OK
        hull = shapely.convex_hull(shapely.multipoints(np.array(pts)))
        if self._allowed.contains(hull):
            return OK
        here = (pose.x_m, pose.y_m)
        verdict = self._measure(hull, 0.0, "the commanded motion", here)
        if verdict.ok:
            return verdict
        # already too close (the estimate moved, a push): allow only moving away — the sweep
        # no closer than the body is now, and its end farther
        now = self._measure(geofence.body_at(pose, self.body), 0.0, "", here)
        if now.ok or verdict.clearance_m < now.clearance_m - 1e-9:
            return verdict
        end = self.sweep_end(pose, v_m_s, omega_rad_s)
        after = self._measure(geofence.body_at(end, self.body), 0.0, "", here)
        if after.clearance_m > now.clearance_m + 1e-4:
            return GuardVerdict(True, verdict.clearance_m, verdict.hit)
        return verdict

    # ---- before entering a motion -----------------------------------------------------------

    def check_approach(self, pose: Pose2D, plan: Plan, index: int,
                       position_tolerance_m: float = 0.05) -> GuardVerdict:
        """The path the machine's aligning drives from ``pose`` onto motion ``index``."""
        m = plan.motions[index]
        start = m.at_m if isinstance(m, Rotate) else m.from_m
        here = (pose.x_m, pose.y_m)
        turn_r = self.body.turn_radius_m
        items: list[tuple[BaseGeometry, float]] = [(Point(here), turn_r)]
        if math.dist(here, start) > position_tolerance_m:
            items.append((geofence.swept_straight(here, start, self.body), 0.0))
            items.append((Point(start), turn_r))
        worst = OK
        for geom, grow in items:
            v = self._measure(geom, grow, f"the approach to motion {index}", start)
            if not v.ok:
                return v
            if v.clearance_m < worst.clearance_m:
                worst = v
        return worst

    # ---- internals --------------------------------------------------------------------------

    def _measure(self, geom: BaseGeometry, grow_m: float, what: str,
                 at_m: tuple[float, float]) -> GuardVerdict:
        parts = self._parts
        idx = parts.tree.query(geom, predicate="dwithin", distance=self._search_m + grow_m)
        if len(idx) == 0:
            return OK
        d = np.maximum(shapely.distance(geom, parts.geoms[idx]) - grow_m
                       - parts.inflate_m[idx], 0.0)
        k = int(np.argmin(d))
        clearance, hit = float(d[k]), parts.labels[idx[k]]
        if clearance >= self.clearance_m - 1e-9:
            return GuardVerdict(True, clearance, hit)
        return GuardVerdict(False, clearance, hit,
                            f"geofence: {what} at ({at_m[0]:.2f}, {at_m[1]:.2f}) would bring "
                            f"the body {clearance:.3f} m from {self._name(hit)} (needs "
                            f"{self.clearance_m:.3f} m): stopped")

    def _clearance(self, geom: BaseGeometry, grow_m: float) -> float:
        """The exact least distance from ``geom`` grown by ``grow_m`` to any forbidden part."""
        parts = self._parts
        x0, y0, x1, y1 = self.bed.bounds
        reach = 0.25
        while True:
            idx = parts.tree.query(geom, predicate="dwithin", distance=reach + grow_m
                                   + float(parts.inflate_m.max(initial=0.0)))
            if len(idx):
                d = shapely.distance(geom, parts.geoms[idx]) - grow_m - parts.inflate_m[idx]
                return max(float(d.min()), 0.0)
            if reach > (x1 - x0) + (y1 - y0):
                return math.inf
            reach *= 4.0

    def _name(self, label: str) -> str:
        return self._names.get(label, label)
