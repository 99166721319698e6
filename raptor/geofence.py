"""Exact body checks on a bed: where the robot's body is, sweeps, and touches.

The body itself is :mod:`raptor.body` (re-exported here: :class:`BodyGeometry`,
:data:`DEFAULT_BODY`, :data:`DEFAULT_CLEARANCE_M`, :data:`DEFAULT_TRACKING_M`).

The checks are exact: a straight sweeps the hull of the body's end rectangles (a translation
of a convex body), an in-place turn the circle of the turning radius about the rotation
centre, and each is measured against the bed's forbidden parts (outside the outline, outline
holes, voids, hatches, obstacles, keep-outs, rods as centre + radius) with GEOS distances,
found through an STRtree. :func:`check_plan` names every part a placement comes too close to;
:func:`min_clearance` gives the plan's smallest clearance; :func:`check_fits_bed_exact` is the
plan check the runtime and the replanner use.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from raptor.body import DEFAULT_BODY, DEFAULT_CLEARANCE_M, DEFAULT_TRACKING_M, BodyGeometry
from raptor.errors import PlanError
from raptor.plan import Plan, Pose2D, Rotate

if TYPE_CHECKING:
    from raptor.bed import Bed

__all__ = ["DEFAULT_BODY", "DEFAULT_CLEARANCE_M", "DEFAULT_TRACKING_M", "BodyGeometry", "Placement",
           "Sweep", "Violation", "body_at", "check_fits_bed_exact", "check_plan", "clearance_at",
           "min_clearance", "placements", "swept_straight", "turn_disc"]

# --- placing the body -----------------------------------------------------------------------


def _rect(body: BodyGeometry, x: float, y: float, yaw: float) -> list[tuple[float, float]]:
    c, s = math.cos(yaw), math.sin(yaw)
    return [(x + c * px - s * py, y + s * px + c * py) for px, py in body.corners()]


def body_at(pose: Pose2D, body: BodyGeometry = DEFAULT_BODY,
            clearance_m: float = 0.0) -> Polygon:
    """The body rectangle at a pose, grown by ``clearance_m`` (rounded corners)."""
    rect = Polygon(_rect(body, pose.x_m, pose.y_m, pose.yaw_rad))
    return rect.buffer(clearance_m, quad_segs=8) if clearance_m > 0 else rect


def swept_straight(a_m: tuple[float, float], b_m: tuple[float, float],
                   body: BodyGeometry = DEFAULT_BODY, clearance_m: float = 0.0,
                   heading_rad: float | None = None) -> Polygon:
    """What the body covers driving straight from ``a_m`` to ``b_m`` facing the way it goes
    (or ``heading_rad``): the hull of its two end rectangles, exact for a translation."""
    yaw = (math.atan2(b_m[1] - a_m[1], b_m[0] - a_m[0]) if heading_rad is None
           else heading_rad)
    hull = shapely.convex_hull(shapely.multipoints(np.array(
        _rect(body, a_m[0], a_m[1], yaw) + _rect(body, b_m[0], b_m[1], yaw))))
    if not isinstance(hull, Polygon):
        raise ValueError("swept_straight: degenerate body")
    return hull.buffer(clearance_m, quad_segs=8) if clearance_m > 0 else hull


def turn_disc(at_m: tuple[float, float], body: BodyGeometry = DEFAULT_BODY,
              clearance_m: float = 0.0) -> Polygon:
    """The disc the body sweeps turning in place at ``at_m`` (plus clearance), drawn as a
    polygon that circumscribes the true disc. The checks below use the exact circle."""
    r = (body.turn_radius_m + clearance_m) / math.cos(math.pi / 64)
    return Point(at_m).buffer(r, quad_segs=16)


# --- what the body must keep clear of --------------------------------------------------------


@dataclass(frozen=True)
class _Parts:
    """The bed's forbidden set as separate named parts in an STRtree. A rod is its centre
    point with its radius (``inflate_m``), so distances to it are exact."""

    geoms: np.ndarray
    inflate_m: np.ndarray
    labels: tuple[str, ...]
    feature_index: tuple[int | None, ...]
    tree: shapely.STRtree


_BODY_KINDS = frozenset({"void", "hatch", "obstacle", "keepout"})


@functools.lru_cache(maxsize=8)
def _parts(bed: Bed) -> _Parts:
    geoms: list[BaseGeometry] = [bed.outside]
    inflate = [0.0]
    labels = ["outside the outline"]
    index: list[int | None] = [None]
    for k, hole in enumerate(bed.outline_holes):
        geoms.append(hole)
        inflate.append(0.0)
        labels.append(f"outline hole {k}")
        index.append(None)
    for f in bed.features:
        if f.kind.value == "rod":
            geoms.append(f.geometry)
            inflate.append(f.radius_m)
        elif f.kind.value in _BODY_KINDS:
            geoms.append(f.geometry)
            inflate.append(0.0)
        else:
            continue
        labels.append(f.label)
        index.append(f.index)
    arr = np.array(geoms, dtype=object)
    return _Parts(arr, np.array(inflate), tuple(labels), tuple(index), shapely.STRtree(arr))


# --- a plan's motions as body placements ------------------------------------------------------

_ANGLE_EPS = 1e-9
_GAP_M = 1e-6


class Sweep(enum.Enum):
    START = "start"
    STRAIGHT = "straight"
    TURN = "turn"


@dataclass(frozen=True)
class Placement:
    """One thing the body does: the start pose, a straight or an in-place turn. ``motion`` is
    the index of the plan motion it belongs to (None for the start); a motion may need more
    than one (the implicit turn before a straight, the drive to a motion's start)."""

    motion: int | None
    kind: Sweep
    at_m: tuple[float, float]
    geometry: BaseGeometry
    inflate_m: float


def placements(plan: Plan, body: BodyGeometry = DEFAULT_BODY) -> list[Placement]:
    """Every placement of the body the plan makes, as the mission drives it (and as
    :func:`raptor.footprint.sweep.plan_moves` measures it): a motion that starts away from
    where the last ended is reached by turning and driving there; a straight whose direction
    differs from the heading is preceded by the turn onto it."""
    out = [Placement(None, Sweep.START, (plan.start.x_m, plan.start.y_m),
                     body_at(plan.start, body), 0.0)]
    x, y, h = plan.start.x_m, plan.start.y_m, plan.start.yaw_rad

    def rotate_to(i: int, target: float) -> None:
        nonlocal h
        delta = _wrap(target - h)
        if abs(delta) > _ANGLE_EPS:
            out.append(Placement(i, Sweep.TURN, (x, y), Point(x, y), body.turn_radius_m))
            h += delta

    def drive_to(i: int, p: tuple[float, float]) -> None:
        nonlocal x, y
        if math.dist((x, y), p) > _GAP_M:
            rotate_to(i, math.atan2(p[1] - y, p[0] - x))
            out.append(Placement(i, Sweep.STRAIGHT, (x, y),
                                 swept_straight((x, y), p, body, heading_rad=h), 0.0))
            x, y = p

    for i, m in enumerate(plan.motions):
        if isinstance(m, Rotate):
            drive_to(i, m.at_m)
            x, y = m.at_m
            rotate_to(i, m.heading_rad)
        else:
            drive_to(i, m.from_m)
            x, y = m.from_m
            drive_to(i, m.to_m)
    return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Violation:
    """A placement that comes closer than required to a forbidden part of the bed."""

    motion: int | None
    kind: Sweep
    at_m: tuple[float, float]
    clearance_m: float   # found; 0 when touching or overlapping
    required_m: float
    hit: str             # "feature 3 (rod)", "outline hole 0", "outside the outline"
    feature_index: int | None

    def __str__(self) -> str:
        where = "start" if self.motion is None else f"motion {self.motion} ({self.kind.value})"
        return (f"{where} at ({self.at_m[0]:.3f}, {self.at_m[1]:.3f}): body "
                f"{self.clearance_m:.3f} m from {self.hit}, needs {self.required_m:.3f} m")


def _distances(items: list[Placement], bed: Bed, reach_m: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(placement index, part index, clearance) for every pair closer than ``reach_m``."""
    parts = _parts(bed)
    geoms = np.array([p.geometry for p in items], dtype=object)
    grow = np.array([p.inflate_m for p in items])
    search = reach_m + float(grow.max(initial=0.0)) + float(parts.inflate_m.max(initial=0.0))
    pairs = parts.tree.query(geoms, predicate="dwithin", distance=search)
    i, j = pairs[0], pairs[1]
    d = shapely.distance(geoms[i], parts.geoms[j]) - grow[i] - parts.inflate_m[j]
    return i, j, np.maximum(d, 0.0)


def straights_clear(a_m: np.ndarray, b_m: np.ndarray, bed: Bed,
                    body: BodyGeometry = DEFAULT_BODY,
                    clearance_m: float = DEFAULT_CLEARANCE_M) -> np.ndarray:
    """Which straights ``a_m[i] → b_m[i]`` (the body facing the way it goes) keep
    ``clearance_m`` from the bed's forbidden set, as :func:`check_plan` measures a straight:
    a replan's test of a leg it would drive instead of the planner's connector."""
    a_m = np.asarray(a_m, float).reshape(-1, 2)
    b_m = np.asarray(b_m, float).reshape(-1, 2)
    ok = np.ones(len(a_m), bool)
    d = b_m - a_m
    k = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) > _GAP_M)
    if not len(k):
        return ok
    yaw = np.arctan2(d[k, 1], d[k, 0])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    px, py = np.array(body.corners(), float).T                      # (4,), (4,)
    ends = [np.stack([p[k, 0:1] + c * px - s * py, p[k, 1:2] + s * px + c * py], axis=-1)
            for p in (a_m, b_m)]
    hulls = shapely.convex_hull(shapely.multipoints(np.concatenate(ends, axis=1)))
    items = [Placement(int(i), Sweep.STRAIGHT, (float(a_m[i, 0]), float(a_m[i, 1])), h, 0.0)
             for i, h in zip(k, hulls, strict=True)]
    i, _, dist = _distances(items, bed, clearance_m)
    for j in i[dist < clearance_m - 1e-9]:
        ok[k[j]] = False
    return ok


def check_plan(plan: Plan, bed: Bed, body: BodyGeometry = DEFAULT_BODY,
               clearance_m: float = DEFAULT_CLEARANCE_M, margin_m: float = 0.0
               ) -> list[Violation]:
    """Every placement of the plan's body (start, straights, turns) closer than
    ``clearance_m + margin_m`` to the bed's forbidden set (outside the outline, openings,
    obstacles, rods, keep-outs), one violation per placement and part it comes too close to,
    in plan order. ``margin_m`` is the tracking margin (e.g. :data:`DEFAULT_TRACKING_M`): a
    body off its line by m is never closer than m less. Empty: the plan is safe."""
    items = placements(plan, body)
    required = clearance_m + margin_m
    i, j, d = _distances(items, bed, required)
    parts = _parts(bed)
    bad = np.flatnonzero(d < required - 1e-9)
    order = bad[np.lexsort((j[bad], i[bad]))]
    return [Violation(items[i[k]].motion, items[i[k]].kind, items[i[k]].at_m, float(d[k]),
                      required, parts.labels[j[k]], parts.feature_index[j[k]])
            for k in order]


def min_clearance(plan: Plan, bed: Bed, body: BodyGeometry = DEFAULT_BODY) -> float:
    """The smallest distance between the plan's body (at every placement) and the bed's
    forbidden set, m (0: it touches or overlaps)."""
    items = placements(plan, body)
    x0, y0, x1, y1 = bed.bounds
    reach = 0.25
    while True:
        i, _, d = _distances(items, bed, reach)
        if len(np.unique(i)) == len(items) or reach > (x1 - x0) + (y1 - y0):
            return float(d.min()) if len(d) else math.inf
        reach *= 4.0


def clearance_at(pose: Pose2D, bed: Bed, body: BodyGeometry = DEFAULT_BODY,
                 turning: bool = False) -> tuple[float, str]:
    """The body's clearance at one pose (its turning disc if ``turning``) and the part it is
    nearest to — for the runtime's and the simulator's per-tick checks."""
    geom = Point(pose.x_m, pose.y_m) if turning else body_at(pose, body)
    item = Placement(None, Sweep.TURN if turning else Sweep.START, (pose.x_m, pose.y_m),
                     geom, body.turn_radius_m if turning else 0.0)
    reach = 0.25
    while True:
        _, j, d = _distances([item], bed, reach)
        if len(d):
            k = int(np.argmin(d))
            return float(d[k]), _parts(bed).labels[j[k]]
        reach *= 4.0


def check_fits_bed_exact(plan: Plan, bed: Bed, body: BodyGeometry | None = None,
                         clearance_m: float | None = None, margin_m: float = 0.0) -> None:
    """Raise PlanError unless the plan was made for ``bed`` (when it names one) and the body,
    with clearance (default :data:`DEFAULT_CLEARANCE_M`) plus ``margin_m``,
    keeps clear of everything the bed forbids at every pose, straight and turn — the exact
    polygon check of :func:`check_plan`. The message gives the first violation
    and how many there are."""
    if plan.bed_ref is not None and plan.bed_ref.hash != bed.hash:
        raise PlanError(f"plan: made for bed {plan.bed_ref.name!r} ({plan.bed_ref.hash[:12]}…), "
                        f"not for bed {bed.name!r} ({bed.hash[:12]}…)")
    bad = check_plan(
        plan, bed, body or DEFAULT_BODY,
        DEFAULT_CLEARANCE_M if clearance_m is None else clearance_m, margin_m)
    if bad:
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise PlanError(f"plan: does not fit bed {bed.name!r}: {bad[0]}{more}")
