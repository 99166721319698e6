"""The local replan's CPU on a real plan: each unmapped obstacle met in turn, as the robot would.

For each polygon of the unmapped file, in plan order: the first straight whose body meets it
(walked in 5 mm steps), the contact where the body's front touches it, a keep-out marked there
(:class:`raptor.mission.obstacles.ObstacleStore`, 0.3 m), the robot backed off 0.13 m (the
0.15 m back-off ends 2–3 cm short), and :func:`raptor.mission.replan_local.replan_rest` timed
with ``time.process_time`` (best of ``--runs``), and the exact check of the new plan alone
(:func:`raptor.geofence.check_plan`, which the replan runs last); the next obstacle is met
on the replanned plan.
Rods are left out (a rod on the line is met by the body's side, not walked onto here).

    python -m tools.faults.replan_cpu PLAN.json --bed-file b3-l-shape \\
        --unmapped tests/sim/data/b3-unmapped.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

from shapely.geometry import LineString, Polygon

from raptor.bed import BedError, load_bed
from raptor.errors import PlanError
from raptor.geofence import DEFAULT_BODY, body_at, check_plan
from raptor.mission.obstacles import ObstacleStore
from raptor.mission.replan_local import replan_rest
from raptor.plan import Plan, Pose2D, Straight, plan_from_json

BACKED_M = 0.13


def _contact(plan: Plan, box: Polygon) -> tuple[int, Pose2D] | None:
    for i, m in enumerate(plan.motions):
        if not isinstance(m, Straight) or m.length_m <= 0:
            continue
        if LineString([m.from_m, m.to_m]).distance(box) >= DEFAULT_BODY.half_width_m:
            continue
        ux, uy = (m.to_m[0] - m.from_m[0]) / m.length_m, (m.to_m[1] - m.from_m[1]) / m.length_m
        t = 0.0
        while t < m.length_m:
            p = Pose2D(m.from_m[0] + ux * t, m.from_m[1] + uy * t, m.heading_rad)
            if body_at(p).intersects(box):
                return i, p
            t += 0.005
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.faults.replan_cpu",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("plan", type=Path, metavar="PLAN.json")
    ap.add_argument("--bed-file", required=True, metavar="NAME|FILE")
    ap.add_argument("--unmapped", required=True, type=Path, metavar="FILE")
    ap.add_argument("--runs", type=int, default=5, metavar="N")
    a = ap.parse_args(argv)
    try:
        plan = plan_from_json(json.loads(a.plan.read_text()))
        bed = load_bed(a.bed_file)
        feats = json.loads(a.unmapped.read_text())["features"]
    except (OSError, ValueError, KeyError, PlanError, BedError) as exc:
        print(f"replan_cpu: {exc}", file=sys.stderr)
        return 2
    boxes = [Polygon(f["geometry"]["coordinates"][0]) for f in feats
             if f["geometry"]["type"] == "Polygon"]
    store = ObstacleStore(tempfile.mkdtemp(), bed, fsync=False)
    for k, box in enumerate(boxes):
        hit = _contact(plan, box)
        if hit is None:
            print(f"obstacle {k}: no straight of the plan meets it")
            continue
        i, p = hit
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        store.add(p.x_m + c * DEFAULT_BODY.front_m, p.y_m + s * DEFAULT_BODY.front_m, 0.3, 0.0,
                  "travel", "replan_cpu", (p.x_m, p.y_m, p.yaw_rad))
        working = store.working_bed()
        pose = Pose2D(p.x_m - c * BACKED_M, p.y_m - s * BACKED_M, p.yaw_rad)
        best, local = math.inf, None
        for _ in range(a.runs):
            t0 = time.process_time()
            local = replan_rest(plan, i, pose, working)
            best = min(best, time.process_time() - t0)
        if local is None:
            print(f"obstacle {k}: motion {i}, {1000 * best:.1f} ms: no admissible way on")
            return 1
        check = math.inf
        for _ in range(a.runs):
            t0 = time.process_time()
            bad = check_plan(local.plan, working)
            check = min(check, time.process_time() - t0)
        assert bad == []
        print(f"obstacle {k}: motion {i} (row {plan.motions[i].row}) at "  # type: ignore[union-attr]
              f"({pose.x_m:.2f}, {pose.y_m:.2f}) m: replan_rest {1000 * best:.1f} ms CPU "
              f"(its exact check of the new plan alone {1000 * check:.1f} ms); "
              f"{len(local.plan.motions)} motions, rows losing length "
              f"{list(local.given_up_rows)}, {local.given_up_row_m:.2f} m given up, "
              f"rows lost {list(local.lost_rows)}")
        plan = local.plan
    return 0


if __name__ == "__main__":
    sys.exit(main())
