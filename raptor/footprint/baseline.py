"""The baseline a ceiling plan is measured against: Fields2Cover-style centred swaths.

Boustrophedon rows of a footprint *assumed* centred on the robot and as wide as the paper's
footprint band (0.488 m), laid on the same cells and sweep direction as the plan it is compared
with: rows centred in equal swaths from wall to wall, run to the ends of the turning space, no
scans, the same order and connectors. Its coverage is then measured the honest way: with the
camera really mounted as in the paper (X* = (−0.1499, −0.0999, 0.0002, 0.685)) and Raptor's true
coverage, so the table shows what a planner that trusts a centred symmetric swath gets.
"""

from __future__ import annotations

import numpy as np

from raptor.footprint.ceiling import Built, Context, build

PAPER_MOUNT = (-0.1499, -0.0999, 0.0002, 0.685)
PAPER_WIDTH_M = 0.488


def baseline_design(ctx: Context, sweep_seed: float, sweep_offset_rad: float) -> np.ndarray:
    """The baseline's design vector: the paper's mount, no overlaps, ends or scans."""
    return np.array([*PAPER_MOUNT, sweep_seed, sweep_offset_rad, 0.0, 0.0, 0.0, 0.0, 0.0,
                     0.0, 0.0, 0.0, 0.0, 0.0])


def build_baseline(ctx: Context, sweep_seed: float, sweep_offset_rad: float) -> Built:
    half = PAPER_WIDTH_M / 2
    return build(baseline_design(ctx, sweep_seed, sweep_offset_rad), ctx,
                 band=(-half, half, 0.0), meta={"model": "baseline-centred-swaths"})
