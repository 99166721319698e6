"""Real-ceiling planning on the shipped benchmark beds B0–B4, against a baseline and bounds.

For every bed: the ceiling planner (:func:`raptor.footprint.ceiling.plan_bed`, default budget,
seed 1, two workers) and the **baseline** — Fields2Cover-style centred swaths of the paper's
0.488 m width on the same cells and sweep direction, no scans, measured with the camera as the
paper mounts it (:mod:`raptor.footprint.baseline`). Both are measured the same way:

* coverage of the *visible* target by the 1 cm raster (the plan was made at the bed's planning
  resolution: 1 cm up to 20 m², 2 cm above) and by exact polygons; the unseeable area apart;
* path, mission time and energy (the time/energy model the planner uses);
* the strip reference A_visible / w and the lower bounds (tube, mixed, time and energy LP) for
  the selected footprint, and the plan's ratio to each;
* body clearance with exact polygons on every placement (start, rows, turns, connectors),
  violations at the clearance and with the ±2 cm tracking margin;
* planning wall and CPU time.

Then the rectangles 2 × 2, 3 × 2 and 4 × 2 (``--bed LxB``): the default plan's coverage and
mission time against the paper's Table 3 missions (68.37, 82.24, 117.28 s).

B4 (a 20 × 12 m office, 196 rods) is planned with its large-bed budget (pop 16 × 8 generations,
36 seeds screened; ``ceiling.default_budget``) against the 10-minute target; ``RAPTOR_BENCH_B4=0``
leaves it out. ``--quick`` halves the budgets.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace

from raptor.bed import Bed, load_bed, rectangle
from raptor.footprint.baseline import PAPER_MOUNT, build_baseline
from raptor.footprint.ceiling import CeilingConfig, Context, default_budget, missed_m2, plan_bed
from raptor.footprint.verify import verify
from raptor.plan import Straight
from tools.bench import Result

BEDS = ("b0-paper-4x2", "b1-rods-4x2", "b2-duct-8x6", "b3-l-shape", "b4-office-20x12")
TABLE3_S = {(2.0, 2.0): 68.37, (3.0, 2.0): 82.24, (4.0, 2.0): 117.28}
CHECK_RESOLUTION_M = 0.01


def _bed(name: str, bed: Bed, quick: bool) -> list[Result]:
    cfg = CeilingConfig()
    pop, gens = default_budget(bed)
    if quick:
        pop, gens = max(16, pop // 2), max(4, gens // 2)
    res = plan_bed(bed, cfg, pop=pop, gens=gens, seed=1, workers=2)
    f = res.figures
    big = bed.outline.area > 100.0
    step = math.radians(1.0 if big else 0.25)
    design = res.designs[res.selected]
    check = Context(bed, replace(cfg, resolution_m=CHECK_RESOLUTION_M))
    cov = 1.0 - missed_m2(res.plan, check, design[:4]) / check.visible_m2
    ver = verify(res.plan, bed, res.visible.visible, cfg.camera, design[:4], cfg.body,
                 cfg.clearance_m, cfg.tracking_m, step)
    base = build_baseline(check, float(design[4]), float(design[5]))
    bcov = 1.0 - missed_m2(base.plan, check, PAPER_MOUNT) / check.visible_m2
    bver = verify(base.plan, bed, res.visible.visible, cfg.camera, PAPER_MOUNT, cfg.body,
                  cfg.clearance_m, cfg.tracking_m, step)
    bd = f["bounds"]
    target_cov = 0.99 if name.startswith("b4") else 0.995
    tag = name.split("-")[0].upper()
    base_name = "centred swaths"
    wall_target = 600.0 if name.startswith("b4") else 60.0

    def r(metric, value, unit, baseline="", bval=None, target="", ok=None):
        return Result("beds", f"{tag} {metric}", value, unit, baseline, bval, target, ok)

    legs = _legs(res)
    out = [
        r("visible coverage, raster 1 cm", 100 * cov, "%", base_name, 100 * bcov,
          f">= {100 * target_cov:g} % and > baseline", cov >= target_cov and cov > bcov),
        r("visible coverage, exact", 100 * ver.coverage_exact, "%", base_name,
          100 * bver.coverage_exact),
        r("unseeable target", f["unseeable_m2"], "m2", "target", f["target_m2"]),
        r("path", res.plan.path_length_m, "m", base_name, base.plan.path_length_m),
        r("mission time", f["time_s"], "s", base_name, base.time_s, "< baseline",
          f["time_s"] < base.time_s),
        r("energy", f["energy_j"], "J", base_name, base.energy_j),
        r("path / strip reference", res.plan.path_length_m, "m", "A_visible / w",
          bd["strip_reference_m"], "<= 1.15" if not name.startswith("b0") else "",
          None if name.startswith("b0") else
          res.plan.path_length_m <= 1.15 * bd["strip_reference_m"]),
        r("path in rows / transitions", legs["row"], "m", "transitions", legs["transition"]),
        r("path in bypasses + pocket scans / connectors", legs["bypass"], "m", "connectors",
          legs["connector"]),
        r("path / tube bound", res.plan.path_length_m, "m", "tube LB", bd["tube_path_m"]),
        r("path / mixed bound", res.plan.path_length_m, "m", "mixed LB (no turns)",
          bd["mixed_path_m"]),
        r("time / LP bound", f["time_s"], "s", "time LB", bd["time_lower_bound_s"]),
        r("energy / LP bound", f["energy_j"], "J", "energy LB", bd["energy_lower_bound_j"]),
        r("min body clearance", ver.min_clearance_m, "m", base_name, bver.min_clearance_m,
          f">= {cfg.clearance_m}", ver.min_clearance_m >= cfg.clearance_m - 1e-9),
        r("min clearance under +-2 cm tracking", ver.min_clearance_tracking_m, "m"),
        r("body violations (clearance / +tracking)",
          ver.violations + ver.violations_tracking, "", base_name,
          bver.violations + bver.violations_tracking, "0",
          ver.violations + ver.violations_tracking == 0),
        r("cells / sweep angle", f["cells"], "", "sweep deg", math.degrees(f["sweep_rad"])),
        r("planning wall", res.wall_s, "s", f"pop {pop} x {gens} gens", None,
          f"<= {wall_target:g}", res.wall_s <= wall_target),
        r("planning CPU", res.cpu_s, "s"),
    ]
    return out


def _legs(res) -> dict[str, float]:
    """Path by role: rows, transitions, bypasses (connectors inside a cell: round a rod, and
    the detours to pocket scans) and connectors between cells and to and from the hatches."""
    out = {"row": 0.0, "transition": 0.0, "bypass": 0.0, "connector": 0.0}
    for m, role, cell in zip(res.plan.motions, res.roles, res.cells, strict=True):
        if not isinstance(m, Straight):
            continue
        key = role.value if role.value in ("row", "transition") else (
            "bypass" if cell is not None else "connector")
        out[key] += math.dist(m.from_m, m.to_m)
    return out


def _rectangles(quick: bool) -> list[Result]:
    out = []
    for (length, width), paper_s in TABLE3_S.items():
        bed = rectangle(length, width)
        pop, gens = default_budget(bed)
        if quick:
            pop, gens = max(16, pop // 2), max(4, gens // 2)
        res = plan_bed(bed, CeilingConfig(), pop=pop, gens=gens, seed=1, workers=2)
        f = res.figures
        tag = f"{length:g}x{width:g}"
        out.append(Result("beds", f"{tag} default plan: true coverage", 100 * f["coverage_visible"],
                          "%", "", None, ">= 99.5", f["coverage_visible"] >= 0.995))
        out.append(Result("beds", f"{tag} default plan: mission time", f["time_s"], "s",
                          "paper Table 3", paper_s, "< paper", f["time_s"] < paper_s))
    return out


def run(quick: bool) -> list[Result]:
    out: list[Result] = []
    for name in BEDS:
        if name.startswith("b4") and os.environ.get("RAPTOR_BENCH_B4") == "0":
            continue
        out += _bed(name, load_bed(name), quick)
    out += _rectangles(quick)
    return out
