"""Exact body checks of plans on beds: hand-made plans with known clearances."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import shapely

from raptor.bed import bed_from_json, load_bed, rectangle
from raptor.footprint.sweep import RobotBody
from raptor.footprint.true_model import TrueConfig
from raptor.geofence import (
    DEFAULT_BODY,
    DEFAULT_CLEARANCE_M,
    DEFAULT_TRACKING_M,
    BodyGeometry,
    Sweep,
    body_at,
    check_plan,
    clearance_at,
    min_clearance,
    placements,
    swept_straight,
    turn_disc,
)
from raptor.plan import Plan, Pose2D, Rotate, Straight


def plan(start, *motions, L=4.0, B=2.0):
    return Plan(L, B, Pose2D(*start), tuple(motions))


def test_the_body_is_the_one_the_true_model_uses():
    rb, cfg = RobotBody(), TrueConfig()
    assert DEFAULT_BODY.length_m == pytest.approx(rb.length_m)
    assert DEFAULT_BODY.width_m == pytest.approx(rb.width_m)
    assert DEFAULT_BODY.turn_radius_m == pytest.approx(rb.half_diagonal_m)
    assert DEFAULT_BODY.turn_radius_m == pytest.approx(0.262, abs=5e-4)
    assert cfg.clearance_m == DEFAULT_CLEARANCE_M
    assert cfg.tracking_m == DEFAULT_TRACKING_M
    assert DEFAULT_BODY.turn_radius_m + DEFAULT_CLEARANCE_M == pytest.approx(cfg.turn_radius_m)


def test_shapes():
    rect = body_at(Pose2D(1.0, 1.0, math.pi / 2))
    assert rect.bounds == pytest.approx((0.825, 0.805, 1.175, 1.195))
    sweep = swept_straight((1.0, 1.0), (2.0, 1.0))
    assert sweep.area == pytest.approx(0.35 * 1.39)
    assert turn_disc((1.0, 1.0)).area >= math.pi * DEFAULT_BODY.turn_radius_m ** 2
    grown = body_at(Pose2D(1.0, 1.0, 0.0), clearance_m=0.03)
    assert grown.bounds == pytest.approx((0.775, 0.795, 1.225, 1.205))
    off_centre = BodyGeometry(front_m=0.3, back_m=0.1, half_width_m=0.2)
    assert off_centre.turn_radius_m == pytest.approx(math.hypot(0.3, 0.2))


def test_a_safe_zigzag_on_b1_and_its_clearance():
    p = plan((0.5, 0.5, 0.0), Straight((0.5, 0.5), (3.5, 0.5), 0),
             Rotate((3.5, 0.5), math.pi / 2), Straight((3.5, 0.5), (3.5, 1.5)),
             Rotate((3.5, 1.5), math.pi), Straight((3.5, 1.5), (0.5, 1.5), 1))
    bed = load_bed("b1-rods-4x2")
    assert check_plan(p, bed) == []
    assert check_plan(p, bed, margin_m=DEFAULT_TRACKING_M) == []
    # the turns at y = 0.5 keep 0.5 − 0.262 from the wall: the plan's smallest clearance
    assert min_clearance(p, bed) == pytest.approx(0.5 - DEFAULT_BODY.turn_radius_m, abs=1e-9)
    # 0.238 m is enough for 0.2 m but not for 0.25 m: every turn near a wall is named
    assert check_plan(p, bed, clearance_m=0.2) == []
    bad = check_plan(p, bed, clearance_m=0.25)
    assert {(v.motion, v.kind) for v in bad} == {(1, Sweep.TURN), (3, Sweep.TURN)}
    assert all(v.hit == "outside the outline" for v in bad)


def test_a_row_through_the_rods_names_both():
    bed = load_bed("b1-rods-4x2")
    p = plan((0.5, 1.0, 0.0), Straight((0.5, 1.0), (3.5, 1.0), 0))
    bad = check_plan(p, bed)
    assert [(v.motion, v.hit, v.feature_index) for v in bad] == [
        (0, "feature 0 (rod)", 0), (0, "feature 1 (rod)", 1)]
    assert bad[0].clearance_m == 0.0
    assert str(bad[0]) == ("motion 0 (straight) at (0.500, 1.000): body 0.000 m from "
                           "feature 0 (rod), needs 0.030 m")
    # stopping 0.2 m short of the first rod leaves the body's nose 5 mm + the radius off it
    p = plan((0.5, 1.0, 0.0), Straight((0.5, 1.0), (1.0, 1.0), 0))
    assert min_clearance(p, bed) == pytest.approx(1.4 - 0.005 - 1.195, abs=1e-9)
    assert clearance_at(Pose2D(1.0, 1.0, 0.0), bed) == (pytest.approx(0.2), "feature 0 (rod)")


def test_a_turn_next_to_a_rod_uses_the_exact_circle():
    bed = load_bed("b1-rods-4x2")
    r = DEFAULT_BODY.turn_radius_m
    x = 1.4 - 0.005 - r - 0.03  # exactly the clearance away from rod 0
    ok = plan((x, 1.0, 0.0), Rotate((x, 1.0), 1.0))
    assert check_plan(ok, bed) == []
    assert min_clearance(ok, bed) == pytest.approx(0.03, abs=1e-9)
    tight = plan((x + 0.001, 1.0, 0.0), Rotate((x + 0.001, 1.0), 1.0))
    (v,) = check_plan(tight, bed)
    assert v.kind is Sweep.TURN and v.hit == "feature 0 (rod)"
    assert v.clearance_m == pytest.approx(0.029, abs=1e-9)
    assert clearance_at(Pose2D(x, 1.0, 0.0), bed, turning=True)[0] == pytest.approx(0.03)


def test_holes_hatches_and_the_outside_are_named():
    doc = {"schema": "raptor.bed/1", "units": "m",
           "outline": {"type": "Polygon", "coordinates": [
               [[0, 0], [6, 0], [6, 4], [0, 4], [0, 0]],
               [[2.5, 1.5], [3.5, 1.5], [3.5, 2.5], [2.5, 2.5], [2.5, 1.5]]]},
           "features": [{"geometry": {"type": "Polygon", "coordinates": [
               [[4.5, 0.5], [5.1, 0.5], [5.1, 1.1], [4.5, 1.1], [4.5, 0.5]]]},
               "properties": {"kind": "hatch"}}]}
    bed = bed_from_json(doc)
    across = plan((0.5, 2.0, 0.0), Straight((0.5, 2.0), (5.5, 2.0), 0), L=6, B=4)
    assert [v.hit for v in check_plan(across, bed)] == ["outline hole 0"]
    over_hatch = plan((4.8, 3.0, -math.pi / 2), Straight((4.8, 3.0), (4.8, 0.2), 0), L=6, B=4)
    hits = [(v.hit, v.feature_index) for v in check_plan(over_hatch, bed)]
    assert hits == [("outside the outline", None), ("feature 0 (hatch)", 0)]
    start_out = plan((0.1, 2.0, 0.0), Straight((0.1, 2.0), (1.0, 2.0), 0), L=6, B=4)
    kinds = {(v.motion, v.kind) for v in check_plan(start_out, bed)}
    assert (None, Sweep.START) in kinds


def test_implicit_turns_and_gaps_are_checked():
    p = plan((1.0, 1.0, 0.0), Straight((1.0, 1.0), (2.0, 1.0), 0),
             Straight((2.0, 0.2), (3.0, 0.2), 1))   # starts away from where row 0 ended
    items = placements(p)
    assert [(i.motion, i.kind) for i in items] == [
        (None, Sweep.START), (0, Sweep.STRAIGHT), (1, Sweep.TURN), (1, Sweep.STRAIGHT),
        (1, Sweep.TURN), (1, Sweep.STRAIGHT)]
    assert {v.motion for v in check_plan(p, rectangle(4, 2))} == {1}


def test_b4_check_of_a_500_motion_plan_is_fast():
    bed = load_bed("b4-office-20x12")
    motions: list[Straight | Rotate] = []
    for k in range(250):
        y = 0.3 + (k % 40) * 0.28
        x0, x1 = (0.5, 19.5) if k % 2 == 0 else (19.5, 0.5)
        motions += [Straight((x0, y), (x1, y), k), Rotate((x1, y), math.pi / 2)]
    p = plan((0.5, 0.3, 0.0), *motions, L=20, B=12)
    check_plan(p, bed)   # builds the bed's index once
    t0 = time.perf_counter()
    bad = check_plan(p, bed)
    wall = time.perf_counter() - t0
    assert len(p.motions) == 500 and bad
    assert wall < 1.0, f"{wall:.3f} s"


def test_swept_shapes_are_exact_and_turns_conservative():
    """A straight's hull is the union of the rectangles along it; the turning circle holds the
    rectangle at every heading and touches it at its corners."""
    a, b = (1.0, 1.0), (2.2, 1.9)
    yaw = math.atan2(b[1] - a[1], b[0] - a[0])
    union = shapely.union_all([body_at(Pose2D(a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]),
                                              yaw)) for s in np.linspace(0, 1, 401)])
    hull = swept_straight(a, b)
    assert hull.symmetric_difference(union).area < 1e-4 * hull.area
    centre = shapely.Point(1.0, 1.0)
    r = DEFAULT_BODY.turn_radius_m
    for h in np.linspace(0, math.pi, 37):
        rect = body_at(Pose2D(1.0, 1.0, float(h)))
        far = max(centre.distance(shapely.Point(c)) for c in rect.exterior.coords)
        assert far == pytest.approx(r, abs=1e-12)


@pytest.mark.parametrize(("length_m", "width_m"), [(4.0, 2.0), (2.0, 2.0)])
def test_true_model_plans_agree_with_the_old_rectangle_check(length_m, width_m):
    """The true model keeps the body its clearance inside an empty bed (its own
    ``body_violations`` says so); the geofence, on the same bed as a bed file, agrees."""
    from raptor.footprint.sweep import body_violations
    from raptor.footprint.true_model import bounds, build_plan

    cfg = TrueConfig(length_m=length_m, width_m=width_m)
    bed = rectangle(length_m, width_m)
    lo, hi = bounds(cfg)
    designs = lo + np.random.default_rng(7).random((25, len(lo))) * (hi - lo)
    for v in designs:
        p = build_plan(v, cfg)
        assert body_violations(p, cfg.body, margin_m=cfg.clearance_m - 1e-9) == []
        assert check_plan(p, bed, clearance_m=cfg.clearance_m - 1e-9) == [], v
        assert min_clearance(p, bed) >= cfg.clearance_m - 1e-9


def test_straights_clear_says_of_each_leg_what_check_plan_says_of_it():
    from raptor.geofence import check_plan, straights_clear
    from raptor.plan import Plan, Pose2D, Straight

    bed = load_bed("b1-rods-4x2")
    rng = np.random.default_rng(3)
    a = rng.uniform((0.3, 0.3), (3.7, 1.7), size=(40, 2))
    b = rng.uniform((0.3, 0.3), (3.7, 1.7), size=(40, 2))
    a[0] = b[0]                                    # no length: clear unless the pose is not
    got = straights_clear(a, b, bed)
    want = []
    for p, q in zip(a, b, strict=True):
        yaw = math.atan2(q[1] - p[1], q[0] - p[0])
        plan = Plan(4.0, 2.0, Pose2D(float(p[0]), float(p[1]), yaw),
                    (Straight((float(p[0]), float(p[1])), (float(q[0]), float(q[1]))),))
        want.append(not any(v.motion == 0 for v in check_plan(plan, bed)))
    assert got.tolist() == want and 5 < sum(want) < 35
