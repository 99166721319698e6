"""The false ceiling as the simulated body meets it: walls, solid obstacles, openings, shadows.

Built once from a :class:`raptor.bed.Bed` and the body's size, it answers the plant's questions
at its step rate with exact geometry (shapely, prepared):

* :meth:`Ceiling.hit` — does the body rectangle at a pose leave the outline's exterior (a
  *wall*) or overlap an obstacle or a rod (a thin vertical cylinder: its disc)? It names what
  it touches (:class:`Hit`: the bed feature's index and kind; ``None`` and ``"wall"`` for the
  outline), so the plant can refuse or slide the motion, never pass through.
* :meth:`Ceiling.fall` — is a wheel's contact point over an opening (a hatch, a ``void``
  feature, a hole of the outline)? The panels there are missing; a rigid four-wheel chassis
  whose wheel drops off the edge tips into the hole, so one wheel down is a fall
  (:class:`Fall`: which wheel, which feature, where).
* :meth:`Ceiling.in_shadow` — is a point under a feature marked ``beacon_shadow``?

Keep-outs are a planning rule, not a physical thing: the simulated body may cross them.

Cost: a pose well away from every feature (its distance to the nearest one, from an STRtree,
larger than the body's circumradius plus how far it moved since) is answered without touching
the polygons; only near a feature does it build the body polygon and test it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LinearRing, Point, Polygon
from shapely.ops import nearest_points

from raptor.bed import Bed, FeatureKind

WHEELS = ("front-left", "front-right", "back-left", "back-right")
#: how far the body moves near a feature before the nearest-feature distance is asked again, m
RECHECK_M = 0.05


@dataclass(frozen=True)
class Hit:
    """What the body touched: a bed ``feature`` (its index; ``None`` for the outline) of
    ``kind`` (``"wall"``, ``"obstacle"``, ``"rod"``), nearest to ``(x_m, y_m)``."""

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


class Ceiling:
    """The bed for the plant; see the module docstring."""

    def __init__(self, bed: Bed, body: BodyShape) -> None:
        self.bed = bed
        self.body = body
        self._inside = Polygon(bed.outline.exterior)
        self._wall = LinearRing(bed.outline.exterior.coords)
        solids = [f for f in bed.features if f.kind in (FeatureKind.OBSTACLE, FeatureKind.ROD)]
        self._solids = [(f.index, f.kind.value, f.footprint) for f in solids]
        self._openings: list[tuple[int | None, str, Polygon]] = [
            (None, FeatureKind.VOID.value, Polygon(ring)) for ring in bed.outline.interiors]
        self._openings += [(f.index, f.kind.value, f.footprint) for f in bed.features
                           if f.kind in (FeatureKind.VOID, FeatureKind.HATCH)]
        self._solid_tree = shapely.STRtree([g for _, _, g in self._solids])
        near = [self._wall, *(g for _, _, g in self._solids), *(g for _, _, g in self._openings)]
        self._near_tree = shapely.STRtree(near)
        self._floor = bed.floor
        self._shadows = bed.shadows
        for geom in (self._inside, self._floor, self._shadows):
            shapely.prepare(geom)
        for _, _, geom in self._solids + self._openings:
            shapely.prepare(geom)
        self._clear_at: tuple[float, float] | None = None
        self._clear_m = 0.0
        self.polygon_checks = 0

    def _clear(self, x_m: float, y_m: float) -> bool:
        """True when nothing is within the body's reach of ``(x_m, y_m)`` (so neither a hit
        nor a fall is possible there), from a nearest distance cached where it was last asked;
        near a feature it is asked again only after the body moved :data:`RECHECK_M`."""
        r = self.body.radius_m
        if self._clear_at is not None:
            moved = math.hypot(x_m - self._clear_at[0], y_m - self._clear_at[1])
            if self._clear_m - moved > r:
                return True
            if self._clear_m <= r + RECHECK_M and moved < RECHECK_M:
                return False
        _, dist = self._near_tree.query_nearest(Point(x_m, y_m), return_distance=True,
                                                all_matches=False)
        self._clear_at, self._clear_m = (x_m, y_m), float(dist[0])
        return self._clear_m > r

    def hit(self, x_m: float, y_m: float, yaw_rad: float) -> Hit | None:
        """What the body at this pose would overlap, or None (touching is allowed)."""
        if self._clear(x_m, y_m):
            return None
        self.polygon_checks += 1
        body = self.body.polygon(x_m, y_m, yaw_rad)
        if not self._inside.covers(body):
            p = nearest_points(body, self._wall)[1]
            return Hit(None, "wall", p.x, p.y)
        for i in self._solid_tree.query(body, predicate="intersects"):
            index, kind, geom = self._solids[int(i)]
            if not body.touches(geom):
                p = body.intersection(geom).centroid
                return Hit(index, kind, p.x, p.y)
        return None

    def contact_normal(self, x_m: float, y_m: float, yaw_rad: float, hit: Hit) -> np.ndarray:
        """Unit vector from what ``hit`` names towards the body at a pose that does not
        overlap it: the direction the body may not move against."""
        body = self.body.polygon(x_m, y_m, yaw_rad)
        geom = self._wall if hit.feature is None else next(
            g for i, _, g in self._solids if i == hit.feature)
        pb, pg = nearest_points(body, geom)
        n = np.array([pb.x - pg.x, pb.y - pg.y])
        if float(np.hypot(*n)) < 1e-9:
            n = np.array([x_m - pg.x, y_m - pg.y])
        norm = float(np.hypot(*n))
        return n / norm if norm > 0 else np.zeros(2)

    def fall(self, x_m: float, y_m: float, yaw_rad: float) -> Fall | None:
        """The first wheel whose contact point is off the panels, or None."""
        if self._clear(x_m, y_m):
            return None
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

    def in_shadow(self, x_m: float, y_m: float) -> bool:
        """Whether ``(x_m, y_m)`` lies under a ``beacon_shadow`` feature."""
        return not self._shadows.is_empty and bool(
            shapely.intersects_xy(self._shadows, x_m, y_m))
