"""The order of what is left after a keep-out cut the plan (both replanners' shared step):
exact over the window, either way along each row, the planner's order kept when it is as good;
and, on a bed where one mark cuts two neighbouring rows, both replanners finish one side of it
before crossing to the other."""

from __future__ import annotations

import math

import numpy as np
import pytest

import raptor.footprint.replan_order as replan_order
from raptor import geofence
from raptor.bed import rectangle
from raptor.footprint.replan import replan_rest_cspace
from raptor.footprint.replan_order import best_order, reorder, units_of
from raptor.mission.obstacles import ObstacleStore
from raptor.mission.replan_local import replan_rest
from raptor.plan import MotionRole, Plan, Pose2D, Rotate, Straight
from tests.mission.util import row_lengths_m, zigzag_rows


def euclid(pts: np.ndarray) -> np.ndarray:
    return np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])


def test_the_near_unit_goes_first_and_a_row_is_driven_the_way_that_saves_connector() -> None:
    assert best_order((0, 0), [((10, 0), (11, 0)), ((1, 0), (2, 0))], None, euclid) == [
        (1, False), (0, False)]
    assert best_order((0, 0), [((5, 0), (1, 0)), ((6, 1), (10, 1))], None, euclid) == [
        (0, True), (1, False)]
    # the exit is where what follows the window starts: it counts
    assert best_order((0, 0), [((1, 0), (2, 0)), ((3, 0), (4, 0))], (5, 0), euclid) is None


def test_the_planners_order_stays_unless_a_new_one_saves_more_than_the_margin() -> None:
    ends = [((1, 0), (2, 0)), ((2.02, 0), (1.0, 0.0))]
    assert best_order((0, 0), ends, None, euclid) is None
    unreachable = [((1, 0), (2, 0)), ((3, 0), (4, 0))]
    assert best_order((0, 0), unreachable, None,
                      lambda p: np.where(euclid(p) > 2.5, np.inf, euclid(p))) is None


def test_a_reversed_unit_scans_first_from_the_old_heading_and_a_pocket_ends_the_window() -> None:
    rows = [Straight((0, 0), (4, 0), row=0),
            Rotate((4, 0), 0.5, role=MotionRole.SCAN),             # the end scan of row 0
            Rotate((4, 0), math.pi / 2), Straight((4, 0), (4, 1)),  # the transition (glue)
            Straight((4, 1), (2, 1), row=1),
            Straight((2, 1), (1.8, 1.2), role=MotionRole.CONNECTOR),   # round a rod
            Straight((1.8, 1.2), (1.6, 1.0), role=MotionRole.CONNECTOR),
            Straight((1.6, 1), (0, 1), row=1),                     # row 1's far piece
            Straight((0, 1), (4, 1.5), role=MotionRole.CONNECTOR),
            Rotate((4, 1.5), 1.0, role=MotionRole.SCAN)]           # a pocket: stays
    units, tail = units_of(rows)
    assert [(u.first, u.last, u.stop) for u in units] == [(0, 0, 2), (4, 7, 8)]
    assert tail == 9
    out = reorder(rows, (4.2, 0.0), None, euclid)   # the robot stands at row 0's far end
    assert out is not None
    motions = [m for _, m in out]
    assert motions[:4] == [Rotate((4, 0), 0.0, role=MotionRole.TURN),
                           Rotate((4, 0), 0.5, role=MotionRole.SCAN),
                           Straight((4, 0), (0, 0), row=0), Straight((0, 1), (1.6, 1), row=1)]
    assert motions[4:7] == [Straight((1.6, 1.0), (1.8, 1.2), role=MotionRole.CONNECTOR),
                            Straight((1.8, 1.2), (2, 1), role=MotionRole.CONNECTOR),
                            Straight((2, 1), (4, 1), row=1)]
    assert out[-1] == (9, rows[9])


YS = (0.35, 0.65, 0.95, 1.25, 1.55)
BED = (3.0, 2.0)
MARK_X = (1.5, 1.8)


def five_rows() -> Plan:
    """Rows 0.3 m apart (as on B3): the mark on row 0 also cuts row 1."""
    return zigzag_rows(BED[0], BED[1], YS)


def sides(plan: Plan) -> list[str]:
    """The side of the mark of each piece of the rows it cuts, in driving order, from the
    robot's (left of it)."""
    out = ["L"]
    for m in plan.motions:
        if isinstance(m, Straight) and m.row in (0, 1):
            out.append("L" if max(m.from_m[0], m.to_m[0]) <= MARK_X[0] else "R")
    return [s for i, s in enumerate(out) if i == 0 or s != out[i - 1]]


def path_m(plan: Plan) -> float:
    x, y, total = plan.start.x_m, plan.start.y_m, 0.0
    for m in plan.motions:
        a, b = (m.at_m, m.at_m) if isinstance(m, Rotate) else (m.from_m, m.to_m)
        total += math.dist((x, y), a) + math.dist(a, b)
        x, y = b
    return total


@pytest.mark.parametrize("which", ["local", "service"])
def test_a_mark_across_two_rows_is_passed_once_not_twice(tmp_path, monkeypatch, which) -> None:
    bed = rectangle(*BED)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.5, 0.35, 0.3, 1.0, "travel", "test", (1.305, 0.35, 0.0))
    working = store.working_bed()
    plan, pose = five_rows(), Pose2D(1.205, 0.35, 0.0)

    def replan() -> Plan:
        if which == "local":
            local = replan_rest(plan, 0, pose, working)
            assert local is not None
            return local.plan
        return replan_rest_cspace(plan, 0, pose, (), working).plan

    new = replan()
    assert geofence.check_plan(new, working) == []
    monkeypatch.setattr(replan_order, "MAX_UNITS", 1)     # the old order: no window
    old = replan()
    assert sides(old) == ["L", "R", "L"]                   # out past the mark and back
    assert sides(new) == ["L", "R"]                        # one side, then the other
    assert path_m(new) < path_m(old) - 0.5
    assert row_lengths_m(new) == pytest.approx(row_lengths_m(old))   # the same rows kept



@pytest.mark.parametrize("which", ["local", "service"])
def test_a_sideways_camera_keeps_each_row_its_way_and_the_mark_is_still_passed_once(
        tmp_path, which) -> None:
    """B3's planned mount looks sideways: a reversed row would see the other side of its line
    (replan_seen.reversal_keeps_swath), so only the order changes — and that is enough here."""
    from raptor.footprint.replan_seen import reversal_keeps_swath

    bed = rectangle(*BED)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.5, 0.35, 0.3, 1.0, "travel", "test", (1.305, 0.35, 0.0))
    working = store.working_bed()
    base = five_rows()
    plan = Plan(base.bed_length_m, base.bed_width_m, base.start, base.motions, {
        "camera": {"height_m": 0.2251, "fov_rad": 0.92412},
        "design": {"x_m": -0.145, "y_m": -0.1, "alpha_rad": 0.854, "beta_rad": 0.687}})
    assert not reversal_keeps_swath(plan) and reversal_keeps_swath(base)
    pose = Pose2D(1.205, 0.35, 0.0)
    if which == "local":
        local = replan_rest(plan, 0, pose, working)
        assert local is not None
        new = local.plan
    else:
        new = replan_rest_cspace(plan, 0, pose, (), working).plan
    assert geofence.check_plan(new, working) == []
    planned = {m.row: m.heading_rad for m in plan.motions
               if isinstance(m, Straight) and m.row is not None}
    assert all(abs(math.remainder(m.heading_rad - planned[m.row], math.tau)) < 1e-9
               for m in new.motions if isinstance(m, Straight) and m.row is not None)
    assert sides(new) == ["L", "R"]
