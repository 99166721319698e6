"""Where a local replan may drive: the row pieces clear of the keep-outs, and connectors.

Why: :mod:`raptor.mission.replan_local` keeps the rows a new keep-out cuts, so it needs, for
each straight of the old plan, the parts of it the body can still drive along, and shortest
paths between those parts around the keep-out — both cheap enough for the robot's CPU.

Contract (pure; ``bed`` is the working bed with the keep-outs):

* :func:`clear_intervals` — for a straight ``a → b`` (the body facing ``b``), the sub-intervals
  ``[t0, t1]`` of its length where the body rectangle grown by ``clearance + tracking`` meets
  no keep-out. Exact for polygons (the cspace's strip argument: in the straight's own frame the
  grown rectangle at ``t`` meets a connected piece of ``keep-outs ∩ strip(±half_width)`` exactly
  when ``[t − half_length, t + half_length]`` meets that piece's extent along the line), and
  conservative for the rounded corners of the grown body.
* :class:`ReplanSpace` — the planner's turning C-space of the working bed (as
  :class:`raptor.footprint.cspace.CSpace` builds it, with the tracking margin, all its
  pieces), and :meth:`path`: the shortest connector between two of its points, from the
  planner's visibility roadmap
  (:class:`raptor.footprint.order.Roadmap`) built only on the C-space near the two points (a
  box 1 m, then 3 m beyond them, then the whole bed): a detour round a 0.3 m keep-out has a
  handful of reflex vertices near it, not the few hundred of a whole ceiling.
  :meth:`connector_lengths` — the length of the way the local replan drives between each two
  of a few points (straight when the body along it meets no keep-out, else the C-space's
  shortest path on one roadmap over the box 1 m beyond them all): the reordering's costs
  (:mod:`raptor.footprint.replan_order`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
import shapely.ops
from shapely import affinity
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box
from shapely.geometry.base import BaseGeometry

from raptor.bed import Bed, FeatureKind
from raptor.body import DEFAULT_TRACKING_M, BodyGeometry
from raptor.footprint.cspace import ARC_MARGIN_M, complement, octagon
from raptor.footprint.order import Roadmap
from raptor.geofence import straights_clear

#: how far beyond the two end points the roadmap's box reaches, tried in turn (m)
CROP_STEPS_M = (1.0, 3.0)
#: a rod's radius as the planner's C-space takes it (1 % larger than surveyed: it then holds
#: the polygon the exact checks measure against)
ROD_SCALE = 1.01
#: how far an end point outside the C-space may be moved into it (the tracking margin's worth
#: and a little: the robot's pose after a back-off, a row end the planner put at its edge)
ESCAPE_M = 0.05


def keepouts(bed: Bed) -> list[Polygon]:
    """The bed's keep-out polygons (what a robot marked; the plan was made without them)."""
    return [f.footprint for f in bed.features
            if f.kind is FeatureKind.KEEPOUT and isinstance(f.footprint, Polygon)]


def straight_clear(p: tuple[float, float], q: tuple[float, float], bed: Bed,
                   keep: list[Polygon], body: BodyGeometry, clearance_m: float,
                   tracking_m: float = DEFAULT_TRACKING_M) -> bool:
    """Whether the body may drive straight ``p → q``: the keep-outs' margin (clearance plus
    tracking, :func:`clear_intervals`) and the bed's clearance from everything else
    (:func:`raptor.geofence.straights_clear`, as the plan check measures it)."""
    length = math.dist(p, q)
    return (clear_intervals(p, q, keep, body, clearance_m + tracking_m) == [(0.0, length)]
            and bool(straights_clear(np.array([p]), np.array([q]), bed, body,
                                     clearance_m)[0]))


def clear_intervals(a_m: tuple[float, float], b_m: tuple[float, float],
                    keep: list[Polygon], body: BodyGeometry, grow_m: float
                    ) -> list[tuple[float, float]]:
    """See the module docstring; ``grow_m`` is clearance + tracking margin. The whole
    ``[(0, length)]`` when nothing is near; ``[]`` when nothing of it is clear."""
    length = math.dist(a_m, b_m)
    if length < 1e-9:
        return [(0.0, 0.0)]
    heading = math.atan2(b_m[1] - a_m[1], b_m[0] - a_m[0])
    hw = body.half_width_m + grow_m
    front, back = body.front_m + grow_m, body.back_m + grow_m
    reach = math.hypot(max(front, back), hw)
    seg = LineString([a_m, b_m])
    near = [k for k in keep if seg.distance(k) < reach]
    if not near:
        return [(0.0, length)]
    strip = box(-front - 1.0, -hw, length + back + 1.0, hw)
    blocked: list[tuple[float, float]] = []
    for k in near:
        local = affinity.rotate(affinity.translate(k, -a_m[0], -a_m[1]), -heading,
                                origin=(0, 0), use_radians=True)
        for part in shapely.get_parts(local.intersection(strip)):
            if part.is_empty:
                continue
            x0, _, x1, _ = part.bounds
            blocked.append((x0 - front, x1 + back))
    free = complement(np.array(sorted(blocked), dtype=float).reshape(-1, 2), 0.0, length)
    return [(float(lo), float(hi)) for lo, hi in free]


@dataclass
class ReplanSpace:
    """The working bed's turning C-space and connectors in it; see the module docstring."""

    turn: BaseGeometry
    _inner: BaseGeometry = field(repr=False)

    @classmethod
    def of(cls, bed: Bed, body: BodyGeometry, clearance_m: float,
           tracking_m: float = DEFAULT_TRACKING_M) -> ReplanSpace:
        """The turning C-space as the planner builds it (:meth:`CSpace.of`: the free area
        eroded by the turning radius, the rods' circumscribed octagons cut out), but every
        piece of it kept: a keep-out may cut the robot off from the planner's main piece,
        and what the robot can still reach from where it stands is what counts."""
        r_turn = body.turn_radius_m + clearance_m + tracking_m
        area = bed.outline.difference(bed.openings)
        others = [f.footprint for f in bed.features
                  if f.kind in (FeatureKind.OBSTACLE, FeatureKind.KEEPOUT)]
        if others:
            area = area.difference(shapely.unary_union(others))
        turn = area.buffer(-(r_turn + ARC_MARGIN_M), join_style="mitre", mitre_limit=2.0)
        rods = [octagon(f.geometry.x, f.geometry.y, f.radius_m * ROD_SCALE + 1e-6 + r_turn)
                for f in bed.features if f.kind is FeatureKind.ROD]
        if rods:
            turn = turn.difference(shapely.unary_union(rods))
        shapely.prepare(turn)
        inner = turn.buffer(-1e-4)
        return cls(turn, inner if not inner.is_empty else turn)

    def covers(self, p: tuple[float, float]) -> bool:
        return bool(self.turn.covers(Point(p)))

    def nearest(self, p: tuple[float, float]) -> tuple[float, float] | None:
        """The turning pose nearest ``p`` (just inside the C-space), if within
        :data:`ESCAPE_M`."""
        q = shapely.ops.nearest_points(self._inner, Point(p))[0]
        if math.dist(p, (q.x, q.y)) > ESCAPE_M:
            return None
        return float(q.x), float(q.y)

    def turnable(self, a_m: tuple[float, float], b_m: tuple[float, float]
                 ) -> list[tuple[float, float]]:
        """The sub-intervals (along ``a → b``, m) of the segment inside the C-space."""
        length = math.dist(a_m, b_m)
        if length < 1e-9:
            return [(0.0, 0.0)] if self.covers(a_m) else []
        ux, uy = (b_m[0] - a_m[0]) / length, (b_m[1] - a_m[1]) / length
        out = []
        for part in shapely.get_parts(self.turn.intersection(LineString([a_m, b_m]))):
            if part.is_empty:
                continue
            ts = [(x - a_m[0]) * ux + (y - a_m[1]) * uy for x, y in np.asarray(part.coords)]
            lo, hi = max(min(ts), 0.0) + 1e-6, min(max(ts), length) - 1e-6
            if hi >= lo:
                out.append((float(lo), float(hi)))
        return sorted(out)

    def connector_lengths(self, pts: np.ndarray, bed: Bed, keep: list[Polygon],
                          body: BodyGeometry, clearance_m: float,
                          tracking_m: float = DEFAULT_TRACKING_M) -> np.ndarray:
        """(m, m): from ``pts[i]`` to ``pts[j]``, see the module docstring (straight: as
        :func:`straight_clear`; an end outside the C-space is moved in as :meth:`nearest`
        does; inf: no way)."""
        pts = np.asarray(pts, float).reshape(-1, 2)
        m = len(pts)
        out = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
        if m < 2:
            return out
        i, j = np.nonzero(~np.eye(m, dtype=bool))
        routed = np.zeros((m, m), bool)
        routed[i, j] = ~straights_clear(pts[i], pts[j], bed, body, clearance_m)
        grow_m = clearance_m + tracking_m
        if keep:
            reach = math.hypot(max(body.front_m, body.back_m) + grow_m,
                               body.half_width_m + grow_m)
            segs = shapely.linestrings(np.stack([pts[i], pts[j]], axis=1))
            near = (shapely.distance(segs, MultiPolygon(keep)) < reach) & ~routed[i, j]
            for a, b in zip(i[near], j[near], strict=True):
                p, q = (float(pts[a, 0]), float(pts[a, 1])), (float(pts[b, 0]),
                                                              float(pts[b, 1]))
                if clear_intervals(p, q, keep, body, grow_m) != [(0.0, math.dist(p, q))]:
                    routed[a, b] = True
        if not routed.any():
            return out
        inside = [p if self.covers(p) else self.nearest(p)
                  for p in ((float(x), float(y)) for x, y in pts)]
        ok = np.array([q is not None for q in inside])
        snapped = np.array([q if q is not None else (0.0, 0.0) for q in inside], float)
        x0, y0 = pts.min(axis=0) - CROP_STEPS_M[0]
        x1, y1 = pts.max(axis=0) + CROP_STEPS_M[0]
        via = Roadmap(self.turn.intersection(box(x0, y0, x1, y1))).distances(snapped, snapped)
        via += np.hypot(*(pts - snapped).T)[:, None] + np.hypot(*(pts - snapped).T)[None, :]
        via[~ok, :] = np.inf
        via[:, ~ok] = np.inf
        out[routed] = via[routed]
        return out

    def path(self, p: tuple[float, float], q: tuple[float, float]
             ) -> list[tuple[float, float]] | None:
        """The shortest polyline p → q in the C-space (ends included), None if none."""
        x0, y0 = min(p[0], q[0]), min(p[1], q[1])
        x1, y1 = max(p[0], q[0]), max(p[1], q[1])
        for grow in (*CROP_STEPS_M, None):
            space = self.turn if grow is None else self.turn.intersection(
                box(x0 - grow, y0 - grow, x1 + grow, y1 + grow))
            piece = _piece_with(space, p, q)
            if piece is None:
                continue
            try:
                pts = Roadmap(piece).path(p, q)
            except ValueError:
                continue
            return [(float(x), float(y)) for x, y in pts]
        return None


def _piece_with(space: BaseGeometry, p: tuple[float, float],
                q: tuple[float, float]) -> Polygon | None:
    """The polygon of ``space`` holding both points (within 1 µm), or None."""
    pp, qq = Point(p), Point(q)
    for part in shapely.get_parts(space):
        if isinstance(part, Polygon) and part.distance(pp) < 1e-6 and part.distance(qq) < 1e-6:
            return part
    return None

