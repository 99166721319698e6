"""Figures of a run with unmapped obstacles (issue 16): detections, pushes, what was seeable.

Why: "visible coverage of what remains reachable" needs a definition the run can be held to.
A keep-out the robot marks takes away poses, so some of the plan's visible target can no
longer be seen by any pose; that part is not the replan's to cover. Here:

* **unseeable** (:func:`unseeable_cells`): the cells of the plan's visible-target raster (the
  grid and mask :func:`raptor.sim.bed_report.visible_coverage` measures on) within the camera
  footprint's reach of a marked keep-out that the plan's footprint (camera and mount of the
  plan) covers from some *admissible* pose of the mapped bed but from none of the working bed
  — an admissible pose: the body rectangle, at any of :data:`YAWS` headings and on a
  :data:`POSE_STEP_M` lattice, keeping the clearance from everything the bed forbids (the
  working bed: the mapped bed plus the marks). What the marks take away, and only that;
  sampled, so a cell seen only from between lattice poses may count either way;
* **reachable coverage**: the cells seen along the ground truth, over the visible target minus
  the unseeable cells.

:func:`run_figures` reads a finished ``raptor demo`` folder (``report.json``, the capture, the
truth log, the runtime's ``obstacles.json``) and gives every figure of docs/sim.md's unmapped
table: mission state and time, executed path, detections, contacts and latency per unmapped
obstacle, falls, the longest push (contact while the mission is not backing off), coverage.

    python -m tools.faults.unmapped_figures DIR [DIR ...] [--unmapped FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from raptor.bed import Bed, FeatureKind, bed_from_json, load_bed
from raptor.geofence import DEFAULT_BODY, DEFAULT_CLEARANCE_M

#: headings sampled for the admissible poses
YAWS = 24
#: lattice of admissible positions sampled (m)
POSE_STEP_M = 0.02


def _context(plan_doc: dict[str, Any], bed: Bed) -> tuple[Any, np.ndarray]:
    """The visible-target raster of ``bed`` and the plan's footprint (robot frame)."""
    from raptor.footprint.camera import CameraModel, footprint_robot
    from raptor.footprint.ceiling import CeilingConfig, Context

    cam_doc = plan_doc.get("camera", {})
    camera = CameraModel(**{k: cam_doc[k] for k in ("height_m", "fov_rad") if k in cam_doc})
    d = plan_doc["design"]
    fp = footprint_robot(camera, (d["x_m"], d["y_m"], d["alpha_rad"], d["beta_rad"]))
    return Context(bed, CeilingConfig(camera=camera)), fp


def lost_cells(grid: Any, origin: tuple[float, float], fp: np.ndarray, bed: Bed,
               working: Bed) -> np.ndarray:
    """(ny, nx) cells of ``grid`` (its corner at ``origin``) within the footprint's reach of a
    mark of ``working`` that the footprint ``fp`` covers from some admissible pose of ``bed``
    but from none of ``working``; see the module docstring."""
    from raptor.footprint.coverage_raster import BedGrid, rasterise_convex
    from raptor.footprint.sweep import place

    lost = np.zeros((grid.ny, grid.nx), dtype=bool)
    marks = [f.footprint for f in working.features if f.kind is FeatureKind.KEEPOUT]
    if not marks or len(fp) < 3:
        return lost
    reach = float(np.hypot(fp[:, 0], fp[:, 1]).max())
    x0, y0 = origin
    corners = np.array(DEFAULT_BODY.corners())
    for mark in marks:
        mx0, my0, mx1, my1 = mark.bounds
        ix0 = max(int((mx0 - reach - x0) / grid.dx), 0)
        iy0 = max(int((my0 - reach - y0) / grid.dy), 0)
        ix1 = min(math.ceil((mx1 + reach - x0) / grid.dx), grid.nx)
        iy1 = min(math.ceil((my1 + reach - y0) / grid.dy), grid.ny)
        local = BedGrid((ix1 - ix0) * grid.dx, (iy1 - iy0) * grid.dy, grid.resolution_m)
        lo = np.array([x0 + ix0 * grid.dx, y0 + iy0 * grid.dy])
        grow = reach + DEFAULT_BODY.turn_radius_m
        px = np.arange(mx0 - grow, mx1 + grow, POSE_STEP_M)
        py = np.arange(my0 - grow, my1 + grow, POSE_STEP_M)
        yaw = np.arange(YAWS) * 2 * math.pi / YAWS
        poses = np.array(np.meshgrid(px, py, yaw)).reshape(3, -1).T
        bodies = shapely.polygons(place(corners, poses))
        seen = []
        for b in (bed, working):
            ok = shapely.distance(bodies, b.forbidden) >= DEFAULT_CLEARANCE_M
            seen.append(rasterise_convex(local, place(fp, poses[ok]) - lo))
        window = lost[iy0:iy1, ix0:ix1]
        h, w = window.shape
        window |= seen[0][:h, :w] & ~seen[1][:h, :w]
    return lost


def unseeable_cells(plan_doc: dict[str, Any], bed: Bed, working: Bed) -> tuple[int, int, float]:
    """(visible-target cells, of them unseeable because of the working bed's marks, cell m²)."""
    ctx, fp = _context(plan_doc, bed)
    lost = lost_cells(ctx.grid, ctx.origin, fp, bed, working)
    return int(ctx.mask.sum()), int((lost & ctx.mask).sum()), ctx.cell_m2


def longest_push_s(truth_path: Path, states: list[tuple[float, str, str]]) -> float:
    """The longest contact while the mission was not backing off (s, truth log times)."""
    longest, since = 0.0, None
    k, state = 0, ""
    with truth_path.open() as f:
        for line in f:
            try:
                d = json.loads(line)
                t, contact = d["t_s"], d["contact"]
            except (json.JSONDecodeError, KeyError):
                continue
            while k < len(states) and states[k][0] <= t:
                state = states[k][1]
                k += 1
            if contact and state != "backing":
                since = t if since is None else since
                longest = max(longest, t - since)
            else:
                since = None
    return longest


def contacts_and_latency(states: list[tuple[float, str, str]], events: list[dict[str, Any]],
                         n_mapped: int) -> tuple[dict[int, int], dict[int, float | None], int]:
    """(contacts per unmapped obstacle, its latency from first contact to the first back-off
    after it, s — None: never detected —, back-offs): the obstacle is the K-th of the
    unmapped file (the world bed's feature ``n_mapped + K``)."""
    first: dict[int, float] = {}
    contacts: dict[int, int] = {}
    for e in events:
        if e["event"] == "collision" and e.get("unmapped"):
            k = e["feature"] - n_mapped
            first.setdefault(k, e["t_s"])
            contacts[k] = contacts.get(k, 0) + 1
    backoffs = [t for (t, s, _), prev in zip(states, [None, *states], strict=False)
                if s == "backing" and (prev is None or prev[1] != "backing")]
    latency: dict[int, float | None] = {}
    for k, t0 in first.items():
        after = [t for t in backoffs if t >= t0 - 0.05]
        latency[k] = round(after[0] - t0, 3) if after else None
    return contacts, latency, len(backoffs)


def run_figures(out: Path, unmapped_file: Path) -> dict[str, Any]:
    """Every figure of one finished demo folder; see the module docstring."""
    from raptor.capture.reader import read_capture
    from raptor.mission.obstacles import ObstacleStore
    from raptor.sim import report as rep

    report = json.loads((out / "report.json").read_text())
    plan_doc = json.loads((out / "plan.json").read_text())
    bed = (bed_from_json(plan_doc["bed_file"], "bed_file") if "bed_file" in plan_doc
           else load_bed(report["ceiling_bed"]["name"]))
    working = ObstacleStore(out / "sim" / "state", bed, fsync=False).working_bed()
    states = rep.mission_states(read_capture(out / "sim" / "captures"))
    events = rep.truth_events(out / "sim" / "truth.jsonl")
    n_mapped = len(bed.features)
    unmapped = json.loads(unmapped_file.read_text())["features"]
    contacts, latency, detections = contacts_and_latency(states, events, n_mapped)
    n, unseen, cell_m2 = unseeable_cells(plan_doc, bed, working)
    seen = report["ceiling_bed"]["visible_coverage_executed"]
    return {
        "dir": str(out), "mission": report["mission_state"],
        "mission_time_s": report["mission_time_s"], "executed_path_m": report["executed_path_m"],
        "planned_path_m": report.get("planned_path_m"),
        "detections": detections,
        "contacts": {f"{k} ({unmapped[k]['properties']['kind']})": contacts.get(k, 0)
                     for k in range(len(unmapped))},
        "latency_s": {str(k): v for k, v in sorted(latency.items())},
        "falls": report["ceiling_bed"].get("falls"),
        "bed_collisions": report["ceiling_bed"].get("bed_collisions"),
        "longest_push_s": round(longest_push_s(out / "sim" / "truth.jsonl", states), 3),
        "marks": len(working.features) - n_mapped,
        "visible_coverage_executed": seen,
        "visible_coverage_predicted": report["ceiling_bed"].get("visible_coverage_predicted"),
        "unseeable_m2": round(unseen * cell_m2, 4),
        "reachable_coverage": seen * n / (n - unseen) if n > unseen else 1.0,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.faults.unmapped_figures",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="+", type=Path, metavar="DIR", help="raptor demo --out folders")
    p.add_argument("--unmapped", type=Path, default=Path("tests/sim/data/b3-unmapped.json"),
                   metavar="FILE", help="the demo's --unmapped file")
    a = p.parse_args(argv)
    for d in a.dirs:
        if not (d / "report.json").is_file():
            print(f"{d}: no report.json (not a finished raptor demo folder)", file=sys.stderr)
            return 2
    if not a.unmapped.is_file():
        print(f"--unmapped: {a.unmapped}: no such file", file=sys.stderr)
        return 2
    for d in a.dirs:
        print(json.dumps(run_figures(d, a.unmapped)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
