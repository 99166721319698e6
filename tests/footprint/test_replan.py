"""The planner service's replan (``raptor.footprint.replan``): the rest of a plan from where a
blocked robot stands, around its keep-out, with the old plan's rows clipped, kept in order and
joined by shortest paths in the turning C-space."""

from __future__ import annotations

import math

import pytest
from shapely.geometry import box as shapely_box

from raptor.bed import Bed, bed_from_json, load_bed, rectangle
from raptor.errors import PlanError, UsageError
from raptor.footprint.replan import parse_replan_request, replan_request, replan_rest_cspace
from raptor.geofence import body_at, check_fits_bed_exact
from raptor.plan import MotionRole, Pose2D, Rotate, Straight, plan_from_json
from raptor.runtime.blocked_replan import given_up_by
from tests.mission.util import three_rows

BOX = (1.5, 0.2, 1.8, 0.5)


def with_keepout(bed: Bed, x0: float, y0: float, x1: float, y1: float) -> Bed:
    doc = dict(bed.doc)
    doc["features"] = [*doc["features"], {
        "type": "Feature", "properties": {"kind": "keepout", "name": "found-0"},
        "geometry": {"type": "Polygon", "coordinates": [[[x0, y0], [x1, y0], [x1, y1],
                                                          [x0, y1], [x0, y0]]]}}]
    return bed_from_json(doc, f"{bed.name}+found")


def test_the_row_through_the_keepout_is_split_and_its_far_part_driven() -> None:
    bed = with_keepout(rectangle(3.0, 1.8), *BOX)
    old = three_rows()
    pose = Pose2D(1.18, 0.35, 0.0)
    res = replan_rest_cspace(old, 0, pose, (), bed)
    new = res.plan
    check_fits_bed_exact(new, bed)              # every placement clear of the keep-out
    keepout = shapely_box(*BOX)
    rows = [m for m in new.motions if isinstance(m, Straight) and m.row is not None]
    assert [m.row for m in rows] == [0, 1, 2]    # the old order, the rows' numbers kept
    far = rows[0]
    assert far.from_m[0] > BOX[2] and far.to_m == old.motions[0].to_m
    assert rows[1] == old.motions[4] and rows[2] == old.motions[-1]   # untouched rows: as they were
    for m in new.motions:                       # nothing drives through the keep-out
        if isinstance(m, Straight):
            for k in range(21):
                f = k / 20
                p = (m.from_m[0] + f * (m.to_m[0] - m.from_m[0]),
                     m.from_m[1] + f * (m.to_m[1] - m.from_m[1]))
                assert not body_at(Pose2D(*p, m.heading_rad)).intersects(keepout), (m, p)
    assert new.start == pose and new.bed_ref is None
    assert res.given_up_rows == () and res.clipped_rows == (0,)
    # what it gives up: the part of row 0 from the robot to the far piece's start
    rows_up, row_m, _ = given_up_by(old, 0, pose, new)
    assert rows_up == () and row_m == pytest.approx(far.from_m[0] - pose.x_m, abs=1e-9)
    assert res.given_up_row_m == pytest.approx(row_m, abs=1e-9)
    assert all((isinstance(m, Rotate) and m.role is MotionRole.TURN) or isinstance(m, Straight)
               for m in new.motions)


def test_rows_completed_are_not_driven_again() -> None:
    bed = with_keepout(rectangle(3.0, 1.8), 1.2, 1.3, 1.5, 1.6)   # on row 2
    old = three_rows()
    pose = Pose2D(0.9, 1.45, 0.0)
    res = replan_rest_cspace(old, len(old.motions) - 1, pose, (0, 1), bed)
    rows = [m.row for m in res.plan.motions if isinstance(m, Straight) and m.row is not None]
    assert rows == [2] and res.clipped_rows == (2,)


def test_a_shipped_ceiling_plan_keeps_its_rows_around_a_box() -> None:
    """B1's rods: the C-space's rods and the keep-out together; every row still driven."""
    from raptor.footprint.ceiling import CeilingConfig, Context, build, seed_designs

    bed = load_bed("b1-rods-4x2")
    ctx = Context(bed, CeilingConfig())
    old = build(seed_designs(ctx, 1)[0], ctx).plan
    i, row = next((i, m) for i, m in enumerate(old.motions)
                  if isinstance(m, Straight) and m.row == 1)
    mid = ((row.from_m[0] + row.to_m[0]) / 2, (row.from_m[1] + row.to_m[1]) / 2)
    h = row.heading_rad
    back = (mid[0] - 0.6 * math.cos(h), mid[1] - 0.6 * math.sin(h))
    worked = with_keepout(bed, mid[0] - 0.15, mid[1] - 0.15, mid[0] + 0.15, mid[1] + 0.15)
    res = replan_rest_cspace(old, i, Pose2D(*back, h), (0,), worked)
    check_fits_bed_exact(res.plan, worked)
    later = {m.row for m in old.motions[i + 1:] if isinstance(m, Straight) and m.row is not None}
    assert later <= set(res.kept_rows)


def test_requests_are_checked_field_by_field() -> None:
    bed = rectangle(3.0, 1.8)
    good = {"bed_file": bed.to_json(), "plan": three_rows().to_json(),
            "pose": {"x_m": 1.18, "y_m": 0.35, "yaw_rad": 0.0}, "blocked_index": 0,
            "rows_completed": []}
    assert parse_replan_request(good)[3] == 0
    for change, key in (({"pose": {"x_m": 1.0}}, "pose"), ({"blocked_index": 99}, "blocked_index"),
                        ({"rows_completed": [-1]}, "rows_completed"), ({"extra": 1}, "extra"),
                        ({"plan": {"schema": "x"}}, "plan"), ({"bed_file": {}}, "bed_file")):
        with pytest.raises(UsageError) as info:
            parse_replan_request({**good, **change})
        assert info.value.option == key, info.value
    with pytest.raises(UsageError, match="missing"):
        parse_replan_request({k: v for k, v in good.items() if k != "pose"})
    doc = replan_request({**good, "bed_file": with_keepout(bed, *BOX).to_json()})
    assert plan_from_json(doc).start.x_m == 1.18
    assert doc["replan"]["clipped_rows"] == [0] and doc["replan"]["given_up_rows"] == []


def test_no_room_to_turn_where_the_robot_stands_is_a_plan_error() -> None:
    bed = with_keepout(rectangle(3.0, 1.8), *BOX)
    with pytest.raises(PlanError, match="no room to turn in place"):
        replan_rest_cspace(three_rows(), 0, Pose2D(1.35, 0.35, 0.0), (), bed)
