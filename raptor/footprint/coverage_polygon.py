"""True coverage as exact polygons (shapely): the independent check of the raster.

The same moves (:func:`raptor.footprint.sweep.plan_moves`) and visible footprint pieces, but a
different construction of the swept set and no raster:

* a translation of a convex piece sweeps exactly the convex hull of its two end copies;
* an in-place turn sweeps the union of the convex hulls of consecutive copies taken every
  ``turn_step_rad`` (default 0.25°) — each hull is exact for the chord between the copies, so
  the union converges to the true sweep as the step shrinks (error ≈ R·δ²/8 per edge, i.e.
  micrometres here; a hull also spans a sliver of order δ behind the footprint at the turn's
  first and last step only);
* everything is united, clipped to the bed rectangle, and its area measured.

Slow (tens of milliseconds per plan) and meant for tests and reports, not for the optimiser.
Public API: :func:`swept_geometry`, :func:`polygon_coverage`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPoint, box
from shapely.geometry.base import BaseGeometry

from raptor.footprint.camera import CameraModel, Mount
from raptor.footprint.sweep import (
    Move,
    RobotBody,
    move_poses,
    place,
    plan_moves,
    visible_pieces,
)
from raptor.plan import Plan

DEFAULT_TURN_STEP_RAD = math.radians(0.25)


@dataclass(frozen=True)
class PolygonCoverage:
    coverage_fraction: float
    area_missed_m2: float
    area_covered_m2: float
    seen: BaseGeometry          # the covered part of the bed
    missed: BaseGeometry        # the bed minus what was seen


def _hulls(copies: np.ndarray) -> list[BaseGeometry]:
    """Convex hulls of consecutive copies (S, N, 2) → S − 1 polygons."""
    pairs = np.concatenate([copies[:-1], copies[1:]], axis=1)
    return [MultiPoint(p).convex_hull for p in pairs]


def swept_geometry(moves: Sequence[Move], pieces: Sequence[np.ndarray],
                   turn_step_rad: float = DEFAULT_TURN_STEP_RAD) -> BaseGeometry:
    """The union of everything the pieces sweep along the moves (not clipped to the bed)."""
    parts: list[BaseGeometry] = []
    for piece in pieces:
        if len(piece) < 3:
            continue
        for m in moves:
            parts.extend(_hulls(place(piece, move_poses(m, turn_step_rad))))
    if not parts:
        return shapely.Polygon()
    return shapely.unary_union(parts)


def polygon_coverage(plan: Plan, camera: CameraModel, design: Mount | Sequence[float], *,
                     occlusion: bool = False, body: RobotBody | None = None,
                     turn_step_rad: float = DEFAULT_TURN_STEP_RAD) -> PolygonCoverage:
    """True coverage of ``plan`` by exact polygon union, clipped to the L × B bed."""
    pieces = visible_pieces(camera, design, body or RobotBody(), occlusion)
    bed = box(0.0, 0.0, plan.bed_length_m, plan.bed_width_m)
    seen = swept_geometry(plan_moves(plan), pieces, turn_step_rad).intersection(bed)
    area = bed.area
    covered = float(seen.area)
    return PolygonCoverage(covered / area, area - covered, covered, seen, bed.difference(seen))
