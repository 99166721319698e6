"""True coverage: the raster against exact polygons, known geometry, sweeps and body checks."""

import math

import numpy as np
import pytest

from raptor.footprint import paper_model, zigzag_paper
from raptor.footprint.camera import CameraModel, footprint_robot, polygon_area
from raptor.footprint.coverage_polygon import polygon_coverage
from raptor.footprint.coverage_raster import (
    BedGrid,
    covered_cells,
    rasterise_convex,
    sweep_polygons,
)
from raptor.footprint.sweep import (
    RobotBody,
    body_violations,
    offset_rows,
    plan_moves,
    shadow_robot,
    visible_pieces,
)
from raptor.footprint.true_model import TrueConfig, build_plan, evaluate_plan_coverage
from raptor.plan import Plan, Pose2D, Rotate, Straight

CAM = CameraModel()
BED_M2 = 8.0
#: a true-model design vector (yawed, offset camera, close row pairs, scans)
TRUE_DESIGN = np.array([-0.139, -0.099, 0.876, 0.686, 4, 0.017, 0.022, -0.259, -0.224,
                        1.304, 0.481, -2.721, 2.203, 1.0])


def _paper_plan(design):
    return zigzag_paper.build_plan(design, length_m=4.0, width_m=2.0)


CASES = {
    "paper-optimum": (_paper_plan(paper_model.PAPER_DESIGN), paper_model.PAPER_DESIGN),
    "yawed-offset": (_paper_plan((0.08, -0.05, 0.6, 0.55)), (0.08, -0.05, 0.6, 0.55)),
    "centred-low-pitch": (_paper_plan((0.0, -0.1, 0.0, 0.3)), (0.0, -0.1, 0.0, 0.3)),
    "true-model": (build_plan(TRUE_DESIGN, TrueConfig()), tuple(TRUE_DESIGN[:4])),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_raster_and_polygons_agree(name):
    plan, design = CASES[name]
    raster = evaluate_plan_coverage(plan, CAM, design, resolution_m=0.01)
    exact = polygon_coverage(plan, CAM, design)
    assert abs(raster.area_covered_m2 - exact.area_covered_m2) <= 0.005 * BED_M2
    assert raster.area_missed_m2 + raster.area_covered_m2 == pytest.approx(BED_M2)


def test_raster_and_polygons_agree_with_occlusion():
    plan, design = CASES["yawed-offset"]
    body = RobotBody(height_m=0.12)
    raster = evaluate_plan_coverage(plan, CAM, design, occlusion=True, body=body)
    exact = polygon_coverage(plan, CAM, design, occlusion=True, body=body)
    assert 0.05 < exact.coverage_fraction < 0.95
    assert abs(raster.area_covered_m2 - exact.area_covered_m2) <= 0.005 * BED_M2
    free = evaluate_plan_coverage(plan, CAM, design, body=body)
    assert raster.coverage_fraction < free.coverage_fraction


@pytest.mark.parametrize("name", ["paper-optimum", "true-model"])
def test_one_centimetre_against_a_fine_reference(name):
    plan, design = CASES[name]
    coarse = evaluate_plan_coverage(plan, CAM, design, resolution_m=0.01)
    fine = evaluate_plan_coverage(plan, CAM, design, resolution_m=0.0025)
    assert abs(coarse.area_missed_m2 - fine.area_missed_m2) <= 0.005 * BED_M2


def test_paper_plan_covers_far_less_than_its_closed_form_claims():
    plan, design = CASES["paper-optimum"]
    true = evaluate_plan_coverage(plan, CAM, design)
    closed = zigzag_paper.figures(design, length_m=4.0, width_m=2.0)
    assert closed.area_missed_m2 < 0.25
    assert true.area_missed_m2 > 1.5           # ≈ 2.07 m²: the closed form is optimistic


def test_straight_sweep_is_band_times_length_plus_footprint():
    design = (0.0, -0.05, 0.0, 0.5)
    fp = footprint_robot(CAM, design)
    band = np.ptp(fp[:, 1])
    depth = np.ptp(fp[:, 0])
    run = 2.0
    plan = Plan(4.0, 2.0, Pose2D(0.5, 1.0, 0.0), (Straight((0.5, 1.0), (0.5 + run, 1.0), 0),))
    exact = polygon_coverage(plan, CAM, design)
    expected = band * run + polygon_area(fp)
    assert exact.area_covered_m2 == pytest.approx(expected, rel=1e-6)
    raster = evaluate_plan_coverage(plan, CAM, design, resolution_m=0.005)
    assert raster.area_covered_m2 == pytest.approx(expected, abs=0.005)
    assert depth > 0


def test_full_turn_sweeps_the_annulus():
    design = (0.0, -0.05, 0.0, 0.5)
    fp = footprint_robot(CAM, design)
    r_out = np.hypot(fp[:, 0], fp[:, 1]).max()
    r_in = fp[:, 0].min()                       # the near edge's foot, straight ahead
    plan = Plan(4.0, 2.0, Pose2D(2.0, 1.0, 0.0),
                (Rotate((2.0, 1.0), 2.0), Rotate((2.0, 1.0), 4.0), Rotate((2.0, 1.0), 6.3)))
    annulus = math.pi * (r_out ** 2 - r_in ** 2)
    exact = polygon_coverage(plan, CAM, design)
    raster = evaluate_plan_coverage(plan, CAM, design)
    assert exact.area_covered_m2 == pytest.approx(annulus, rel=2e-3)
    assert raster.area_covered_m2 == pytest.approx(annulus, abs=0.005 * BED_M2)


def test_quarter_turn_lies_between_two_annular_sectors():
    design = (0.0, -0.05, 0.0, 0.5)
    fp = footprint_robot(CAM, design)
    plan = Plan(4.0, 2.0, Pose2D(2.0, 1.0, 0.0), (Rotate((2.0, 1.0), math.pi / 2),))
    exact = polygon_coverage(plan, CAM, design)
    raster = evaluate_plan_coverage(plan, CAM, design, resolution_m=0.005)
    assert abs(raster.area_covered_m2 - exact.area_covered_m2) < 0.002
    r_out = np.hypot(fp[:, 0], fp[:, 1]).max()
    r_in, r_axis = fp[:, 0].min(), fp[:, 0].max()
    spread = 2 * np.arctan2(fp[:, 1], fp[:, 0]).max()          # the view's angular width
    inner = (math.pi / 2) / 2 * (r_axis ** 2 - r_in ** 2)    # swept by the axis segment
    outer = (math.pi / 2 + spread) / 2 * (r_out ** 2 - r_in ** 2)
    assert inner < exact.area_covered_m2 < outer


def test_raster_orientation_is_iy_ix_from_the_corner():
    grid = BedGrid(4.0, 2.0, 0.1)
    square = np.array([[[0.0, 0.0], [0.25, 0.0], [0.25, 0.15], [0.0, 0.15]]])
    covered = rasterise_convex(grid, square)
    assert covered.shape == (20, 40)
    assert covered.sum() == 2 * 1 + 1            # centres 0.05, 0.15 in x; 0.05 in y
    assert covered[0, 0] and covered[0, 1] and not covered[1, 0]
    assert covered_cells(grid, square) == covered.sum()
    # a clockwise polygon is filled the same
    assert (rasterise_convex(grid, square[:, ::-1]) == covered).all()


def test_counting_matches_the_raster_on_a_real_plan():
    plan, design = CASES["true-model"]
    grid = BedGrid(4.0, 2.0, 0.01)
    pieces = visible_pieces(CAM, design, RobotBody())
    polys = sweep_polygons(plan_moves(plan), pieces, 0.1)
    assert covered_cells(grid, polys) == rasterise_convex(grid, polys).sum()


def test_missing_rotation_is_made_explicit():
    plan = Plan(4.0, 2.0, Pose2D(1.0, 1.0, 0.0), (Straight((1.0, 1.0), (1.0, 1.5), 0),))
    moves = plan_moves(plan)
    assert [m.kind for m in moves] == ["rotate", "translate"]
    assert moves[0].delta_rad == pytest.approx(math.pi / 2)


def test_shadow_contains_the_body_and_hides_the_view_under_it():
    body = RobotBody()
    sh = shadow_robot(CAM, (0.0, -0.1, 0.0, 0.685), body)
    assert sh[:, 0].max() > body.length_m / 2 and sh[:, 1].max() > body.width_m / 2
    # camera 2.5 cm above a 20 cm body, 9.5 cm behind its front: the whole view is hidden
    assert visible_pieces(CAM, (0.0, -0.1, 0.0, 0.685), body, occlusion=True) == []
    with pytest.raises(ValueError, match="above the body"):
        shadow_robot(CAM, (0.0, 0.0, 0.0, 0.5), RobotBody(height_m=0.3))


def test_body_violations_flag_turns_near_the_wall():
    ok = Plan(4.0, 2.0, Pose2D(1.0, 1.0, 0.0),
              (Straight((1.0, 1.0), (3.0, 1.0), 0), Rotate((3.0, 1.0), 1.0)))
    assert body_violations(ok, RobotBody()) == []
    near = Plan(4.0, 2.0, Pose2D(1.0, 1.0, 0.0),
                (Straight((1.0, 1.0), (3.9, 1.0), 0), Rotate((3.9, 1.0), 1.0)))
    problems = body_violations(near, RobotBody())
    assert any("body outside" in p for p in problems)
    assert any("turn" in p for p in problems)


def test_offset_rows_moves_rows_and_stretches_transitions():
    plan, _ = CASES["paper-optimum"]
    shifted = offset_rows(plan, {0: 0.02, 1: -0.02})
    rows = [m for m in shifted.motions if isinstance(m, Straight) and m.row is not None]
    orig = [m for m in plan.motions if isinstance(m, Straight) and m.row is not None]
    assert rows[0].from_m[1] == pytest.approx(orig[0].from_m[1] + 0.02)
    # row 1 drives −X: 2 cm to its right is +Y in the bed
    assert rows[1].from_m[1] == pytest.approx(orig[1].from_m[1] + 0.02)
    transition = next(m for m in shifted.motions if isinstance(m, Straight) and m.row is None)
    assert transition.from_m[1] == pytest.approx(rows[0].to_m[1])
    assert transition.to_m[1] == pytest.approx(rows[1].from_m[1])
    assert shifted.start.y_m == pytest.approx(plan.start.y_m + 0.02)


def _segment_hits_box(c, q, body):
    """Brute force: does the segment camera→ground point pass through the body box?"""
    hl, hw, h = body.length_m / 2, body.width_m / 2, body.height_m
    t = np.linspace(0.0, 1.0, 2001)
    p = c[None, :] + t[:, None] * (q - c)[None, :]
    inside = (np.abs(p[:, 0]) <= hl) & (np.abs(p[:, 1]) <= hw) & (p[:, 2] <= h)
    return bool(inside.any())


@pytest.mark.parametrize("design", [(0.0, -0.1, 0.0, 0.5), (0.1, -0.05, 0.6, 0.3),
                                    (-0.15, 0.0, 0.9, 0.1)])
def test_shadow_matches_brute_force_ray_casting(design):
    from shapely.geometry import Point, Polygon

    body = RobotBody(height_m=0.15)
    sh = Polygon(shadow_robot(CAM, design, body))
    fwd, left = -design[1], design[0]
    c = np.array([fwd, left, CAM.height_m])
    rng = np.random.default_rng(4)
    for q in rng.uniform([-0.6, -0.6], [0.9, 0.6], (150, 2)):
        qq = np.array([q[0], q[1], 0.0])
        if abs(sh.exterior.distance(Point(q))) < 2e-3:
            continue                           # too close to the edge to call
        assert sh.contains(Point(q)) == _segment_hits_box(c, qq, body), q


@pytest.mark.parametrize("seed", range(4))
def test_raster_and_polygons_agree_on_random_true_model_plans(seed):
    from raptor.footprint.true_model import bounds

    cfg = TrueConfig()
    lo, hi = bounds(cfg)
    v = lo + np.random.default_rng(100 + seed).random(len(lo)) * (hi - lo)
    plan = build_plan(v, cfg)
    raster = evaluate_plan_coverage(plan, CAM, v[:4])
    exact = polygon_coverage(plan, CAM, v[:4])
    assert abs(raster.area_covered_m2 - exact.area_covered_m2) <= 0.005 * BED_M2


def test_full_turn_of_a_view_around_the_rotation_centre_sweeps_a_disc():
    design = (0.0, 0.0, 0.3, 0.0)                # nadir view centred on the rotation centre
    fp = footprint_robot(CAM, design)
    assert (np.abs(fp).max(axis=0) > 0).all() and polygon_area(fp) > 0
    radius = np.hypot(fp[:, 0], fp[:, 1]).max()
    plan = Plan(4.0, 2.0, Pose2D(2.0, 1.0, 0.0),
                (Rotate((2.0, 1.0), 2.0), Rotate((2.0, 1.0), 4.0), Rotate((2.0, 1.0), 6.3)))
    disc = math.pi * radius ** 2
    assert polygon_coverage(plan, CAM, design).area_covered_m2 == pytest.approx(disc, rel=1e-3)
    raster = evaluate_plan_coverage(plan, CAM, design, resolution_m=0.005)
    assert raster.area_covered_m2 == pytest.approx(disc, rel=1e-2)
