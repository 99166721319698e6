"""The reverse primitive (``backing``) and the monitor's reaction: bounded, checked against the
bed (the geofence's free part), a hold stops it, a second contact in the same place faults."""

from __future__ import annotations

import json
import math

import pytest

from raptor.bed import bed_from_json, rectangle
from raptor.mission.blocked import BlockedConfig, BlockedDetector, Detection, Motion
from raptor.mission.machine import BACKOFF_MAX_M, MissionMachine, MissionStateError, State
from raptor.mission.obstacles import ObstacleError, ObstacleStore
from raptor.plan import plan_hash
from raptor.runtime.blocked_monitor import BlockedMonitor
from tests.mission.util import KinematicPose, example_config, two_row_plan

CFG = example_config()
DT = 0.02


def _machine_on_row(x_m: float = 1.0) -> tuple[MissionMachine, KinematicPose]:
    m = MissionMachine(CFG.control, CFG.limits)
    pose = KinematicPose(x_m, 0.3, 0.0, 0.2, 0.0)
    m.step(0.0, pose)
    m.start(two_row_plan(), 0.0, resume_index=0)
    assert m.state in (State.ROW, State.ALIGNING)
    return m, pose


def _drive(m: MissionMachine, pose: KinematicPose, t0: float, seconds: float) -> float:
    t = t0
    while t < t0 + seconds:
        t += DT
        pose.apply(m.step(t, pose), DT)
    return t


def test_back_off_stops_then_reverses_the_distance_then_waits_for_an_operator() -> None:
    m, pose = _machine_on_row()
    m.back_off(0.0, 0.05, 0.05, 1, "blocked", "blocked: waiting for an operator")
    assert m.state is State.BACKING
    x_stop = pose.x_m
    assert m.step(DT, pose).v_m_s == 0.0        # zero first, until at rest
    t = _drive(m, pose, DT, 3.0)
    assert m.state is State.PAUSED and m.reason == "blocked: waiting for an operator"
    assert x_stop - pose.x_m == pytest.approx(0.05, abs=0.002)
    assert pose.y_m == pytest.approx(0.3) and pose.yaw_rad == 0.0
    _drive(m, pose, t, 1.0)
    assert m.state is State.PAUSED                # as an operator's pause: no auto resume
    m.resume(t + 1.0)
    assert m.state in (State.ROW, State.ALIGNING)


def test_back_off_is_bounded_and_only_from_a_motion() -> None:
    m, _ = _machine_on_row()
    with pytest.raises(MissionStateError, match="outside"):
        m.back_off(0.0, BACKOFF_MAX_M + 0.01, 0.05, 1, "r", "then")
    m.pause(0.0)
    with pytest.raises(MissionStateError, match="cannot back off in state paused"):
        m.back_off(0.0, 0.05, 0.05, 1, "r", "then")


def test_a_hold_pauses_backing_and_stop_ends_it() -> None:
    m, _ = _machine_on_row()
    m.back_off(0.0, 0.05, 0.05, 1, "r", "then")
    m.set_hold("beacon", "no beacon fix for 2.1 s", 0.1)
    assert m.state is State.PAUSED
    m2, _ = _machine_on_row()
    m2.back_off(0.0, 0.05, 0.05, -1, "r", "then")
    m2.stop(0.1)
    assert m2.state is State.STOPPING


def _detection(x: float, y: float, yaw: float = 0.0, direction: int = 1) -> Detection:
    reach = 0.195 * direction
    return Detection(1.0, Motion.TRAVEL, x, y, yaw,
                     (x + reach * math.cos(yaw), y + reach * math.sin(yaw)), direction, "test")


class _Detector(BlockedDetector):
    """The real detector with a detection injected (the monitor's reactions under test)."""

    def __init__(self) -> None:
        super().__init__(BlockedConfig(), metres_per_count=1e-4, track_eff_m=0.375)
        self.next: Detection | None = None

    def update(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> Detection | None:
        d, self.next = self.next, None
        return d


def _monitor(tmp_path, bed=None) -> tuple[BlockedMonitor, _Detector]:
    det = _Detector()
    store = ObstacleStore(tmp_path, bed or rectangle(2.0, 1.0), fsync=False)
    return BlockedMonitor(BlockedConfig(), det, store), det


def test_monitor_backs_off_when_the_way_back_is_free(tmp_path) -> None:
    mon, det = _monitor(tmp_path)
    m, _ = _machine_on_row()
    det.next = _detection(1.0, 0.3)
    assert mon.step(1.0, (1.0, 0.3, 0.0), m) is True
    assert m.state is State.BACKING and mon.events[0].action == "backed-off"
    ob = mon.store.obstacles[0]
    assert (ob.x_m, ob.y_m) == pytest.approx((1.195, 0.3))
    assert [f.name for f in mon.bed.features] == ["found-0"]


def test_the_way_back_is_checked_against_the_bed(tmp_path) -> None:
    # a rod just behind the body: backing 5 cm would hit it — only stop
    doc = json.loads(json.dumps(rectangle(2.0, 1.0).doc))
    doc["features"] = [{"type": "Feature", "geometry": {"type": "Point",
                                                         "coordinates": [0.78, 0.3]},
                        "properties": {"kind": "rod", "radius_m": 0.01}}]
    mon, det = _monitor(tmp_path, bed_from_json(doc, "rod-behind"))
    m, pose = _machine_on_row()
    det.next = _detection(1.0, 0.3)
    mon.step(1.0, (1.0, 0.3, 0.0), m)
    assert mon.events[0].action == "stopped"
    assert "the way back" in mon.events[0].reason and "leaves the free bed" in \
        mon.events[0].reason
    x0 = pose.x_m
    _drive(m, pose, 1.0, 2.0)
    assert m.state is State.PAUSED and pose.x_m == pytest.approx(x0, abs=1e-9)


def test_the_wall_behind_is_checked_too(tmp_path) -> None:
    mon, det = _monitor(tmp_path)
    m, _ = _machine_on_row()
    det.next = _detection(0.2, 0.3)      # the body's back 5 mm from the wall
    mon.step(1.0, (0.2, 0.3, 0.0), m)
    assert mon.events[0].action == "stopped"


def test_blocked_again_in_the_same_place_faults(tmp_path) -> None:
    mon, det = _monitor(tmp_path)
    m, pose = _machine_on_row()
    det.next = _detection(1.0, 0.3)
    mon.step(1.0, (1.0, 0.3, 0.0), m)
    t = _drive(m, pose, 1.0, 5.0)
    m.resume(t)
    det.next = _detection(1.02, 0.31)
    mon.step(t + 0.1, (1.02, 0.31, 0.0), m)
    assert m.state is State.FAULT and "blocked again" in m.reason
    assert "obstacle 0" in m.reason and "operator" in m.reason
    assert len(mon.store.obstacles) == 1 and mon.detections == 2


def test_obstacles_survive_a_restart_and_belong_to_their_bed(tmp_path) -> None:
    bed = rectangle(2.0, 1.0)
    store = ObstacleStore(tmp_path, bed, fsync=False)
    store.add(1.9, 0.8, 0.3, 5.0, "travel", "test", (1.7, 0.8, 0.0))
    again = ObstacleStore(tmp_path, bed)
    assert [(o.x_m, o.y_m) for o in again.obstacles] == [(1.9, 0.8)]
    keepout = again.working_bed().features[0]
    assert keepout.kind.value == "keepout"
    assert bed.outline.covers(keepout.geometry)          # clipped to the outline
    # beyond the contact point (x 1.9 → 2.0, the wall), 0.3 m across
    assert keepout.geometry.bounds == pytest.approx((1.9, 0.65, 2.0, 0.95))
    assert ObstacleStore(tmp_path, rectangle(3.0, 1.0)).obstacles == []   # another bed
    (tmp_path / "obstacles.json").write_text("{")
    with pytest.raises(ObstacleError, match=r"obstacles\.json: not an obstacle file"):
        ObstacleStore(tmp_path, bed)


def test_replan_carries_on_from_the_pause_with_the_new_plan_and_the_rows_done() -> None:
    m, pose = _machine_on_row()
    with pytest.raises(MissionStateError, match="cannot replan in state"):
        m.replan(two_row_plan(), 0.0, "r")          # only from a pause
    m.rows_completed = [0]
    m.back_off(0.0, 0.05, 0.05, 1, "blocked", "blocked: replanning around it")
    t = _drive(m, pose, 0.0, 3.0)
    assert m.state is State.PAUSED
    new = two_row_plan(length_m=2.2)
    m.replan(new, t, "replanned")
    assert m.plan is new and m.motion_index == 0 and m.rows_completed == [0]
    assert m.state in (State.ROW, State.ALIGNING) and m.reason == "replanned"
    assert m.progress().plan_id == m.plan_id == plan_hash(new)
