"""The replan request carries the robot's coverage so far (``driven_m``), and the planner
service replans on the part of the target not yet seen: a row seen whole is not driven again,
a row seen in part is cut to the rest."""

from __future__ import annotations

import dataclasses
import math

import pytest

from raptor.bed import rectangle
from raptor.errors import UsageError
from raptor.footprint.replan import parse_replan_request, replan_request, replan_rest_cspace
from raptor.footprint.replan_seen import plan_footprint, seen_area, unseen_span
from raptor.geofence import check_fits_bed_exact
from raptor.plan import Plan, Pose2D, Straight
from raptor.runtime.blocked_replan import ReplanRequest, driven_before
from tests.footprint.test_replan import BOX, with_keepout
from tests.mission.util import row_lengths_m as rows_m
from tests.mission.util import three_rows

#: B1's planned camera and mount (a ceiling plan's ``camera`` and ``design``)
META = {"camera": {"height_m": 0.2251, "fov_rad": 0.92412},
        "design": {"x_m": -0.093, "y_m": -0.055, "alpha_rad": 0.754, "beta_rad": 0.687}}


def three_rows_with_camera() -> Plan:
    return dataclasses.replace(three_rows(), meta=META)


def test_a_row_seen_whole_is_not_driven_again_and_one_seen_in_part_is_cut() -> None:
    bed = with_keepout(rectangle(3.0, 1.8), *BOX)
    plan, pose = three_rows_with_camera(), Pose2D(1.18, 0.35, 0.0)
    assert plan_footprint(plan) is not None
    plain = replan_rest_cspace(plan, 0, pose, (), bed)
    assert set(rows_m(plain.plan)) == {0, 1, 2} and plain.seen_row_m == 0.0
    # row 2 driven whole before (an earlier plan), row 1 from its start to x = 1.5
    driven = (((0.35, 1.45), (2.65, 1.45)), ((2.65, 0.9), (1.5, 0.9)))
    res = replan_rest_cspace(plan, 0, pose, (), bed, driven=driven)
    check_fits_bed_exact(res.plan, bed)
    got = rows_m(res.plan)
    assert 2 not in got and res.seen_rows == (2,)
    assert got[1] == pytest.approx(1.5 - 0.35, abs=0.1)        # the part not seen yet
    row1 = [m for m in res.plan.motions if isinstance(m, Straight) and m.row == 1]
    assert max(max(m.from_m[0], m.to_m[0]) for m in row1) <= 1.5 + 0.1
    assert res.seen_row_m == pytest.approx(2.3 + (2.65 - 1.5), abs=0.1)
    assert res.given_up_row_m == pytest.approx(plain.given_up_row_m, abs=0.01)


def test_unseen_span_is_the_whole_piece_when_nothing_was_seen_and_none_when_all_was() -> None:
    fp = plan_footprint(three_rows_with_camera())
    assert fp is not None
    target = rectangle(3.0, 1.8).outline
    a, b = (0.35, 0.9), (2.65, 0.9)
    assert unseen_span(a, b, fp, seen_area(fp, ()), target) == (a, b)
    assert unseen_span(a, b, fp, seen_area(fp, [(a, b)]), target) is None


def test_the_request_carries_the_straights_driven_and_the_service_checks_them() -> None:
    plan, pose = three_rows_with_camera(), Pose2D(1.18, 0.9, math.pi)
    # blocked on row 1 (motion 4) at x = 1.18: row 0 and the transition driven, row 1 to here
    driven = driven_before(plan, 4, pose)
    assert driven == (((0.35, 0.35), (2.65, 0.35)), ((2.65, 0.35), (2.65, 0.9)),
                      ((2.65, 0.9), pytest.approx((1.18, 0.9))))
    bed = with_keepout(rectangle(3.0, 1.8), 0.5, 0.75, 0.8, 1.05)
    req = ReplanRequest(1, 0.0, plan, 4, pose, bed, (0,), 0, True, 5.0,
                        (((0.1, 0.1), (0.2, 0.1)), *driven))
    doc = req.service_json()
    assert doc["driven_m"][0] == [[0.1, 0.1], [0.2, 0.1]] and len(doc["driven_m"]) == 4
    assert parse_replan_request(doc)[5][1] == ((0.35, 0.35), (2.65, 0.35))
    out = replan_request(doc)
    assert out["replan"]["seen_rows"] == [] and out["replan"]["seen_row_m"] >= 0.0
    for bad in ([[0, 0]], [[[0, 0], [1, "x"]]], {"a": 1}, [[[0, 0], [1, math.inf]]]):
        with pytest.raises(UsageError, match="driven_m"):
            parse_replan_request({**doc, "driven_m": bad})
