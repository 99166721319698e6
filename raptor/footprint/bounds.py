"""Measuring ceiling plans honestly: the visible target, the strip reference, lower bounds.

**Visible target.** What must be seen is the bed's ``target`` (panels, minus voids, hatches and
obstacles whose ``target_below`` is false). Part of it no admissible pose can see at all (a wall
strip behind a duct end, a dead-end too narrow for the body): that part is reported as
*unseeable* and left out of the coverage fraction's denominator — never silently. The
visible target here is an **over**-estimate of what any pose and any mount within the bounds can
see: the target within ``r_max`` (the farthest footprint point over the mount bounds' corners) of
a position the body fits at one of 12 headings (or in the turning C-space). Over-estimating
the denominator can only make a plan's coverage look worse, never better.

**Lower bounds** for any plan of straights and in-place turns with footprint of area ``A_F``,
widest extent ``w`` and farthest point ``r_max``, on a visible area ``A`` split into ``k``
admissible pieces:

* tube: ``L ≥ (A − k·π·r_max²) / (2·r_max)`` — all that is seen lies within r_max of the path;
* mixed: ``A − A_F ≤ w·L + ½·r_max²·Θ`` — a turn by dθ adds at most ½·r_max²·dθ;
* time / energy: the minimum of ``c_L·L + c_Θ·Θ`` under both (a two-variable LP, solved at its
  vertices, :func:`raptor.energy.lower_bound`) with the steady per-metre and per-radian costs
  of the time/energy model.

The **strip reference** ``A / w_row`` (``w_row``: the view's extent across the row) is not a
bound but the yardstick of a scan-free boustrophedon.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import MultiPoint, box
from shapely.geometry.base import BaseGeometry

from raptor.energy import EnergyModel, MotionLimits, lower_bound
from raptor.footprint.camera import CameraModel, footprint_robot, polygon_area
from raptor.footprint.cspace import CSpace

VISIBLE_HEADINGS = 12


def r_max_over_bounds(camera: CameraModel,
                      mount_bounds: tuple[tuple[float, float], ...]) -> float:
    """Farthest footprint point from the rotation centre over the corners of the mount box
    and a few interior pitches (the footprint grows with the pitch, so the corners dominate)."""
    best = 0.0
    for corner in itertools.product(*mount_bounds):
        fp = footprint_robot(camera, corner)
        if len(fp):
            best = max(best, float(np.hypot(fp[:, 0], fp[:, 1]).max()))
    return best


def straight_space(cs: CSpace, heading_rad: float) -> BaseGeometry:
    """Positions where the body rectangle (+ clearance, no tracking margin) fits at heading."""
    hl = cs.body.length_m / 2 + cs.clearance_m
    hw = cs.body.width_m / 2 + cs.clearance_m
    rect = affinity.rotate(box(-hl, -hw, hl, hw), heading_rad, origin=(0, 0), use_radians=True)
    corners = np.asarray(rect.exterior.coords)[:-1]
    grown = []
    for poly in shapely.get_parts(cs.blocked):
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)
            for a, b in itertools.pairwise(c):
                grown.append(MultiPoint(np.vstack([a + corners, b + corners])).convex_hull)
    for (x, y), r in zip(cs.rods_xy, cs.rods_r, strict=True):
        grown.append(affinity.translate(rect.buffer(r, join_style="mitre"), x, y))
    obstacles = shapely.unary_union([cs.blocked, *grown])
    return cs.bed.outline.difference(obstacles)


@dataclass(frozen=True)
class VisibleTarget:
    target: BaseGeometry
    visible: BaseGeometry
    unseeable: BaseGeometry
    admissible: BaseGeometry      # union of the positions used
    r_max_m: float
    pieces: int                   # connected admissible pieces (k of the tube bound)


def visible_target(cs: CSpace, camera: CameraModel,
                   mount_bounds: tuple[tuple[float, float], ...]) -> VisibleTarget:
    r_max = r_max_over_bounds(camera, mount_bounds)
    spaces = [cs.turn] + [straight_space(cs, math.pi * i / VISIBLE_HEADINGS)
                          for i in range(VISIBLE_HEADINGS)]
    adm = shapely.unary_union(spaces)
    target = cs.bed.target
    visible = target.intersection(adm.buffer(r_max))
    pieces = len([p for p in shapely.get_parts(adm) if p.area > 1e-6])
    return VisibleTarget(target, visible, target.difference(visible), adm, r_max, pieces)


@dataclass(frozen=True)
class FootprintSize:
    area_m2: float
    width_max_m: float      # widest extent over all directions
    width_row_m: float      # extent across the row (heading along the row)
    r_max_m: float

    @classmethod
    def of(cls, fp: np.ndarray) -> FootprintSize:
        if len(fp) < 3:
            return cls(0.0, 0.0, 0.0, 0.0)
        widths = []
        for t in np.linspace(0, math.pi, 361):
            n = np.array([-math.sin(t), math.cos(t)])
            p = fp @ n
            widths.append(float(p.max() - p.min()))
        return cls(abs(polygon_area(fp)), max(widths), float(fp[:, 1].max() - fp[:, 1].min()),
                   float(np.hypot(fp[:, 0], fp[:, 1]).max()))


@dataclass(frozen=True)
class Bounds:
    strip_reference_m: float
    tube_path_m: float
    mixed_path_m: float          # the least L when no turning at all is allowed (Θ = 0)
    time_s: float
    energy_j: float

    def to_json(self) -> dict[str, float]:
        return {"strip_reference_m": self.strip_reference_m, "tube_path_m": self.tube_path_m,
                "mixed_path_m": self.mixed_path_m, "time_lower_bound_s": self.time_s,
                "energy_lower_bound_j": self.energy_j}


def lower_bounds(visible_area_m2: float, pieces: int, fp: FootprintSize,
                 limits: MotionLimits, model: EnergyModel) -> Bounds:
    """Bounds for a visible area with footprint ``fp`` (:func:`raptor.energy.lower_bound`;
    the time bound is the same LP with only the constant draw, 1 W: joules = seconds)."""
    if visible_area_m2 <= 0 or fp.r_max_m <= 0 or fp.width_max_m <= 0:
        return Bounds(0.0, 0.0, 0.0, 0.0, 0.0)
    e = lower_bound(visible_area_m2, fp.area_m2, fp.width_max_m, fp.r_max_m, pieces,
                    limits, model)
    clock = EnergyModel(c_rr=0.0, mu_lat=0.0, p0_w=1.0)
    t = lower_bound(visible_area_m2, fp.area_m2, fp.width_max_m, fp.r_max_m, pieces,
                    limits, clock)
    mixed = max(0.0, visible_area_m2 - fp.area_m2) / fp.width_max_m
    strip = visible_area_m2 / fp.width_row_m if fp.width_row_m > 0 else math.inf
    return Bounds(strip, e.path_m, max(mixed, e.path_m), t.energy_j, e.energy_j)
