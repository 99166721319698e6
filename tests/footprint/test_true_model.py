"""The true model: plans built from design vectors, their safety, and the optimiser."""

import itertools
import math

import numpy as np
import pytest

from raptor.errors import PlanError
from raptor.footprint.camera import CameraModel
from raptor.footprint.sweep import RobotBody, body_violations, offset_rows, plan_moves
from raptor.footprint.true_model import (
    VARIABLES,
    TrueConfig,
    bounds,
    build_plan,
    evaluate_plan_coverage,
    objectives,
    optimise_true,
    tracking_robustness,
)
from raptor.plan import Rotate, Straight, plan_from_json

CFG = TrueConfig()
PAPER_PATH_4X2_M = 15.0893
GOOD = np.array([-0.139, -0.099, 0.876, 0.686, 4, 0.017, 0.022, -0.259, -0.224,
                 1.304, 0.481, -2.721, 2.203, 1.0])


def _random_designs(cfg: TrueConfig, n: int, seed: int) -> np.ndarray:
    lo, hi = bounds(cfg)
    return lo + np.random.default_rng(seed).random((n, len(lo))) * (hi - lo)


@pytest.mark.parametrize("cfg", [CFG, TrueConfig(length_m=2.0, width_m=2.0),
                                 TrueConfig(length_m=3.0, width_m=1.2,
                                            body=RobotBody(0.45, 0.40, 0.2))])
def test_body_stays_inside_the_bed_at_every_pose(cfg):
    for v in _random_designs(cfg, 150, seed=3):
        plan = build_plan(v, cfg)
        assert body_violations(plan, cfg.body, margin_m=cfg.clearance_m - 1e-9) == [], v


def test_rows_are_numbered_alternate_and_return_rows_have_the_right_length():
    plan = build_plan(GOOD, CFG)
    rows = [m for m in plan.motions if isinstance(m, Straight) and m.row is not None]
    assert [m.row for m in rows] == [0, 1, 2, 3]
    assert plan.n_rows == 4
    headings = [m.heading_rad for m in rows]
    for a, b in itertools.pairwise(headings):
        assert abs(math.cos(a - b) + 1.0) < 1e-9        # alternating directions
    lengths = {round(m.length_m, 9) for m in rows}
    assert len(lengths) == 1                             # every row, return rows included
    x_ends = sorted({round(x, 9) for m in rows for x in (m.from_m[0], m.to_m[0])})
    assert len(x_ends) == 2 and x_ends[0] > 0 and x_ends[1] < CFG.length_m


def test_plan_is_valid_json_and_round_trips():
    plan = build_plan(GOOD, CFG)
    again = plan_from_json(plan.to_json())
    assert again.motions == plan.motions
    assert again.meta["zigzag"]["n_rows"] == 4


def test_every_motion_chains_from_the_last():
    for v in _random_designs(CFG, 40, seed=5):
        plan = build_plan(v, CFG)
        here = (plan.start.x_m, plan.start.y_m)
        for m in plan.motions:
            start = m.at_m if isinstance(m, Rotate) else m.from_m
            assert math.dist(here, start) < 1e-9
            here = m.at_m if isinstance(m, Rotate) else m.to_m
        # no implicit turns: the plan says every rotation it needs
        heading = plan.start.yaw_rad
        for mv in plan_moves(plan):
            if mv.kind == "translate":
                assert math.isclose(math.cos(mv.start.yaw_rad - heading), 1.0)
            heading = mv.end.yaw_rad


def test_objectives_are_the_plans_figures():
    cfg = TrueConfig(robust=False)
    area, path = objectives(GOOD, cfg)
    plan = build_plan(GOOD, cfg)
    assert path == pytest.approx(plan.path_length_m)
    cov = evaluate_plan_coverage(plan, cfg.camera, GOOD[:4], resolution_m=cfg.resolution_m)
    assert area == pytest.approx(cov.area_missed_m2, abs=1e-9)
    robust_area, _ = objectives(GOOD, TrueConfig(robust=True))
    assert robust_area >= area


def test_a_true_model_plan_beats_the_target_and_tolerates_tracking_error():
    plan = build_plan(GOOD, CFG)
    cov = evaluate_plan_coverage(plan, CameraModel(), GOOD[:4])
    assert plan.path_length_m <= PAPER_PATH_4X2_M
    assert cov.coverage_fraction >= 0.995
    rb = tracking_robustness(plan, CameraModel(), GOOD[:4], draws=20, seed=2)
    assert rb.draws == 20 and rb.min <= rb.mean <= 1.0
    assert rb.min >= 0.99


def test_tracking_error_hurts_a_plan_without_overlap():
    # the paper's row spacing at a narrow view leaves no overlap: offsets open gaps
    v = GOOD.copy()
    v[5:7] = -0.05                 # bands stop short of the walls
    plan = build_plan(v, CFG)
    rb = tracking_robustness(plan, CameraModel(), v[:4], draws=10, seed=1)
    assert rb.nominal < 0.99


def test_variables_and_bounds_line_up():
    lo, hi = bounds(CFG)
    assert len(lo) == len(hi) == len(VARIABLES)
    assert (lo <= hi).all()
    assert tuple(zip(lo[:4], hi[:4], strict=True)) == CFG.mount_bounds


def test_same_seed_same_front():
    cfg = TrueConfig(resolution_m=0.04, robust=False)
    a = optimise_true(cfg, pop=12, gens=3, seed=7, workers=1)
    b = optimise_true(cfg, pop=12, gens=3, seed=7, workers=1)
    assert np.array_equal(a.designs, b.designs)
    assert np.array_equal(a.objectives, b.objectives)
    i = a.select_max_coverage(max_path_m=float(a.objectives[:, 1].max()))
    assert a.plan(i).n_rows >= 1


@pytest.mark.slow
def test_optimiser_reaches_the_coverage_target_on_4x2():
    seen = []
    front = optimise_true(CFG, pop=60, gens=25, seed=1, workers=2,
                          progress=lambda g, n: seen.append((g, n)))
    assert seen[-1] == (25, 25)
    i = front.select_max_coverage(max_path_m=PAPER_PATH_4X2_M)
    plan = front.plan(i)
    assert plan.path_length_m <= PAPER_PATH_4X2_M
    assert body_violations(plan, CFG.body) == []
    cov = evaluate_plan_coverage(plan, CFG.camera, front.designs[i][:4])
    assert cov.coverage_fraction >= 0.995


def test_built_in_row_offsets_match_the_generic_ones():
    plan = build_plan(GOOD, CFG)
    off = [0.02, -0.01, 0.015, -0.02]
    fast = build_plan(GOOD, CFG, row_offsets_m=off)
    generic = offset_rows(plan, dict(enumerate(off)))
    assert (fast.start.x_m, fast.start.y_m, fast.start.yaw_rad) == pytest.approx(
        (generic.start.x_m, generic.start.y_m, generic.start.yaw_rad))
    for a, b in zip(fast.motions, generic.motions, strict=True):
        assert type(a) is type(b)
        ja, jb = a.to_json(), b.to_json()
        for key in ("from_m", "to_m", "at_m", "heading_rad"):
            if key in ja:
                assert ja[key] == pytest.approx(jb[key])


def test_a_bed_too_small_to_turn_in_is_refused():
    with pytest.raises(PlanError, match="too small"):
        build_plan(GOOD, TrueConfig(length_m=0.5, width_m=2.0))


def test_max_coverage_selection_respects_the_path_limit():
    cfg = TrueConfig(resolution_m=0.04, robust=False)
    front = optimise_true(cfg, pop=12, gens=2, seed=3, workers=1)
    limit = float(np.median(front.objectives[:, 1]))
    i = front.select_max_coverage(limit)
    ok = front.objectives[:, 1] <= limit + 1e-9
    assert front.objectives[i, 1] <= limit + 1e-9
    assert front.objectives[i, 0] == front.objectives[ok, 0].min()
    with pytest.raises(ValueError, match="no front member"):
        front.select_max_coverage(0.0)


@pytest.mark.parametrize("kw", [{"resolution_m": 0.0}, {"tracking_m": -0.01},
                                {"mount_bounds": ((0.1, -0.1), (0, 0), (0, 0), (0, 0))},
                                {"robust_from_fraction": 1.5}])
def test_bad_config_names_the_field(kw):
    with pytest.raises(ValueError, match=f"TrueConfig.{next(iter(kw))}"):
        TrueConfig(**kw)
