"""Local replanning around a marked keep-out: the rest of the rows, checked like any plan."""

from __future__ import annotations

import math

import pytest

from raptor import geofence
from raptor.bed import rectangle
from raptor.mission.obstacles import ObstacleStore
from raptor.mission.replan_local import replan_rest
from raptor.plan import Plan, Pose2D, Rotate, Straight


def _three_rows(length_m: float = 3.0, width_m: float = 1.8) -> Plan:
    x0, x1 = 0.35, length_m - 0.35
    ys = (0.35, 0.9, 1.45)
    motions: list = []
    for k, y in enumerate(ys):
        a, b = (x0, x1) if k % 2 == 0 else (x1, x0)
        if k:
            prev = ys[k - 1]
            motions += [Rotate((a, prev), math.pi / 2), Straight((a, prev), (a, y)),
                        Rotate((a, y), 0.0 if k % 2 == 0 else math.pi)]
        motions.append(Straight((a, y), (b, y), row=k))
    return Plan(length_m, width_m, Pose2D(x0, ys[0], 0.0), tuple(motions))


def test_a_detour_around_the_keepout_carries_on_with_the_remaining_rows(tmp_path) -> None:
    bed = rectangle(3.0, 1.8)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.5, 0.35, 0.3, 1.0, "travel", "test", (1.305, 0.35, 0.0))   # on row 0
    working = store.working_bed()
    plan = _three_rows()
    assert geofence.check_plan(plan, working)            # the old plan crosses the mark
    pose = Pose2D(1.205, 0.35, 0.0)     # backed off 10 cm: room to turn (radius 0.26 m)
    local = replan_rest(plan, 0, pose, working)
    assert local is not None
    assert geofence.check_plan(local.plan, working) == []    # never crosses it
    assert local.plan.start == pose
    assert local.given_up_rows == (0,)                   # the rest of row 0 only
    assert [m.row for m in local.plan.motions if isinstance(m, Straight)
            and m.row is not None] == [1, 2]


def test_no_admissible_way_on_is_none(tmp_path) -> None:
    # a 1.2 m wide corridor: a keep-out across it leaves no way past
    bed = rectangle(3.0, 0.7)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.5, 0.35, 0.7, 1.0, "travel", "test", (1.305, 0.35, 0.0))
    plan = Plan(3.0, 0.7, Pose2D(0.35, 0.35, 0.0),
                (Straight((0.35, 0.35), (2.65, 0.35), row=0), Rotate((2.65, 0.35), math.pi),
                 Straight((2.65, 0.35), (0.35, 0.35), row=1)))
    assert replan_rest(plan, 0, Pose2D(1.0, 0.35, 0.0), store.working_bed()) is None


def test_the_area_given_up_is_the_rest_of_the_row_times_the_row_spacing(tmp_path) -> None:
    from raptor.runtime.blocked_replan import given_up, row_spacing_m

    store = ObstacleStore(tmp_path, rectangle(3.0, 1.8), fsync=False)
    store.add(1.5, 0.35, 0.3, 1.0, "travel", "test", (1.305, 0.35, 0.0))
    plan = _three_rows()
    assert row_spacing_m(plan) == pytest.approx(0.55)
    pose = Pose2D(1.205, 0.35, 0.0)
    local = replan_rest(plan, 0, pose, store.working_bed())
    assert local is not None
    row_m, area = given_up(plan, 0, pose, local)
    assert row_m == pytest.approx(2.65 - 1.205)          # from the robot to row 0's end
    assert area == pytest.approx(row_m * 0.55)
    one_row = Plan(3.0, 1.8, Pose2D(0.35, 0.35, 0.0), (Straight((0.35, 0.35), (2.65, 0.35), 0),))
    assert row_spacing_m(one_row) is None


def test_replan_mode_is_checked() -> None:
    from raptor.mission.blocked import BlockedConfig

    assert BlockedConfig().replan == "service"
    with pytest.raises(ValueError, match="replan must be one of service, local, none"):
        BlockedConfig(replan="laptop")
