"""A marked keep-out reaches back from the estimated contact: the contact is known only to the
beacon's accuracy, and a replan turns as close to a mark as its clearance allows."""

from __future__ import annotations

import pytest
from shapely.geometry import box

from raptor import geofence
from raptor.bed import rectangle
from raptor.footprint.replan import replan_rest_cspace
from raptor.mission.blocked import BlockedConfig
from raptor.mission.obstacles import ObstacleStore
from raptor.plan import Pose2D
from tests.mission.util import three_rows

#: on B3 with the unmapped boxes the estimated contact lay 2.3 cm past the box's true face;
#: the planner service's replan then turned 8 mm from the box and the robot hit it again
CONTACT_ERROR_M = 0.023


def test_the_mark_reaches_back_by_the_contact_margin(tmp_path) -> None:
    bed = rectangle(3.0, 1.8)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    ob = store.add(1.5, 0.35, 0.3, 1.0, "travel", "test", (1.305, 0.35, 0.0), 0.03)
    mark = ob.footprint(bed.outline)
    assert mark is not None and mark.bounds == pytest.approx((1.47, 0.2, 1.8, 0.5))
    again = ObstacleStore(tmp_path, bed, fsync=False).obstacles[0]
    assert again.margin_m == 0.03            # journaled: a restart keeps the same mark


def test_a_replan_keeps_the_clearance_from_a_box_nearer_than_the_estimated_contact(
        tmp_path) -> None:
    bed = rectangle(3.0, 1.8)
    contact_x = 1.5
    true_box = box(contact_x - CONTACT_ERROR_M, 0.2, contact_x + 0.3 - CONTACT_ERROR_M, 0.5)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(contact_x, 0.35, 0.3, 1.0, "travel", "test",
              (contact_x - geofence.DEFAULT_BODY.front_m, 0.35, 0.0),
              BlockedConfig().contact_margin_m)
    backed = Pose2D(contact_x - geofence.DEFAULT_BODY.front_m - BlockedConfig().backoff_m,
                    0.35, 0.0)
    res = replan_rest_cspace(three_rows(), 0, backed, (), store.working_bed())
    gaps = [p.geometry.distance(true_box) - p.inflate_m
            for p in geofence.placements(res.plan)]
    assert min(gaps) >= geofence.DEFAULT_CLEARANCE_M - 1e-9, min(gaps)
