"""The paper's zig-zag (section 4.2) for one design, as the plan motions the robot drives.

The paper's figures (``n_rows``, ``S_row``, ``S_transition``, path) stay those of the closed form
(:mod:`raptor.footprint.paper_model`); they are what the optimiser minimised and what Table 2
prints. The paper's own zig-zag, however, drives every row over L − R, so on return rows the
robot goes back to X = 0 and its view ends R beyond the wall. The motions built here are the
consistent version of the same zig-zag, for the robot's reference point in the bed frame:

* rows run along X at ``Y_k = b/2 + k·s`` (k = 0 … n − 1) with spacing ``s = S_transition``,
  shrunk only if the last row would otherwise lie beyond ``B − b/2`` (never with the defaults);
* row 0 starts at the wall (X = 0, or ``start_x_m`` — half the body's length plus a
  clearance for a plan the robot drives — heading 0) and ends at ``X = L − R`` where the view
  reaches the far wall; every later row runs between ``X = R`` and ``X = L − R`` (length
  L − 2R), so the view reaches each wall exactly once and the robot never leaves the bed;
* between rows: rotate in place to +90°, drive the transition, rotate to the next row's heading.

So the driven path is ``(L − R) + (n − 1)·(L − 2R) + (n − 1)·s`` — shorter than the paper's
figure by ``(n − 1)·R``. The bed must be longer than 2R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from raptor.errors import PlanError
from raptor.footprint import paper_model
from raptor.plan import Plan, Pose2D, Rotate, Straight


@dataclass(frozen=True)
class PaperZigzag:
    """The closed-form zig-zag figures of one design (the paper's, per row / per transition)."""

    n_rows: int
    row_length_m: float
    transition_length_m: float
    path_length_m: float
    area_missed_m2: float
    l_m: float
    b_m: float
    reach_m: float

    def to_json(self) -> dict:
        return {"n_rows": self.n_rows, "row_length_m": self.row_length_m,
                "transition_length_m": self.transition_length_m}


def figures(design: tuple[float, float, float, float], *, length_m: float, width_m: float,
            camera: paper_model.Camera = paper_model.PAPER_CAMERA,
            rows: str = "floor") -> PaperZigzag:
    t = paper_model.evaluate(*design, length_m=length_m, width_m=width_m, camera=camera, rows=rows)
    return PaperZigzag(int(t.n_rows), float(t.row_length_m), float(t.transition_length_m),
                       float(t.path_length_m), float(t.area_missed_m2), float(t.l_m),
                       float(t.b_m), float(t.reach_m))


def build_plan(design: tuple[float, float, float, float], *, length_m: float, width_m: float,
               camera: paper_model.Camera = paper_model.PAPER_CAMERA, rows: str = "floor",
               meta: dict | None = None, start_x_m: float = 0.0,
               turn_radius_m: float = 0.0) -> Plan:
    """The plan motions of the paper's zig-zag for ``design`` (see the module docstring).

    ``start_x_m`` is where row 0 starts: the paper starts the reference point at the wall,
    a robot that must keep its body inside the bed starts half its length from it.
    ``turn_radius_m`` (the body's half-diagonal plus a clearance) keeps every point where the
    robot turns in place that far from the walls, so its corners never touch them: the rows
    move in from the walls (and closer together) where the paper's b/2 is smaller."""
    z = figures(design, length_m=length_m, width_m=width_m, camera=camera, rows=rows)
    reach = z.reach_m
    if not 2.0 * reach < length_m:
        raise PlanError(
            f"bed: the paper's zig-zag needs a bed longer than twice the view's reach "
            f"(2 x {reach:.3f} m); got length {length_m} m")
    if not 2.0 * turn_radius_m < min(length_m, width_m):
        raise PlanError(f"bed: too small for the robot to turn in (needs more than "
                        f"{2 * turn_radius_m:.3f} m each way)")
    y0 = min(max(z.b_m / 2.0, turn_radius_m), width_m / 2.0)
    spacing = z.transition_length_m
    if z.n_rows > 1:
        spacing = min(spacing, (width_m - y0 - max(y0, turn_radius_m)) / (z.n_rows - 1))
    near, far = max(reach, turn_radius_m), min(length_m - reach, length_m - turn_radius_m)
    motions: list[Straight | Rotate] = []
    x, y_prev = start_x_m, y0
    for k in range(z.n_rows):
        y = y0 + k * spacing
        heading = 0.0 if k % 2 == 0 else math.pi
        end = far if k % 2 == 0 else near
        if k > 0:
            motions.append(Rotate((x, y_prev), math.pi / 2))
            motions.append(Straight((x, y_prev), (x, y), None))
            motions.append(Rotate((x, y), heading))
        motions.append(Straight((x, y), (end, y), k))
        x, y_prev = end, y
    return Plan(length_m, width_m, Pose2D(start_x_m, y0, 0.0), tuple(motions), dict(meta or {}))
