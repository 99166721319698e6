"""The configuration space of a real ceiling: where the robot's rotation centre may be.

Two admissible sets, both computed from the bed's ``forbidden`` geometry (outside the outline,
voids, hatches, obstacles, rods, keep-outs):

* **turning** (:attr:`CSpace.turn`): the body's circle (half-diagonal + clearance + the
  tracking margin, so a turn or a connector driven 2 cm off still keeps the clearance) fits.
  It is rotation-invariant, so one polygon serves every sweep direction. Every point where the robot
  turns in place, and every connector (a straight between such points at any heading), lies in
  it. Rods are discs, so their holes in it are discs of radius ``r_rod + r_turn``; they are
  stored as the circumscribed regular octagon (conservative, and a path around a rod turns at
  most four times instead of once per segment of a fine polygon). The rest is the exact
  erosion (shapely's negative buffer) by ``r_turn + arc_margin``, the margin covering the
  buffer's chord error.
* **straight** along a row (:meth:`CSpace.row_blocked`): the body rectangle, widened by the
  clearance and the tracking margin, fits at heading ±φ. For a row line at ``y`` in the sweep
  frame (the bed rotated by −φ, rows along +x) the rectangle at ``x`` meets a component of
  ``forbidden ∩ strip(y ± half_width)`` exactly when ``[x − half_length, x + half_length]``
  meets that component's x-range, so the blocked set of a line is a union of intervals — exact,
  batched over many lines in one shapely call. Rods are handled analytically (the box test of
  their disc, conservative).

Public API: :class:`CSpace` (``CSpace.of(bed, body, clearance_m, tracking_m)``), its
:meth:`frame` (the geometry rotated into a sweep frame, cached per angle) and
:func:`to_sweep` / :func:`to_bed` (point rotation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
import shapely.ops
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.geometry.base import BaseGeometry

from raptor.bed import HATCH_REACH_M, Bed, FeatureKind
from raptor.errors import PlanError
from raptor.footprint.sweep import RobotBody

ARC_MARGIN_M = 0.001      # floating-point slack on top of the conservative mitred erosion
_INSET_M = 1e-6           # turning intervals end this far inside the C-space, not on its edge
_OCTAGON = np.array([(math.cos(k * math.pi / 4 + math.pi / 8),
                      math.sin(k * math.pi / 4 + math.pi / 8)) for k in range(8)])


def octagon(cx: float, cy: float, inner_radius_m: float) -> Polygon:
    """The regular octagon circumscribed about the circle of ``inner_radius_m``."""
    r = inner_radius_m / math.cos(math.pi / 8)
    return Polygon(np.array([cx, cy]) + r * _OCTAGON)


def to_sweep(xy: np.ndarray, phi_rad: float) -> np.ndarray:
    """Bed-frame points (N, 2) in the sweep frame (rotated by −φ about the origin)."""
    c, s = math.cos(phi_rad), math.sin(phi_rad)
    return np.column_stack([c * xy[:, 0] + s * xy[:, 1], -s * xy[:, 0] + c * xy[:, 1]])


def to_bed(xy: np.ndarray, phi_rad: float) -> np.ndarray:
    """Sweep-frame points (N, 2) back in the bed frame."""
    return to_sweep(xy, -phi_rad)


@dataclass(frozen=True)
class SweepFrame:
    """The bed's geometry rotated by −φ: rows run along +x, at constant y."""

    phi_rad: float
    blocked: BaseGeometry          # forbidden minus the rods, within a margin of the outline
    rods_xy: np.ndarray            # (R, 2) rod centres
    rods_r: np.ndarray             # (R,) rod radii
    turn: BaseGeometry             # the turning C-space
    x_range: tuple[float, float]
    turn_edges: np.ndarray         # (E, 4) x0, y0, x1, y1 of every edge of ``turn``'s rings


@dataclass
class CSpace:
    bed: Bed
    body: RobotBody
    clearance_m: float
    tracking_m: float
    turn: BaseGeometry                     # bed frame
    blocked: BaseGeometry                  # forbidden without rods, clipped near the outline
    rods_xy: np.ndarray
    rods_r: np.ndarray
    #: ``turn`` before the rods' octagons were cut from it (the piece containing ``turn``),
    #: and those octagons (K, 8, 2): a segment lies in ``turn`` exactly when it lies in
    #: ``turn_base`` and enters no octagon — the cheap test :class:`~order.Roadmap` uses
    turn_base: BaseGeometry = field(default_factory=Polygon)
    rod_octagons: np.ndarray = field(default_factory=lambda: np.zeros((0, 8, 2)))
    #: every piece of the turning space, also those the mission piece ``turn`` cannot reach by
    #: turning (a corner behind rods that a straight can still enter: pocket-scan poses)
    turn_all: BaseGeometry = field(default_factory=Polygon)
    _forbidden: list[BaseGeometry] = field(default_factory=list, repr=False)
    _frames: dict[float, SweepFrame] = field(default_factory=dict, repr=False)

    @property
    def turn_radius_m(self) -> float:
        return self.body.half_diagonal_m + self.clearance_m + self.tracking_m

    @property
    def row_half_length_m(self) -> float:
        return self.body.length_m / 2 + self.clearance_m + self.tracking_m

    @property
    def row_half_width_m(self) -> float:
        return self.body.width_m / 2 + self.clearance_m + self.tracking_m

    @classmethod
    def of(cls, bed: Bed, body: RobotBody, clearance_m: float, tracking_m: float) -> CSpace:
        """Build the C-space; :class:`PlanError` if no turning pose exists at all."""
        r_turn = body.half_diagonal_m + clearance_m + tracking_m
        rods = [f for f in bed.features if f.kind is FeatureKind.ROD]
        others = [f.footprint for f in bed.features
                  if f.kind in (FeatureKind.OBSTACLE, FeatureKind.KEEPOUT)]
        area = bed.outline.difference(bed.openings)
        if others:
            area = area.difference(shapely.unary_union(others))
        base = area.buffer(-(r_turn + ARC_MARGIN_M), join_style="mitre", mitre_limit=2.0)
        turn = base
        holes: list[Polygon] = []
        if rods:
            holes = [octagon(f.geometry.x, f.geometry.y, _rod_r(f.radius_m) + r_turn)
                     for f in rods]
            turn = turn.difference(shapely.unary_union(holes))
        turn_all = _polygons(turn)
        turn = _mission_piece(turn_all, bed)
        if not turn.is_empty:
            probe = turn.representative_point()
            base = next((p for p in shapely.get_parts(_polygons(base)) if p.covers(probe)),
                        base)
        octs = np.array([np.asarray(h.exterior.coords)[:-1] for h in holes]).reshape(-1, 8, 2)
        if turn.is_empty:
            raise PlanError(f"bed {bed.name}: no pose where the robot can turn in place "
                            f"(needs a {2 * r_turn:.3f} m circle clear of every feature)")
        outer = box(*bed.outline.buffer(1.0).bounds)
        blocked = outer.difference(area)
        rods_xy = np.array([(f.geometry.x, f.geometry.y) for f in rods]).reshape(-1, 2)
        rods_r = np.array([_rod_r(f.radius_m) for f in rods], dtype=float)
        return cls(bed, body, clearance_m, tracking_m, turn, blocked, rods_xy, rods_r, base,
                   octs, turn_all)

    def straight_ok(self, p: tuple[float, float], q: tuple[float, float]) -> bool:
        """Whether driving straight from ``p`` to ``q`` keeps the body (with its clearance and
        tracking margin, the row rectangle's half-length beyond both ends) clear of everything
        forbidden, rods included."""
        if not self._forbidden:
            rods = [octagon(float(x), float(y), float(r))
                    for (x, y), r in zip(self.rods_xy, self.rods_r, strict=True)]
            forbidden = shapely.unary_union([self.blocked, *rods])
            shapely.prepare(forbidden)
            self._forbidden.append(forbidden)
        d = np.subtract(q, p)
        n = float(np.hypot(*d))
        u = d / n if n > 1e-12 else np.array([1.0, 0.0])
        v = np.array([-u[1], u[0]])
        hl, hw = self.row_half_length_m, self.row_half_width_m
        a, b = np.asarray(p) - hl * u, np.asarray(q) + hl * u
        rect = Polygon([a - hw * v, b - hw * v, b + hw * v, a + hw * v])
        return not self._forbidden[0].intersects(rect)

    def frame(self, phi_rad: float) -> SweepFrame:
        """The geometry in the sweep frame of ``phi_rad`` (cached)."""
        hit = self._frames.get(phi_rad)
        if hit is not None:
            return hit
        rot = -math.degrees(phi_rad)
        blocked = affinity.rotate(self.blocked, rot, origin=(0, 0))
        turn = affinity.rotate(self.turn, rot, origin=(0, 0))
        shapely.prepare(blocked)
        shapely.prepare(turn)
        outline = affinity.rotate(self.bed.outline, rot, origin=(0, 0))
        x0, _, x1, _ = outline.bounds
        fr = SweepFrame(phi_rad, blocked, to_sweep(self.rods_xy, phi_rad), self.rods_r,
                        turn, (x0 - 0.5, x1 + 0.5), _ring_edges(turn))
        if len(self._frames) > 64:
            self._frames.clear()
        self._frames[phi_rad] = fr
        return fr

    def row_blocked(self, fr: SweepFrame, ys: Sequence[float]) -> list[np.ndarray]:
        """Per row line ``y`` (sweep frame): the (K, 2) x-intervals where the row rectangle at
        heading ±φ would meet something forbidden, sorted and merged."""
        hl, hw = self.row_half_length_m, self.row_half_width_m
        x0, x1 = fr.x_range
        y = np.asarray(ys, dtype=float)
        strips = shapely.box(x0, y - hw, x1, y + hw)
        hits = shapely.intersection(strips, fr.blocked)
        out = []
        for i, g in enumerate(hits):
            iv: list[tuple[float, float]] = []
            for part in shapely.get_parts(g):
                if part.is_empty or part.area <= 0:
                    continue
                bx0, _, bx1, _ = part.bounds
                iv.append((bx0 - hl, bx1 + hl))
            if len(fr.rods_r):
                near = np.abs(fr.rods_xy[:, 1] - y[i]) < hw + fr.rods_r
                for (cx, _), rr in zip(fr.rods_xy[near], fr.rods_r[near], strict=True):
                    iv.append((cx - hl - rr, cx + hl + rr))
            out.append(_merge(iv))
        return out

    def turn_intervals(self, fr: SweepFrame, ys: Sequence[float]) -> list[np.ndarray]:
        """Per row line ``y``: the x-intervals of the line inside the turning C-space.

        A sweep over the polygon's edges, vectorised: each edge crosses the lines with
        ``min(y0, y1) <= y < max(y0, y1)`` (half-open, so a vertex on a line counts once),
        and the sorted crossings of a line pair up into its inside intervals (even–odd, the
        rings of a valid polygon never cross). A line with an odd count (a degenerate
        touch) falls back to shapely's intersection."""
        y = np.asarray(ys, dtype=float)
        out: list[np.ndarray] = [np.zeros((0, 2))] * len(y)
        if not len(y):
            return out
        e = fr.turn_edges
        perm = np.argsort(y, kind="stable")
        ysort = y[perm]
        ylo = np.minimum(e[:, 1], e[:, 3])
        yhi = np.maximum(e[:, 1], e[:, 3])
        i0 = np.searchsorted(ysort, ylo, side="left")
        i1 = np.searchsorted(ysort, yhi, side="left")
        counts = np.maximum(i1 - i0, 0)
        edge = np.repeat(np.arange(len(e)), counts)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        line = i0[edge] + (np.arange(len(edge)) - first)
        yl = ysort[line]
        x0, y0, x1, y1 = e[edge].T
        xs = x0 + (yl - y0) * (x1 - x0) / (y1 - y0)
        order = np.lexsort((xs, line))
        line, xs = line[order], xs[order]
        cuts = np.searchsorted(line, np.arange(len(y) + 1))
        lo_x, hi_x = fr.x_range
        bad = []
        for k in range(len(y)):
            c = np.clip(xs[cuts[k]:cuts[k + 1]], lo_x, hi_x)
            if len(c) % 2:
                bad.append(int(perm[k]))
                continue
            iv = c.reshape(-1, 2)
            iv = iv[iv[:, 1] - iv[:, 0] > 2 * _INSET_M]
            out[int(perm[k])] = np.column_stack([iv[:, 0] + _INSET_M, iv[:, 1] - _INSET_M])
        if bad:
            for k, iv2 in zip(bad, self._turn_intervals_shapely(fr, y[bad]), strict=True):
                out[k] = iv2
        return out

    def _turn_intervals_shapely(self, fr: SweepFrame,
                                ys: Sequence[float] | np.ndarray) -> list[np.ndarray]:
        x0, x1 = fr.x_range
        y = np.asarray(ys, dtype=float)
        lines = shapely.linestrings(np.stack([np.column_stack([np.full_like(y, x0), y]),
                                              np.column_stack([np.full_like(y, x1), y])],
                                             axis=1))
        hits = shapely.intersection(lines, fr.turn)
        out = []
        for g in hits:
            iv = []
            for part in shapely.get_parts(g):
                if part.is_empty:
                    continue
                bx0, _, bx1, _ = part.bounds
                if bx1 - bx0 > 2 * _INSET_M:       # inset: the ends are strictly inside
                    iv.append((bx0 + _INSET_M, bx1 - _INSET_M))
            out.append(_merge(iv))
        return out

    def contains_turn(self, xy: np.ndarray) -> np.ndarray:
        """Which bed-frame points lie in the turning C-space."""
        return shapely.covers(self.turn, shapely.points(xy))

    def pocket_poses(self, inset_m: float = 0.003, spacing_m: float = 0.1) -> np.ndarray:
        """(K, 2) the boundary of every piece of the turning space moved ``inset_m`` inside
        it (mitred, so a corner stays a corner): its vertices and points at most
        ``spacing_m`` apart along its edges (0: vertices only) — the candidate poses of
        pocket scans. The corners next to hatches and walls, and the sides of keep-outs and
        ducts, are where the view reaches deepest into what the rows leave: a pose on the
        boundary is as close to the feature as a turn may come."""
        inner = self.turn_all.buffer(-inset_m, join_style="mitre", mitre_limit=2.0)
        if spacing_m > 0:
            inner = shapely.segmentize(inner, spacing_m)
        rings = [r for poly in shapely.get_parts(_polygons(inner)) if isinstance(poly, Polygon)
                 for r in (poly.exterior, *poly.interiors)]
        pts = [np.asarray(r.coords)[:-1] for r in rings]
        if not pts:
            return np.zeros((0, 2))
        return np.unique(np.round(np.vstack(pts), 6), axis=0)

    def nearest_turn_point(self, geom: BaseGeometry) -> tuple[float, float]:
        """The turning pose nearest to ``geom`` (a hatch): where a mission starts or ends."""
        inner = self.turn.buffer(-1e-4)
        target = inner if not inner.is_empty else self.turn
        p = shapely.ops.nearest_points(target, geom)[0]
        return float(p.x), float(p.y)


def _mission_piece(turn: BaseGeometry, bed: Bed) -> BaseGeometry:
    """The connected piece of the turning space a mission can use: the largest one within
    reach of a hatch (where the robot is put in), or the largest one when the bed has no
    hatch. Pockets cut off by rods (a corner behind a hanger wire) cannot be driven to."""
    parts = [p for p in shapely.get_parts(turn) if isinstance(p, Polygon)]
    if len(parts) <= 1:
        return turn
    hatches = [h.footprint for h in bed.hatches]
    if hatches:
        near = [p for p in parts if min(p.distance(h) for h in hatches) <= HATCH_REACH_M]
        parts = near or parts
    return max(parts, key=lambda p: p.area)


def _rod_r(radius_m: float) -> float:
    """A rod's radius as the planner treats it: 1 % larger than surveyed, so that it contains
    the bed's circumscribing polygon of the rod (what the exact checks measure against)."""
    return radius_m * 1.01 + 1e-6


def _merge(iv: list[tuple[float, float]]) -> np.ndarray:
    if not iv:
        return np.zeros((0, 2))
    iv.sort()
    out = [list(iv[0])]
    for a, b in iv[1:]:
        if a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return np.array(out, dtype=float)


def complement(blocked: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The free x-intervals of ``[lo, hi]`` outside the merged ``blocked`` intervals."""
    out = []
    x = lo
    for a, b in blocked:
        if a > x:
            out.append((x, min(a, hi)))
        x = max(x, b)
        if x >= hi:
            break
    if x < hi:
        out.append((x, hi))
    return np.array([(a, b) for a, b in out if b > a], dtype=float).reshape(-1, 2)


def _ring_edges(g: BaseGeometry) -> np.ndarray:
    """(E, 4) edges (x0, y0, x1, y1) of every ring of a polygon or multipolygon."""
    out = []
    for poly in shapely.get_parts(g):
        if not isinstance(poly, Polygon) or poly.is_empty:
            continue
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)
            out.append(np.column_stack([c[:-1], c[1:]]))
    return np.vstack(out) if out else np.zeros((0, 4))


def _polygons(g: BaseGeometry) -> BaseGeometry:
    parts = [p for p in shapely.get_parts(g) if isinstance(p, Polygon) and p.area > 1e-8]
    if not parts:
        return Polygon()
    return parts[0] if len(parts) == 1 else MultiPolygon(parts)
