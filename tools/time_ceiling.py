"""Seconds per ceiling-planner evaluation on a shipped bed: ``python -m tools.time_ceiling
[BED] [N]`` evaluates the first N seed designs (``ceiling.seed_designs``; default B4 and 6) one
after another in this process and prints each one's time and objectives — the first one of each
sweep direction includes its decomposition. The figure behind docs/coverage.md's evaluation
cost; run it on another commit to compare."""

from __future__ import annotations

import sys
import time

from raptor.bed import load_bed
from raptor.footprint import ceiling


def main(argv: list[str]) -> int:
    name = argv[0] if argv else "b4-office-20x12"
    n = int(argv[1]) if len(argv) > 1 else 6
    t0 = time.perf_counter()
    ctx = ceiling.Context(load_bed(name), ceiling.CeilingConfig())
    print(f"{name}: context {time.perf_counter() - t0:.1f} s", flush=True)
    for d in ceiling.seed_designs(ctx, n):
        t = time.perf_counter()
        f = ceiling.objectives(d, ctx)
        cells = len(ctx.decomposition(ceiling.sweep_angle(d, ctx)).cells)
        print(f"{time.perf_counter() - t:6.2f} s  {cells:3d} cells  missed {f[0]:.2f} m2  "
              f"path {f[1]:.1f} m  time {f[2]:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
