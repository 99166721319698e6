"""What a ceiling plan misses, grouped by the nearest bed feature: ``python -m tools.missed_ceiling
BED PLAN.json|seed:K [--no-pockets]`` rebuilds the plan of the design ``PLAN.json`` carries
(its ``zigzag.search``, as ``raptor plan --out`` writes it; ``seed:K``: the K-th seed design)
with today's code, takes the raster difference of its nominal coverage against the
visible-target mask (the planner's raster, 2 cm on a large bed) and prints, per group (each
light fitting, hatch and obstacle, the rods, the walls; "open panel" farther than
:data:`NEAR_M` from all of them), the missed area in m² and in percentage points of the
visible target, with the largest pockets. ``--no-pockets`` builds the same design without
pocket scans. The figures behind docs/coverage.md's account of B4's missed area."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace

import numpy as np
import shapely
from scipy import ndimage

from raptor.bed import FeatureKind, load_bed
from raptor.footprint import ceiling

#: a missed cell farther than this from every feature and wall is "open panel" (between rows)
NEAR_M = 0.45


def groups(bed, xy: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Per point the index of its group in the returned names: the nearest of each keep-out,
    hatch, obstacle and void by name, "rods", "walls" (the outline), or "open panel"."""
    names: list[str] = []
    geoms = []
    for i, f in enumerate(bed.features):
        if f.kind is FeatureKind.ROD:
            continue
        names.append(f"{f.kind.value} {f.name or i}")
        geoms.append(f.footprint)
    rods = [f.footprint for f in bed.features if f.kind is FeatureKind.ROD]
    if rods:
        names.append("rods")
        geoms.append(shapely.unary_union(rods))
    names.append("walls")
    geoms.append(bed.outline.boundary)
    pts = shapely.points(xy)
    for geom in geoms:
        shapely.prepare(geom)
    d = np.stack([shapely.distance(geom, pts) for geom in geoms], axis=1)
    g = np.argmin(d, axis=1)
    g[d[np.arange(len(g)), g] > NEAR_M] = len(names)
    return g, [*names, "open panel"]


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print("usage: python -m tools.missed_ceiling BED PLAN.json [--no-pockets]",
              file=sys.stderr)
        return 2
    bed = load_bed(argv[0])
    cfg = ceiling.CeilingConfig()
    if "--no-pockets" in argv:
        cfg = replace(cfg, pocket_min_m2=0.0)
    t0 = time.perf_counter()
    ctx = ceiling.Context(bed, cfg)
    if argv[1].startswith("seed:"):
        k = int(argv[1][5:])
        design = ceiling.seed_designs(ctx, k + 1)[k]
    else:
        with open(argv[1]) as fh:
            doc = json.load(fh)
        design = np.array([doc["zigzag"]["search"][k] for k in ceiling.VARIABLES])
    b = ceiling.build(design, ctx)
    seen = ceiling.coverage_mask(b.plan, ctx, design)
    missed = ctx.mask & ~seen
    iy, ix = np.nonzero(missed)
    xy = np.column_stack([ctx.origin[0] + (ix + 0.5) * ctx.grid.dx,
                          ctx.origin[1] + (iy + 0.5) * ctx.grid.dy])
    g, names = groups(bed, xy)
    total = float(missed.sum()) * ctx.cell_m2
    scans = sum(len(v) for at in b.pockets.values() for v in at.values())
    print(f"{bed.name}: visible {ctx.visible_m2:.2f} m2, missed {total:.3f} m2 "
          f"({100 * total / ctx.visible_m2:.2f} points), path {b.plan.path_length_m:.1f} m, "
          f"time {b.time_s:.0f} s, {scans} pocket scans ({time.perf_counter() - t0:.0f} s)")
    area = np.bincount(g, minlength=len(names)) * ctx.cell_m2
    for k in np.argsort(-area):
        if area[k] <= 0:
            continue
        print(f"  {names[k]:28s} {area[k]:7.3f} m2  {100 * area[k] / ctx.visible_m2:5.2f} points")
    lab, n = ndimage.label(missed)
    sizes = np.bincount(lab.ravel())[1:] * ctx.cell_m2
    print(f"  {n} pockets; the largest:")
    for k in np.argsort(-sizes)[:15]:
        yy, xx = np.nonzero(lab == k + 1)
        cx = ctx.origin[0] + (xx.mean() + 0.5) * ctx.grid.dx
        cy = ctx.origin[1] + (yy.mean() + 0.5) * ctx.grid.dy
        print(f"    {sizes[k]:6.3f} m2 at ({cx:5.2f}, {cy:5.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
