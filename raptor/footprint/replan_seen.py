"""What a blocked robot has seen so far, and the part of a row still to see: the planner
service's replan works on the part of the target not yet seen.

Why: the replan request carries the robot's coverage so far — the straights it drove, the
blocked one up to where it stands (``driven_m``, docs/link.md) — not just the rows it
completed: a row driven in part before an earlier replan, or seen already by the rows beside
it, need not be driven again.

Contract (pure; the camera and mount are the old plan's ``camera`` and ``design``, the
footprint the planner swept, :func:`raptor.footprint.camera.footprint_robot`):

* :func:`plan_footprint` — the footprint polygon (robot frame), None when the plan does not
  say its camera and mount (then nothing is trimmed);
* :func:`reversal_keeps_swath` — whether a row driven the other way sees the same strip: the
  footprint's lateral extent is symmetric about the body's axis within :data:`SWATH_SYMMETRY_M`
  (a camera looking sideways — B1's and B3's planned mounts — sees the other side of the row
  line when the row is reversed, and the swaths the planner laid side by side no longer meet);
  True when the plan does not say its camera;
* :func:`seen_area` — the union of the footprint swept along each driven straight (the body
  facing the way it went: the hull of the footprint at both ends, exact for a translation of
  a convex footprint);
* :func:`unseen_span` — for a row piece ``a → b``, the stretch from the first to the last
  :data:`STEP_M` step whose swept footprint sees at least :data:`MIN_NEW_M2` of ``target``
  (the bed's free area) outside ``seen``; None when no step does (the piece sees nothing new).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely
from shapely.geometry import MultiPoint, Polygon
from shapely.geometry.base import BaseGeometry

from raptor.footprint.camera import CameraModel, footprint_robot
from raptor.footprint.sweep import place
from raptor.plan import Plan

#: the steps along a row piece at which what it would see is measured (m)
STEP_M = 0.05
#: a step must see this much not seen yet to be driven (m²: a 4 cm wide strip along a 5 cm
#: step; less is the edge of the swaths' designed overlap)
MIN_NEW_M2 = 0.002

#: how far the footprint's lateral extent may be off the body's axis for a row to be driven
#: either way (m)
SWATH_SYMMETRY_M = 0.01

Segment = tuple[tuple[float, float], tuple[float, float]]


def plan_footprint(plan: Plan) -> np.ndarray | None:
    """The plan's camera footprint in the robot frame, or None (no camera or mount)."""
    cam: Any = plan.meta.get("camera")
    design: Any = plan.meta.get("design")
    if not isinstance(cam, dict) or not isinstance(design, dict):
        return None
    try:
        camera = CameraModel(**{k: float(cam[k]) for k in ("height_m", "fov_rad") if k in cam})
        mount = tuple(float(design[k]) for k in ("x_m", "y_m", "alpha_rad", "beta_rad"))
    except (KeyError, TypeError, ValueError):
        return None
    fp = footprint_robot(camera, mount)
    return fp if len(fp) >= 3 else None


def reversal_keeps_swath(plan: Plan) -> bool:
    """See the module docstring."""
    fp = plan_footprint(plan)
    if fp is None:
        return True
    return abs(float(fp[:, 1].min()) + float(fp[:, 1].max())) <= SWATH_SYMMETRY_M


def _swept(footprint: np.ndarray, a: tuple[float, float], b: tuple[float, float],
           yaw_rad: float) -> BaseGeometry:
    placed = place(footprint, np.array([[a[0], a[1], yaw_rad], [b[0], b[1], yaw_rad]]))
    return MultiPoint(placed.reshape(-1, 2)).convex_hull


def seen_area(footprint: np.ndarray, driven: Sequence[Segment]) -> BaseGeometry:
    """See the module docstring (empty for no straights)."""
    hulls = []
    for a, b in driven:
        if math.dist(a, b) < 1e-9:
            continue
        hulls.append(_swept(footprint, a, b, math.atan2(b[1] - a[1], b[0] - a[0])))
    return shapely.unary_union(hulls) if hulls else Polygon()


def unseen_span(a: tuple[float, float], b: tuple[float, float], footprint: np.ndarray,
                seen: BaseGeometry, target: BaseGeometry) -> Segment | None:
    """See the module docstring: ``(a', b')`` on ``a → b``, or None."""
    length = math.dist(a, b)
    yaw = math.atan2(b[1] - a[1], b[0] - a[0])
    whole = _swept(footprint, a, b, yaw)
    new = whole.intersection(target).difference(seen)
    if new.area < MIN_NEW_M2:
        return None
    if new.area >= whole.intersection(target).area - MIN_NEW_M2:
        return a, b                                     # nothing of it seen yet
    n = max(1, math.ceil(length / STEP_M))
    ts = np.linspace(0.0, length, n + 1)
    ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
    pts = [(a[0] + ux * t, a[1] + uy * t) for t in ts]
    shapely.prepare(new)
    fresh = [k for k in range(n)
             if _swept(footprint, pts[k], pts[k + 1], yaw).intersection(new).area >= MIN_NEW_M2]
    if not fresh:
        return None
    lo, hi = ts[fresh[0]], ts[fresh[-1] + 1]
    return ((a[0] + ux * lo, a[1] + uy * lo) if lo > 0 else a,
            (a[0] + ux * hi, a[1] + uy * hi) if hi < length else b)
