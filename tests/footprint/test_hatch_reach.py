"""A mission starts and ends anywhere within reach of a hatch, not only at the turning pose
nearest to it: the connectors to and from the hatch end where they come within reach."""

import numpy as np
import shapely

from raptor.bed import HATCH_REACH_M, load_bed
from raptor.footprint.ceiling import CeilingConfig, Context, build, seed_designs
from raptor.footprint.verify import body_geometry
from raptor.geofence import check_plan
from raptor.plan import MotionRole, Straight

CFG = CeilingConfig(pocket_min_m2=0.0)


def _ends(plan):
    last = plan.motions[-1]
    end = last.to_m if isinstance(last, Straight) else last.at_m
    return shapely.Point(plan.start.x_m, plan.start.y_m), shapely.Point(end)


def _hatch_legs(plan) -> float:
    """Length of the connectors before the first row and after the last."""
    kinds = [isinstance(m, Straight) and m.role is MotionRole.ROW for m in plan.motions]
    first, last = kinds.index(True), len(kinds) - 1 - kinds[::-1].index(True)
    legs = [m for i, m in enumerate(plan.motions) if isinstance(m, Straight)
            and (i < first or i > last)]
    return sum(float(np.hypot(*np.subtract(m.to_m, m.from_m))) for m in legs)


def test_b3_starts_and_ends_within_reach_of_its_hatch_and_drives_less_to_it():
    ctx = Context(load_bed("b3-l-shape"), CFG)
    (hatch,) = ctx.bed.hatches
    geo = body_geometry(CFG.body)
    ctx_near = Context(ctx.bed, CFG)        # the mission held to the nearest turning pose
    ctx_near.hatch_reach = shapely.Point(ctx.hatch_points[0]).buffer(1e-4)
    ctx_near.reach_saving = np.zeros(1)
    saved = []
    for d in seed_designs(ctx, 4):
        b = build(d, ctx)
        start, end = _ends(b.plan)
        for p in (start, end):
            assert p.distance(hatch.footprint) <= HATCH_REACH_M
            assert shapely.covers(ctx.cs.turn.buffer(1e-6), p)
        assert check_plan(b.plan, ctx.bed, geo, CFG.clearance_m, margin_m=CFG.tracking_m) == []
        near = build(d, ctx_near, tour=b.tour).plan
        saved.append(_hatch_legs(near) - _hatch_legs(b.plan))
    # never longer; the first design (rows along x) drives 0.95 m less to and from the hatch
    assert min(saved) >= -1e-9
    assert saved[0] > 0.8

