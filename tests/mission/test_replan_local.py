"""Local replanning around a marked keep-out: the rest of the rows, checked like any plan."""

from __future__ import annotations

import math

import pytest

from raptor import geofence
from raptor.bed import rectangle
from raptor.mission.obstacles import ObstacleStore
from raptor.mission.replan_local import replan_rest
from raptor.plan import Plan, Pose2D, Rotate, Straight
from tests.mission.util import row_lengths_m, three_rows

#: the turning radius the replan keeps from a keep-out: body + clearance + tracking margin
R_TURN_M = (geofence.DEFAULT_BODY.turn_radius_m + geofence.DEFAULT_CLEARANCE_M
            + geofence.DEFAULT_TRACKING_M)


def _never_crosses(plan: Plan, marks: list) -> None:
    """Every placement of the body (start, straights, turn discs) keeps the clearance from
    every mark — measured here with shapely on the exact polygons, not by the replan's check."""
    for p in geofence.placements(plan):
        for mark in marks:
            d = p.geometry.distance(mark) - p.inflate_m
            assert d >= geofence.DEFAULT_CLEARANCE_M - 1e-9, (p, d)


def test_the_blocked_row_goes_on_past_the_keepout_and_only_the_unreachable_is_given_up(
        tmp_path) -> None:
    bed = rectangle(3.0, 1.8)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.5, 0.35, 0.3, 1.0, "travel", "test", (1.305, 0.35, 0.0))   # on row 0
    working = store.working_bed()
    mark = store.obstacles[0].footprint(bed.outline)
    assert mark is not None and mark.bounds == pytest.approx((1.5, 0.2, 1.8, 0.5))
    plan = three_rows()
    assert geofence.check_plan(plan, working)            # the old plan crosses the mark
    pose = Pose2D(1.205, 0.35, 0.0)     # backed off 10 cm: room to turn (radius 0.26 m)
    local = replan_rest(plan, 0, pose, working)
    assert local is not None
    assert geofence.check_plan(local.plan, working) == []
    _never_crosses(local.plan, [mark])
    assert local.plan.start == pose
    row0 = [m for m in local.plan.motions if isinstance(m, Straight) and m.row == 0]
    # the far side of row 0: from where the body can turn again beyond the mark to its end
    # (driven either way: the replan orders what is left, replan_order)
    assert len(row0) == 1 and (2.65, 0.35) in (row0[0].from_m, row0[0].to_m)
    near = min(row0[0].from_m, row0[0].to_m)
    assert near[0] == pytest.approx(1.8 + R_TURN_M, abs=0.005)
    assert near[1] == pytest.approx(0.35)
    # the robot stands left of the mark: it drives row 1 from the left end, then the far side
    # of row 0 on its way to row 2 — one pass beside the mark instead of a detour round it
    # and back
    assert local.resumes_at == 4 and local.waypoint is not None
    # given up: only the stretch of row 0 from the robot to where it can turn past the mark
    assert local.given_up_rows == (0,) and local.lost_rows == ()
    assert local.given_up_row_m == pytest.approx(1.8 + R_TURN_M - pose.x_m, abs=0.005)
    assert row_lengths_m(local.plan) == pytest.approx({0: 2.65 - 1.8 - R_TURN_M, 1: 2.3, 2: 2.3},
                                              abs=0.005)


def test_a_later_row_a_keepout_cuts_is_split_and_both_parts_are_kept(tmp_path) -> None:
    bed = rectangle(3.0, 1.8)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.2, 1.45, 0.3, 0.5, "travel", "test", (1.4, 1.45, math.pi))   # row 2, earlier
    store.add(1.5, 0.35, 0.3, 1.0, "travel", "test", (1.305, 0.35, 0.0))     # row 0, now
    working = store.working_bed()
    marks = [m for ob in store.obstacles if (m := ob.footprint(bed.outline))]
    plan = three_rows()
    local = replan_rest(plan, 0, Pose2D(1.205, 0.35, 0.0), working)
    assert local is not None
    assert geofence.check_plan(local.plan, working) == []
    _never_crosses(local.plan, marks)
    row2 = [m for m in local.plan.motions if isinstance(m, Straight) and m.row == 2]
    # both parts, each driven either way (the replan orders what is left: replan_order)
    assert sorted(sorted((m.from_m[0], m.to_m[0])) for m in row2) == [
        [0.35, pytest.approx(0.9 - R_TURN_M, abs=0.005)],
        [pytest.approx(1.2 + R_TURN_M, abs=0.005), 2.65]]
    assert row_lengths_m(local.plan)[1] == pytest.approx(2.3)     # row 1 untouched
    assert set(local.given_up_rows) == {0, 2} and local.lost_rows == ()
    cut = (0.9 - R_TURN_M) - 0.35 + 2.65 - (1.2 + R_TURN_M)
    assert local.given_up_row_m == pytest.approx(
        1.8 + R_TURN_M - 1.205 + 2.3 - cut, abs=0.01)


def test_a_robot_boxed_in_between_two_keepouts_has_no_way_on(tmp_path) -> None:
    bed = rectangle(3.0, 0.7)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(0.7, 0.35, 0.7, 0.5, "travel", "test", (0.9, 0.35, math.pi))
    store.add(1.3, 0.35, 0.7, 1.0, "travel", "test", (1.1, 0.35, 0.0))
    plan = Plan(3.0, 0.7, Pose2D(0.35, 0.35, 0.0),
                (Straight((0.35, 0.35), (2.65, 0.35), row=0), Rotate((2.65, 0.35), math.pi),
                 Straight((2.65, 0.35), (0.35, 0.35), row=1)))
    assert replan_rest(plan, 0, Pose2D(1.0, 0.35, 0.0), store.working_bed()) is None


def test_what_cannot_be_reached_past_a_keepout_across_a_corridor_is_given_up(
        tmp_path) -> None:
    # a 0.7 m wide corridor: a keep-out across it leaves no way past; what lies before it
    # (the rest of row 0 up to it, row 1 back from it) is still driven
    bed = rectangle(3.0, 0.7)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.5, 0.35, 0.7, 1.0, "travel", "test", (1.305, 0.35, 0.0))
    working = store.working_bed()
    plan = Plan(3.0, 0.7, Pose2D(0.35, 0.35, 0.0),
                (Straight((0.35, 0.35), (2.65, 0.35), row=0), Rotate((2.65, 0.35), math.pi),
                 Straight((2.65, 0.35), (0.35, 0.35), row=1)))
    local = replan_rest(plan, 0, Pose2D(1.0, 0.35, 0.0), working)
    assert local is not None
    assert geofence.check_plan(local.plan, working) == []
    turn_at = 1.5 - R_TURN_M
    assert row_lengths_m(local.plan) == pytest.approx({0: turn_at - 1.0, 1: turn_at - 0.35},
                                              abs=0.005)
    assert local.given_up_row_m == pytest.approx(2.65 - turn_at + 2.3 - (turn_at - 0.35),
                                                 abs=0.01)


def test_the_area_given_up_is_the_length_given_up_times_the_row_spacing(tmp_path) -> None:
    from raptor.runtime.blocked_replan import given_up_by, row_spacing_m

    store = ObstacleStore(tmp_path, rectangle(3.0, 1.8), fsync=False)
    store.add(1.5, 0.35, 0.3, 1.0, "travel", "test", (1.305, 0.35, 0.0))
    plan = three_rows()
    assert row_spacing_m(plan) == pytest.approx(0.55)
    pose = Pose2D(1.205, 0.35, 0.0)
    local = replan_rest(plan, 0, pose, store.working_bed())
    assert local is not None
    _, row_m, area = given_up_by(plan, 0, pose, local.plan)
    assert row_m == pytest.approx(local.given_up_row_m, abs=0.005)
    assert row_m == pytest.approx(1.8 + R_TURN_M - 1.205, abs=0.005)
    assert area == pytest.approx(row_m * 0.55)
    one_row = Plan(3.0, 1.8, Pose2D(0.35, 0.35, 0.0), (Straight((0.35, 0.35), (2.65, 0.35), 0),))
    assert row_spacing_m(one_row) is None


def test_replan_mode_is_checked() -> None:
    from raptor.mission.blocked import BlockedConfig

    assert BlockedConfig().replan == "service"
    with pytest.raises(ValueError, match="replan must be one of service, local, none"):
        BlockedConfig(replan="laptop")
