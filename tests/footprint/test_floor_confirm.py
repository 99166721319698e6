"""The default selection's coverage floor holds on the 1 cm raster the beds bench checks, also
for a bed planned on 2 cm."""

import numpy as np

from raptor.bed import load_bed
from raptor.footprint.ceiling import CeilingConfig, Context, build, seed_designs


def test_a_plan_selected_at_the_coverage_floor_is_confirmed_on_the_1_cm_raster():
    from raptor.footprint.ceiling import (
        COVERAGE_FLOOR,
        _confirm_floor,
        missed_m2,
        select_default,
    )
    ctx = Context(load_bed("b2-duct-8x6"), CeilingConfig())       # planned on 2 cm
    assert ctx.grid.resolution_m > 0.01
    # B2's selected design of 2026-12-18 (99.92 % at 1 cm) after a poor seed design
    good = [-0.14798, -0.099939, 0.751493, 0.687, 0.531894, 0.0, 0.0, 0.02, 0.013617,
            -0.298823, -0.296764, 1.426495, 0.0194, -2.759641, 1.5, 1.0]
    # a seed design that sees less than the floor (99.07 % on 2026-12-18, after the pocket
    # scans grew; the first seed design saw 99.82 % by then)
    X = np.array([seed_designs(ctx, 3)[2], good])
    # member 0 claims 99.6 % and is the quickest; what it really sees is less
    true0 = missed_m2(build(X[0], ctx).plan, ctx, X[0][:4]) / ctx.visible_m2
    assert true0 > 1.0 - COVERAGE_FLOOR
    F = np.array([[0.004 * ctx.visible_m2, 80.0, 500.0, 3000.0],
                  [0.003 * ctx.visible_m2, 90.0, 600.0, 3500.0]])
    i = _confirm_floor(X, F, ctx, select_default(F, ctx.visible_m2), select_default)
    assert i == 1
    assert 1.0 - F[0, 0] / ctx.visible_m2 < COVERAGE_FLOOR     # corrected to what it sees
