"""The demo report's ceiling figures (issue 15 §3, §5): what a run on a bed file achieved.

Measured on the simulator's ground truth, against the *mapped* bed (what the planner and the
robot were given):

* visible-target coverage of the executed run: the plan's camera footprint swept along the
  ground-truth poses (hull of the footprint at consecutive poses, as
  :func:`raptor.sim.report.trajectory_coverage`) on the ceiling planner's own raster of the
  visible target (:class:`raptor.footprint.ceiling.Context`), so it compares with the plan's
  predicted ``ceiling.coverage_visible`` cell for cell;
* the minimum body clearance: the exact distance (:func:`raptor.geofence.clearance_at`) of the
  body rectangle at every ground-truth pose to the outline and the mapped features;
* bed collisions (contacts with the mapped bed), falls, and contacts per unmapped obstacle from
  the truth log's events;
* energy per metre of row and per radian of turn from the runtime's meter (its ``energy``).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from raptor.bed import Bed
from raptor.sim.report import Trajectory, _decimate


def visible_coverage(traj: Trajectory, plan_doc: dict[str, Any], bed: Bed) -> float:
    """Share of the bed's visible target the footprint swept along ``traj`` saw."""
    from raptor.footprint.camera import CameraModel, footprint_robot
    from raptor.footprint.ceiling import CeilingConfig, Context
    from raptor.footprint.coverage_raster import rasterise_convex
    from raptor.footprint.sweep import convex_hull, place

    cam_doc = plan_doc.get("camera", {})
    camera = CameraModel(**{k: cam_doc[k] for k in ("height_m", "fov_rad") if k in cam_doc})
    ctx = Context(bed, CeilingConfig(camera=camera))
    if not ctx.mask.any():
        return 1.0
    d = plan_doc["design"]
    footprint = footprint_robot(camera, (d["x_m"], d["y_m"], d["alpha_rad"], d["beta_rad"]))
    if len(traj) == 0 or len(footprint) == 0:
        return 0.0
    poses = _decimate(traj.poses(), ctx.grid.resolution_m, 0.02)
    placed = place(footprint, poses) - np.array(ctx.origin)
    hulls = [convex_hull(np.vstack([placed[i], placed[i + 1]]))[None]
             for i in range(len(placed) - 1)]
    seen = rasterise_convex(ctx.grid, hulls or [placed[:1]])
    return float((ctx.mask & seen).sum() / ctx.mask.sum())


def min_clearance_m(traj: Trajectory, bed: Bed) -> tuple[float, str]:
    """(the smallest clearance of the body over the poses, the part it was nearest to)."""
    from raptor.geofence import clearance_at
    from raptor.plan import Pose2D

    best, part = float("inf"), ""
    for x, y, yaw in _decimate(traj.poses(), 0.005, 0.01):
        d, label = clearance_at(Pose2D(float(x), float(y), float(yaw)), bed)
        if d < best:
            best, part = d, label
    return best, part


def event_counts(events: list[dict[str, Any]], n_mapped: int) -> dict[str, Any]:
    """Bed collisions (contacts with the mapped bed), falls, and contacts per unmapped
    obstacle (``"unmapped feature K"``: the K-th body of the unmapped file; ``"step K"``)."""
    contacts = [e for e in events if e["event"] == "collision"]
    per: Counter[str] = Counter()
    for e in contacts:
        if e.get("unmapped"):
            k = e["feature"] if e.get("kind") == "step" else e["feature"] - n_mapped
            per[f"{'step' if e.get('kind') == 'step' else 'unmapped feature'} {k}"] += 1
    return {"bed_collisions": sum(not e.get("unmapped") for e in contacts),
            "falls": sum(e["event"] == "fall" for e in events),
            "unmapped_contacts": dict(sorted(per.items()))}


def bed_figures(plan_doc: dict[str, Any], driven: Trajectory, bed: Bed,
                events: list[dict[str, Any]], energy: dict[str, Any] | None,
                truth_energy_j: float | None, mission_time_s: float | None) -> dict[str, Any]:
    """The report's ``bed`` section (see the module docstring)."""
    predicted = plan_doc.get("predicted") or {}
    ceiling = plan_doc.get("ceiling") or {}
    clearance, nearest = min_clearance_m(driven, bed)
    energy = energy or {}
    x0, y0, x1, y1 = bed.outline.bounds
    return {
        "name": bed.name,
        "target_is_rectangle": abs(bed.target.area - (x1 - x0) * (y1 - y0)) < 1e-6,
        "visible_coverage_executed": visible_coverage(driven, plan_doc, bed),
        "visible_coverage_predicted": ceiling.get("coverage_visible"),
        "min_clearance_m": clearance, "min_clearance_part": nearest,
        **event_counts(events, len(bed.features)),
        "time_s_predicted": predicted.get("time_s"), "time_s_measured": mission_time_s,
        "energy_j_predicted": predicted.get("energy_j"),
        "energy_j_measured": energy.get("mission_j"),
        "energy_j_battery_truth": truth_energy_j,
        "energy_by_role_j_measured": energy.get("by_role_j"),
        "energy_by_role_j_predicted": {r: v.get("energy_j") for r, v in
                                       (predicted.get("by_role") or {}).items()},
        "row_j_per_m": energy.get("row_j_per_m"),
        "turn_j_per_rad": energy.get("turn_j_per_rad"),
    }


def truth_energy_j(path: str, t0_s: float, t1_s: float) -> float | None:
    """Energy the simulated battery delivered between loop times ``t0_s`` and ``t1_s``."""
    import json

    first = last = None
    with open(path) as f:
        for line in f:
            try:
                d = json.loads(line)
                t, e = d["t_s"], d["energy_j"]
            except (json.JSONDecodeError, KeyError):
                continue
            if t0_s <= t <= t1_s:
                first = e if first is None else first
                last = e
    return None if first is None or last is None else float(last - first)
