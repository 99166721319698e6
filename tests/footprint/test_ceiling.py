"""The ceiling planner: plans that are safe on the shipped beds, the rectangle shorthand, and
an end-to-end plan of B1 within a CI budget."""

import math

import numpy as np
import pytest
import shapely

from raptor.bed import HATCH_REACH_M, load_bed, rectangle
from raptor.footprint.baseline import build_baseline
from raptor.footprint.ceiling import (
    CeilingConfig,
    Context,
    build,
    missed_m2,
    objectives,
    plan_bed,
    seed_designs,
)
from raptor.footprint.verify import body_geometry, verify
from raptor.geofence import check_plan
from raptor.plan import Straight

CFG = CeilingConfig()


@pytest.fixture(scope="module")
def contexts():
    return {name: Context(load_bed(name), CFG)
            for name in ("b0-paper-4x2", "b1-rods-4x2", "b2-duct-8x6", "b3-l-shape")}


def test_the_rectangle_shorthand_plans_exactly_like_its_bed_file(contexts):
    box_ctx = Context(rectangle(4.0, 2.0), CFG)
    for d in seed_designs(box_ctx, 6):
        a = build(d, box_ctx).plan
        b = build(d, contexts["b0-paper-4x2"]).plan
        assert a.motions == b.motions and a.start == b.start


@pytest.mark.parametrize("name", ["b1-rods-4x2", "b2-duct-8x6", "b3-l-shape"])
def test_seed_plans_keep_the_clearance_also_when_driven_off_by_the_tracking_margin(
        contexts, name):
    ctx = contexts[name]
    geo = body_geometry(CFG.body)
    for d in seed_designs(ctx, 6)[::2]:
        plan = build(d, ctx).plan
        assert check_plan(plan, ctx.bed, geo, CFG.clearance_m) == []
        assert check_plan(plan, ctx.bed, geo, CFG.clearance_m, margin_m=CFG.tracking_m) == []


def test_rows_are_numbered_once_and_in_driving_order(contexts):
    ctx = contexts["b2-duct-8x6"]
    plan = build(seed_designs(ctx, 1)[0], ctx).plan
    rows = [m.row for m in plan.motions if isinstance(m, Straight) and m.row is not None]
    assert rows == list(range(len(rows)))
    assert plan.n_rows == len(rows) > 8


def test_a_bed_with_a_hatch_starts_and_ends_beside_it(contexts):
    ctx = contexts["b3-l-shape"]
    (hatch,) = ctx.bed.hatches
    plan = build(seed_designs(ctx, 1)[0], ctx).plan
    start = shapely.Point(plan.start.x_m, plan.start.y_m)
    last = plan.motions[-1]
    end = shapely.Point(last.to_m if isinstance(last, Straight) else last.at_m)
    assert start.distance(hatch.footprint) <= HATCH_REACH_M
    assert end.distance(hatch.footprint) <= HATCH_REACH_M


def test_a_row_through_the_rods_gets_a_bypass_the_objectives_pay_for(contexts):
    ctx = contexts["b1-rods-4x2"]
    d = seed_designs(ctx, 1)[0].copy()
    d[6] = 0.05
    plan = build(d, ctx).plan
    through = [m for m in plan.motions if isinstance(m, Straight) and m.row is not None
               and abs(m.from_m[1] - 1.0) < 0.22]
    with_rods = build(d, ctx)
    empty = build(d, contexts["b0-paper-4x2"])
    if through:
        assert with_rods.time_s > empty.time_s
    assert objectives(d, ctx)[2] == pytest.approx(with_rods.time_s)


def test_the_baseline_is_safe_and_sees_less_than_a_designed_plan(contexts):
    ctx = contexts["b0-paper-4x2"]
    base = build_baseline(ctx, 0.5, 0.0)
    assert check_plan(base.plan, ctx.bed, body_geometry(CFG.body), CFG.clearance_m) == []
    from raptor.footprint.baseline import PAPER_MOUNT
    assert missed_m2(base.plan, ctx, PAPER_MOUNT) > 0.5


def test_end_to_end_plan_of_b1():
    # how long it takes is the beds bench's business (`python -m tools.bench --only beds`)
    res = plan_bed(load_bed("b1-rods-4x2"), CFG, pop=16, gens=4, seed=1, workers=2)
    f = res.figures
    assert f["coverage_visible"] > 0.95
    assert f["unseeable_m2"] == pytest.approx(0.0, abs=1e-6)
    assert res.objectives.shape == (len(res.designs), 4)
    mount = res.designs[res.selected][:4]
    ver = verify(res.plan, res.bed, res.visible.visible, CFG.camera, mount, CFG.body,
                 CFG.clearance_m, CFG.tracking_m, turn_step_rad=math.radians(1.0))
    assert ver.violations == 0 and ver.violations_tracking == 0
    assert ver.min_clearance_m >= CFG.clearance_m - 1e-9
    assert abs(ver.coverage_exact - f["coverage_visible"]) < 0.005
    assert res.plan.meta["model"] == "ceiling"
    assert np.isfinite(f["bounds"]["energy_lower_bound_j"])


def test_the_default_selection_is_the_quickest_plan_near_the_best_coverage():
    from raptor.footprint.ceiling import select_default
    visible = 8.0
    # (missed m², path, time, energy): best 99.99 %, a quick 99.6 %, a quicker 99.2 %
    objs = np.array([[0.0008, 15.0, 120.0, 600.0], [0.032, 14.0, 95.0, 500.0],
                     [0.064, 13.0, 80.0, 450.0]])
    assert select_default(objs, visible) == 1          # within 0.5 pp, never below 99.5 %
    assert select_default(objs[[0, 2]], visible) == 0  # 99.2 % is too far below the best
    low = np.array([[0.08, 10.0, 70.0, 400.0], [0.1, 9.0, 60.0, 350.0]])
    assert select_default(low, visible) == 1           # best 99.0 %: within its 0.5 pp


def test_a_ceiling_plan_survives_its_json_and_the_exact_bed_check(contexts):
    from raptor.geofence import check_fits_bed_exact
    from raptor.plan import plan_from_json
    ctx = contexts["b3-l-shape"]
    plan = build(seed_designs(ctx, 1)[0], ctx).plan
    back = plan_from_json(plan.to_json())
    assert back.motions == plan.motions and back.bed_ref == plan.bed_ref
    assert {m.role.value for m in back.motions} >= {"row", "transition", "connector", "turn"}
    check_fits_bed_exact(back, ctx.bed, clearance_m=CFG.clearance_m, margin_m=CFG.tracking_m)


@pytest.mark.slow
def test_the_office_bed_gets_a_budget_that_fits_ten_minutes():
    from raptor.footprint.ceiling import default_budget, screen_count

    small = Context(load_bed("b3-l-shape"), CFG)
    assert len(seed_designs(small, screen_count(small))) == 15 * len(small.seed_angles())
    bed = load_bed("b4-office-20x12")
    ctx = Context(bed, CFG)
    pop, gens = default_budget(bed)
    screened = len(seed_designs(ctx, screen_count(ctx)))
    # 1.5-4 s per evaluation on one idle core of this machine (was 10-80 s): at most ~200
    assert pop * gens + screened <= 200
    assert screened == 6 * len(ctx.seed_angles())
    f = objectives(seed_designs(ctx, 1)[0], ctx)
    assert f[0] < 0.15 * ctx.visible_m2                 # a plan, not the failure value


def test_the_progress_reports_the_time_of_the_plan_the_selection_picks():
    """The progress line's "in X s" is the selection's own pick (one rule, not two): with a
    rule that takes the slowest member, the last report is the slowest member's time."""
    seen = []

    def slowest(objs, visible_m2):
        return int(np.argmax(objs[:, 2]))

    res = plan_bed(rectangle(3.0, 2.0), CFG, pop=6, gens=1, seed=1, workers=1,
                   progress=seen.append, select=slowest)
    assert len(res.objectives) >= 2 and np.ptp(res.objectives[:, 2]) > 0
    assert seen[-1].best_time_s == res.objectives[res.selected, 2] == res.objectives[:, 2].max()
    default = []
    res = plan_bed(rectangle(3.0, 2.0), CFG, pop=6, gens=1, seed=1, workers=1,
                   progress=default.append)
    assert default[-1].best_time_s == res.objectives[res.selected, 2]
