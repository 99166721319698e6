"""The false ceiling as the simulated body meets it: walls, solid obstacles, openings, shadows.

Built once from a :class:`raptor.bed.Bed` and the body's size, it answers the plant's questions
at its step rate with exact geometry (shapely, prepared):

* :meth:`Ceiling.hit` — does the body rectangle at a pose leave the outline's exterior (a
  *wall*) or overlap an obstacle or a rod (a thin vertical cylinder: its true circle, tested
  analytically against the rectangle)? It names what it touches (:class:`Hit`: the bed
  feature's index and kind; ``None`` and ``"wall"`` for the outline), so the plant can refuse
  or slide the motion, never pass through.
* :meth:`Ceiling.fall` — is a wheel's contact point over an opening (a hatch, a ``void``
  feature, a hole of the outline)? The panels there are missing; a rigid four-wheel chassis
  whose wheel drops off the edge tips into the hole, so one wheel down is a fall
  (:class:`Fall`: which wheel, which feature, where).
* *Steps* (world only, :mod:`raptor.sim.unmapped`): polygons a wheel's contact point cannot
  enter (an edge higher than the wheels climb). :meth:`Ceiling.hit` names one (kind
  ``"step"``, ``feature`` the step's index) when a wheel would enter it; the body itself may
  hang over it.

Keep-outs are a planning rule, not a physical thing: the simulated body may cross them.

Cost: rods (most of a real ceiling's features) are circles tested in the body's frame, only
those within reach (refreshed every :data:`RECHECK_M` of motion); walls, obstacles and
openings are answered without touching the polygons while their nearest distance (an STRtree
query) exceeds the body's reach plus how far it moved since; near a convex outline's wall the
four corners are tested (a rectangle is inside a convex polygon iff its corners are); only near
an obstacle or a non-convex wall is the body polygon built and tested, and only near an
opening are the wheels.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LinearRing, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points

from raptor.bed import Bed, FeatureKind

WHEELS = ("front-left", "front-right", "back-left", "back-right")
#: how far the body moves near a feature before the nearest-feature distance is asked again, m
RECHECK_M = 0.05


@dataclass(frozen=True)
class Hit:
    """What the body touched: a bed ``feature`` (its index; ``None`` for the outline; a step's
    index among the steps) of ``kind`` (``"wall"``, ``"obstacle"``, ``"rod"``, ``"step"``),
    nearest to ``(x_m, y_m)``."""

    feature: int | None
    kind: str
    x_m: float
    y_m: float


@dataclass(frozen=True)
class Fall:
    """A wheel's contact point at ``(x_m, y_m)`` went over an opening: bed ``feature`` (its
    index; ``None`` for a hole of the outline) of ``kind`` (``"hatch"``, ``"void"``)."""

    wheel: str
    feature: int | None
    kind: str
    x_m: float
    y_m: float


@dataclass(frozen=True)
class BodyShape:
    """The body rectangle about its rotation centre and the wheels' contact points
    (``(±wheel_offset_m, ±track_m/2)``), forward = +x."""

    length_m: float
    width_m: float
    track_m: float
    wheel_offset_m: float

    @property
    def radius_m(self) -> float:
        return math.hypot(self.length_m / 2, self.width_m / 2)

    @property
    def wheel_radius_m(self) -> float:
        """How far the wheels' contact points are from the rotation centre."""
        return math.hypot(self.wheel_offset_m, self.track_m / 2)

    def corners(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """The body's corners in the bed frame (front-left, front-right, back-right,
        back-left), shape (4, 2)."""
        hl, hw = self.length_m / 2, self.width_m / 2
        return np.array(_place(((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)), x_m, y_m, yaw_rad))

    def wheels(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """Contact points in :data:`WHEELS` order, shape (4, 2)."""
        a, c = self.wheel_offset_m, self.track_m / 2
        return np.array(_place(((a, c), (a, -c), (-a, c), (-a, -c)), x_m, y_m, yaw_rad))

    def polygon(self, x_m: float, y_m: float, yaw_rad: float) -> Polygon:
        hl, hw = self.length_m / 2, self.width_m / 2
        ring = _place(((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw), (hl, hw)), x_m, y_m, yaw_rad)
        return shapely.polygons(shapely.linearrings(ring))


def _place(local: tuple[tuple[float, float], ...], x_m: float, y_m: float,
           yaw_rad: float) -> list[tuple[float, float]]:
    """Body-frame points in the bed frame (plain floats: four points cost less than numpy's
    call overhead)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return [(x_m + c * u - s * v, y_m + s * u + c * v) for u, v in local]


class _NearCache:
    """The distance from a point to the nearest of some geometries (an STRtree query), reused
    while the body cannot have come within reach of them since."""

    def __init__(self, geoms: list[BaseGeometry]) -> None:
        self.tree = shapely.STRtree(geoms) if geoms else None
        self.at: tuple[float, float] | None = None
        self.dist_m = math.inf

    def clear(self, x_m: float, y_m: float, reach_m: float) -> bool:
        """True when nothing is within ``reach_m`` of ``(x_m, y_m)``; asked again only after
        the body moved :data:`RECHECK_M` while near something."""
        if self.tree is None:
            return True
        if self.at is not None:
            moved = math.hypot(x_m - self.at[0], y_m - self.at[1])
            if self.dist_m - moved > reach_m:
                return True
            if self.dist_m <= reach_m + RECHECK_M and moved < RECHECK_M:
                return False
        _, dist = self.tree.query_nearest(Point(x_m, y_m), return_distance=True,
                                          all_matches=False)
        self.at, self.dist_m = (x_m, y_m), float(dist[0])
        return self.dist_m > reach_m


class Ceiling:
    """The bed for the plant; see the module docstring."""

    def __init__(self, bed: Bed, body: BodyShape, steps: tuple[Polygon, ...] = ()) -> None:
        self.bed = bed
        self._steps = steps
        self._near_steps = _NearCache(list(steps))
        for step in steps:
            shapely.prepare(step)
        self.body = body
        self._inside = Polygon(bed.outline.exterior)
        self._wall = LinearRing(bed.outline.exterior.coords)
        self._convex = self._inside.convex_hull.area - self._inside.area < 1e-9
        exterior = orient(self._inside).exterior.coords
        self._halfplanes = [(py - qy, qx - px, (py - qy) * px + (qx - px) * py)
                            for (px, py), (qx, qy) in itertools.pairwise(exterior)]
        self._obstacles = [(f.index, f.footprint) for f in bed.of_kind(FeatureKind.OBSTACLE)]
        rods = bed.of_kind(FeatureKind.ROD)
        self._rod_index = [f.index for f in rods]
        self._rod_xy = np.array([(f.geometry.x, f.geometry.y) for f in rods]).reshape(-1, 2)
        self._rod_r = np.array([f.radius_m for f in rods])
        self._openings: list[tuple[int | None, str, Polygon]] = [
            (None, FeatureKind.VOID.value, Polygon(ring)) for ring in bed.outline.interiors]
        self._openings += [(f.index, f.kind.value, f.footprint)
                           for f in bed.of_kind(FeatureKind.VOID, FeatureKind.HATCH)]
        self._obstacle_tree = shapely.STRtree([g for _, g in self._obstacles])
        self._near_wall = _NearCache([self._wall])
        self._near_obstacles = _NearCache([g for _, g in self._obstacles])
        self._near_openings = _NearCache([g for _, _, g in self._openings])
        self._floor = bed.floor
        for geom in (self._inside, self._floor):
            shapely.prepare(geom)
        for geom in [g for _, g in self._obstacles] + [g for _, _, g in self._openings]:
            shapely.prepare(geom)
        self._rods_at: tuple[float, float] | None = None
        self._rods_near: list[int] = []
        self.polygon_checks = 0

    def _near_rods(self, x_m: float, y_m: float) -> list[int]:
        """Rods (positions in the rod arrays) that the body could reach from near
        ``(x_m, y_m)``, refreshed after the body moved :data:`RECHECK_M`."""
        if self._rods_at is None or math.hypot(x_m - self._rods_at[0],
                                               y_m - self._rods_at[1]) >= RECHECK_M:
            reach = self.body.radius_m + RECHECK_M
            d = np.hypot(self._rod_xy[:, 0] - x_m, self._rod_xy[:, 1] - y_m) - self._rod_r
            self._rods_near = [int(k) for k in np.flatnonzero(d < reach)]
            self._rods_at = (x_m, y_m)
        return self._rods_near

    def _rod_gap(self, k: int, x_m: float, y_m: float, yaw_rad: float) -> tuple[float, float,
                                                                                float]:
        """Distance from rod ``k``'s circle to the body rectangle (negative inside it) and
        the body point nearest the rod's centre (bed frame)."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        dx, dy = float(self._rod_xy[k, 0]) - x_m, float(self._rod_xy[k, 1]) - y_m
        u, v = c * dx + s * dy, -s * dx + c * dy
        hl, hw = self.body.length_m / 2, self.body.width_m / 2
        cu, cv = min(hl, max(-hl, u)), min(hw, max(-hw, v))
        gap = math.hypot(u - cu, v - cv) - float(self._rod_r[k])
        if cu == u and cv == v:
            gap = -float(self._rod_r[k])
        return gap, x_m + c * cu - s * cv, y_m + s * cu + c * cv

    def hit(self, x_m: float, y_m: float, yaw_rad: float) -> Hit | None:
        """What the body at this pose would overlap, or None (touching is allowed)."""
        if self._steps and not self._near_steps.clear(x_m, y_m, self.body.wheel_radius_m):
            pts = self.body.wheels(x_m, y_m, yaw_rad)
            for k, step in enumerate(self._steps):
                inside = shapely.intersects_xy(step, pts[:, 0], pts[:, 1])
                if bool(np.any(inside)):
                    w = int(np.argmax(inside))
                    return Hit(k, "step", float(pts[w, 0]), float(pts[w, 1]))
        for k in self._near_rods(x_m, y_m):
            if self._rod_gap(k, x_m, y_m, yaw_rad)[0] < 0:
                return Hit(self._rod_index[k], FeatureKind.ROD.value,
                           float(self._rod_xy[k, 0]), float(self._rod_xy[k, 1]))
        r = self.body.radius_m
        body: Polygon | None = None
        if not self._near_wall.clear(x_m, y_m, r):
            if self._convex:
                hl, hw = self.body.length_m / 2, self.body.width_m / 2
                for cx, cy in _place(((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)),
                                     x_m, y_m, yaw_rad):
                    if any(a * cx + b * cy < c - 1e-12 for a, b, c in self._halfplanes):
                        p = nearest_points(Point(cx, cy), self._wall)[1]
                        return Hit(None, "wall", p.x, p.y)
            else:
                self.polygon_checks += 1
                body = self.body.polygon(x_m, y_m, yaw_rad)
                if not self._inside.covers(body):
                    p = nearest_points(body, self._wall)[1]
                    return Hit(None, "wall", p.x, p.y)
        if self._near_obstacles.clear(x_m, y_m, r):
            return None
        if body is None:
            self.polygon_checks += 1
            body = self.body.polygon(x_m, y_m, yaw_rad)
        for i in self._obstacle_tree.query(body, predicate="intersects"):
            index, geom = self._obstacles[int(i)]
            if not body.touches(geom):
                p = body.intersection(geom).centroid
                return Hit(index, FeatureKind.OBSTACLE.value, p.x, p.y)
        return None

    def contact_normal(self, x_m: float, y_m: float, yaw_rad: float, hit: Hit) -> np.ndarray:
        """Unit vector from what ``hit`` names towards the body at a pose that does not
        overlap it: the direction the body may not move against."""
        if hit.kind == FeatureKind.ROD.value:
            k = self._rod_index.index(hit.feature)
            _, bx, by = self._rod_gap(k, x_m, y_m, yaw_rad)
            gx, gy = float(self._rod_xy[k, 0]), float(self._rod_xy[k, 1])
        else:
            body = self.body.polygon(x_m, y_m, yaw_rad)
            geom = self._wall if hit.feature is None else next(
                g for i, g in self._obstacles if i == hit.feature)
            pb, pg = nearest_points(body, geom)
            bx, by, gx, gy = pb.x, pb.y, pg.x, pg.y
        n = np.array([bx - gx, by - gy])
        if float(np.hypot(*n)) < 1e-9:
            n = np.array([x_m - gx, y_m - gy])
        norm = float(np.hypot(*n))
        return n / norm if norm > 0 else np.zeros(2)

    def fall(self, x_m: float, y_m: float, yaw_rad: float) -> Fall | None:
        """The first wheel whose contact point is off the panels, or None."""
        if self._near_openings.clear(x_m, y_m, self.body.wheel_radius_m):
            return None
        self.polygon_checks += 1
        pts = self.body.wheels(x_m, y_m, yaw_rad)
        on = shapely.intersects_xy(self._floor, pts[:, 0], pts[:, 1])
        if bool(np.all(on)):
            return None
        k = int(np.argmin(on))
        px, py = float(pts[k, 0]), float(pts[k, 1])
        for index, kind, geom in self._openings:
            if shapely.intersects_xy(geom, px, py):
                return Fall(WHEELS[k], index, kind, px, py)
        return Fall(WHEELS[k], None, "outside", px, py)
