"""What a local replan after a back-off gives up: the rows, their length and area.

Why: a replan around a keep-out (:func:`raptor.mission.replan_local.replan_rest`) cuts the
rows the keep-out crosses and gives up what it cannot reach; the operator must see how much
coverage that costs (``raptor ctl status``: ``health.blocked.replans``).

Contract: :func:`given_up` is pure. The length is the row driving dropped, as the replan
measured it (:attr:`~raptor.mission.replan_local.LocalPlan.given_up_row_m`: per row, its length
in the rest of the old plan minus its length in the new one). The area is that length times the
plan's row spacing (the smallest distance between two distinct parallel rows of the old plan):
an estimate of the swaths not seen, ``None`` for a plan of one row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from raptor.mission.replan_local import LocalPlan
from raptor.plan import Plan, Pose2D, Straight


@dataclass(frozen=True)
class Replan:
    """One local replan (or the reason there was none) for the status and the obstacle topic."""

    t_s: float
    blocked_index: int
    obstacle: int | None
    resumes_at: int | None
    waypoint: tuple[float, float] | None
    given_up_rows: tuple[int, ...]
    given_up_row_m: float
    given_up_m2: float | None
    reason: str

    def to_json(self) -> dict[str, object]:
        return {"t_s": self.t_s, "blocked_index": self.blocked_index, "obstacle": self.obstacle,
                "resumes_at": self.resumes_at,
                "waypoint_m": None if self.waypoint is None else
                [round(self.waypoint[0], 3), round(self.waypoint[1], 3)],
                "given_up_rows": list(self.given_up_rows),
                "given_up_row_m": round(self.given_up_row_m, 3),
                "given_up_m2": None if self.given_up_m2 is None else round(self.given_up_m2, 3),
                "reason": self.reason}


def given_up(plan: Plan, blocked_index: int, pose: Pose2D,
             local: LocalPlan) -> tuple[float, float | None]:
    """(row length given up in m, its area in m² or None); see the module docstring."""
    spacing = row_spacing_m(plan)
    length = local.given_up_row_m
    return length, None if spacing is None else length * spacing


def row_spacing_m(plan: Plan) -> float | None:
    """The smallest distance between two distinct parallel rows of ``plan`` (None: none)."""
    lines: list[tuple[float, float, float]] = []   # heading mod pi, unit normal offset
    for m in plan.motions:
        if isinstance(m, Straight) and m.row is not None and m.length_m > 0:
            ux, uy = _unit(m)
            heading = math.atan2(uy, ux) % math.pi
            nx, ny = -math.sin(heading), math.cos(heading)
            lines.append((heading, nx * m.from_m[0] + ny * m.from_m[1], float(m.row)))
    best: float | None = None
    for i, (h1, o1, r1) in enumerate(lines):
        for h2, o2, r2 in lines[i + 1:]:
            dh = abs(h1 - h2)
            if r1 == r2 or min(dh, math.pi - dh) > 1e-3:
                continue
            d = abs(o1 - o2)
            if d > 1e-6 and (best is None or d < best):
                best = d
    return best


def _unit(m: Straight) -> tuple[float, float]:
    n = max(m.length_m, 1e-12)
    return (m.to_m[0] - m.from_m[0]) / n, (m.to_m[1] - m.from_m[1]) / n
