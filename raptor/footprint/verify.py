"""Independent checks of a selected ceiling plan: exact coverage and exact body clearance.

* **Coverage, exact polygons** (:mod:`raptor.footprint.coverage_polygon`): the union of the
  footprint's sweep along the plan's moves, intersected with the visible target — no raster,
  a different construction from the optimiser's measure.
* **Clearance** (:mod:`raptor.geofence`): every placement the plan makes (start pose, each
  straight's swept rectangle, each in-place turn's disc, connectors included) against the
  bed's forbidden set with exact polygons. Violations are counted at the configured clearance,
  and *under tracking* with the tracking margin added (a body off its line by m is never
  closer than m less; the planner's C-spaces include the margin for rows, turns and
  connectors alike, so both counts must be zero); the clearance under tracking is the nominal
  minimum less the margin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from shapely.geometry.base import BaseGeometry

from raptor.bed import Bed
from raptor.footprint.camera import CameraModel, footprint_robot
from raptor.footprint.coverage_polygon import swept_geometry
from raptor.footprint.sweep import RobotBody, plan_moves
from raptor.geofence import BodyGeometry, check_plan, min_clearance
from raptor.plan import Plan


def body_geometry(body: RobotBody) -> BodyGeometry:
    return BodyGeometry(body.length_m / 2, body.length_m / 2, body.width_m / 2)


@dataclass(frozen=True)
class Verification:
    coverage_exact: float
    violations: int
    violations_tracking: int
    min_clearance_m: float
    min_clearance_tracking_m: float

    def to_json(self) -> dict[str, float | int]:
        return {"coverage_exact": self.coverage_exact, "violations": self.violations,
                "violations_under_tracking": self.violations_tracking,
                "min_clearance_m": self.min_clearance_m,
                "min_clearance_under_tracking_m": self.min_clearance_tracking_m}


def exact_coverage(plan: Plan, visible: BaseGeometry, camera: CameraModel,
                   mount: Sequence[float], turn_step_rad: float = math.radians(0.25)) -> float:
    """Share of ``visible`` the plan's footprint sweeps, by exact polygon union."""
    fp = footprint_robot(camera, mount)
    if len(fp) == 0 or visible.area <= 0:
        return 0.0
    seen = swept_geometry(plan_moves(plan), [fp], turn_step_rad)
    return float(seen.intersection(visible).area / visible.area)


def verify(plan: Plan, bed: Bed, visible: BaseGeometry, camera: CameraModel,
           mount: Sequence[float], body: RobotBody, clearance_m: float, tracking_m: float,
           turn_step_rad: float = math.radians(0.25)) -> Verification:
    geo = body_geometry(body)
    nominal = check_plan(plan, bed, geo, clearance_m)
    tracked = check_plan(plan, bed, geo, clearance_m, margin_m=tracking_m)
    clear = min_clearance(plan, bed, geo)
    cov = exact_coverage(plan, visible, camera, mount, turn_step_rad)
    return Verification(cov, len(nominal), len(tracked), clear, clear - tracking_m)
