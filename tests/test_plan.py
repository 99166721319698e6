"""raptor.plan/1 extended compatibly: roles, cells, the bed a plan was made for."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest

from raptor.bed import load_bed, rectangle
from raptor.capture.reader import read_capture
from raptor.errors import PlanError
from raptor.geofence import check_fits_bed_exact
from raptor.plan import (
    BedRef,
    MotionRole,
    Plan,
    Pose2D,
    Rotate,
    Straight,
    plan_from_json,
    plan_hash,
)

CAPTURES = Path(__file__).parent / "captures"


def recorded_plan(name: str) -> dict:
    """The plan document a replay fixture recorded on /plan (what the robot was sent)."""
    cap = read_capture(CAPTURES / f"{name}.mcap")
    return next(j.obj for j in cap.json if j.topic == "/plan")["plan"]


@pytest.mark.parametrize("name", ["mission-2x2", "beacon-faults", "roboclaw-replug"])
def test_old_plans_keep_their_hash_and_bytes(name):
    """The replay fixtures carry plans and the journal's plan id: both must not move."""
    doc = recorded_plan(name)
    plan = plan_from_json(doc)
    journal = json.loads((CAPTURES / f"{name}.json").read_text())["journal"]
    assert plan_hash(plan) == journal["plan_id"]
    assert plan.to_json() == doc
    assert plan.bed_ref is None


def test_roles_derive_as_before_when_absent():
    plan = plan_from_json(recorded_plan("mission-2x2"))
    for m in plan.motions:
        if isinstance(m, Straight):
            assert m.role is (MotionRole.ROW if m.row is not None else MotionRole.TRANSITION)
        else:
            assert m.role is MotionRole.TURN
        assert m.cell is None
    assert Straight((0, 0), (1, 0), 3) == Straight((0, 0), (1, 0), 3, role=MotionRole.ROW)


def test_cells_and_roles_round_trip_and_enter_the_hash():
    motions = (Straight((0.5, 0.5), (3.5, 0.5), 0, cell=0),
               Rotate((3.5, 0.5), 0.5, cell=0, role=MotionRole.SCAN),
               Rotate((3.5, 0.5), math.pi / 2, cell=0),
               Straight((3.5, 0.5), (3.5, 1.5), None, cell=1, role=MotionRole.CONNECTOR),
               Straight((3.5, 1.5), (0.5, 1.5), 1, cell=1))
    plan = Plan(4.0, 2.0, Pose2D(0.5, 0.5, 0.0), motions)
    doc = plan.to_json()
    assert doc["motions"][0] == {"kind": "straight", "from_m": [0.5, 0.5], "to_m": [3.5, 0.5],
                                 "row": 0, "cell": 0}
    assert doc["motions"][1]["role"] == "scan" and "role" not in doc["motions"][2]
    assert doc["motions"][3]["role"] == "connector"
    again = plan_from_json(json.loads(json.dumps(doc)))
    assert again == plan and plan_hash(again) == plan_hash(plan)
    plain = Plan(4.0, 2.0, plan.start, tuple(
        Straight(m.from_m, m.to_m, m.row) if isinstance(m, Straight)
        else Rotate(m.at_m, m.heading_rad) for m in motions))
    assert plan_hash(plain) != plan_hash(plan)


@pytest.mark.parametrize(("motion", "message"), [
    ({"kind": "straight", "from_m": [0, 0], "to_m": [1, 0], "row": None, "role": "scan"},
     "motions[0].role: must be one of connector, row, transition for a straight, got 'scan'"),
    ({"kind": "straight", "from_m": [0, 0], "to_m": [1, 0], "row": None, "role": "row"},
     "motions[0].role: row with row None"),
    ({"kind": "straight", "from_m": [0, 0], "to_m": [1, 0], "row": 2, "role": "connector"},
     "motions[0].role: connector with row 2"),
    ({"kind": "rotate", "at_m": [0, 0], "heading_rad": 1.0, "role": "row"},
     "motions[0].role: must be one of scan, turn for a rotate, got 'row'"),
    ({"kind": "rotate", "at_m": [0, 0], "heading_rad": 1.0, "cell": -1},
     "motions[0].cell: must be a non-negative integer or null"),
])
def test_bad_roles_and_cells(motion, message):
    doc = {"schema": "raptor.plan/1", "bed": {"length_m": 4, "width_m": 2},
           "start": {"x_m": 0.5, "y_m": 0.5, "yaw_rad": 0.0}, "motions": [motion]}
    with pytest.raises(PlanError) as info:
        plan_from_json(doc)
    assert message in str(info.value)


def _b3_plan(bed_ref: BedRef | None) -> Plan:
    return Plan(10.0, 8.0, Pose2D(8.4, 2.4, math.pi),
                (Straight((8.4, 2.4), (2.4, 2.4), 0, cell=0),), bed_ref=bed_ref)


def test_the_bed_travels_with_the_plan():
    bed = load_bed("b3-l-shape")
    plan = _b3_plan(BedRef.of(bed))
    doc = plan.to_json()
    assert doc["bed"] == {"length_m": 10.0, "width_m": 8.0, "name": "b3-l-shape",
                          "hash": bed.hash}
    assert doc["bed_file"] == bed.to_json()
    again = plan_from_json(json.loads(json.dumps(doc)))
    assert again.bed_ref == BedRef("b3-l-shape", bed.hash)
    assert again.bed_ref.bed() == bed
    assert "bed_file" not in again.meta
    assert plan_hash(again) == plan_hash(_b3_plan(None))   # the drive is the same
    hash_only = copy.deepcopy(doc)
    del hash_only["bed_file"]
    ref = plan_from_json(hash_only).bed_ref
    assert ref is not None and ref.doc is None
    with pytest.raises(PlanError, match="carries only the hash"):
        ref.bed()


def test_a_tampered_bed_file_is_refused():
    bed = load_bed("b3-l-shape")
    doc = _b3_plan(BedRef.of(bed)).to_json()
    doc["bed_file"]["features"][0]["geometry"]["coordinates"] = [1.3, 1.2]
    with pytest.raises(PlanError, match=r"bed_file: its hash .* does not match bed.hash"):
        plan_from_json(doc)
    doc = _b3_plan(BedRef.of(bed)).to_json()
    doc["bed_file"]["features"][0]["properties"]["kind"] = "pole"
    with pytest.raises(PlanError, match=r"bed_file: feature 0: unknown kind 'pole'"):
        plan_from_json(doc)
    doc = _b3_plan(BedRef.of(bed)).to_json()
    doc["bed"]["length_m"] = 12.0
    with pytest.raises(PlanError, match="is not bed_file's bounding box 10 x 8 m"):
        plan_from_json(doc)


def test_check_fits_bed_exact():
    bed = load_bed("b3-l-shape")
    ok = _b3_plan(BedRef.of(bed))   # y = 2.4 passes 1.2 m from the rod rows
    check_fits_bed_exact(ok, bed)
    with pytest.raises(PlanError, match=r"made for bed 'b3-l-shape' .* not for bed '10x8'"):
        check_fits_bed_exact(ok, rectangle(10, 8))
    through = Plan(10.0, 8.0, Pose2D(8.4, 2.4, math.pi),
                   (Straight((8.4, 2.4), (8.4, 2.4)), Straight((8.0, 1.2), (0.5, 1.2), 0)))
    with pytest.raises(PlanError) as info:
        check_fits_bed_exact(through, bed)
    assert str(info.value) == (
        "plan: does not fit bed 'b3-l-shape': motion 1 (straight) at (8.000, 1.200): body "
        "0.000 m from feature 0 (rod), needs 0.030 m (and 2 more)")   # rods 0, 1, 2 at y = 1.2


def test_a_plans_hash_is_computed_once(monkeypatch):
    """The ceiling's geofence asks for the plan's hash every control tick: it was a JSON dump
    and a SHA-256 of the whole plan each time (10 % of a bed-file mission's replay). The plan
    is frozen, so the hash is made once — and is the same hash."""
    plan = plan_from_json(recorded_plan("mission-2x2"))
    expected = plan_hash(plan_from_json(recorded_plan("mission-2x2")))
    dumps = []
    real_dumps = json.dumps
    monkeypatch.setattr(json, "dumps", lambda *a, **k: dumps.append(1) or real_dumps(*a, **k))
    assert [plan_hash(plan) for _ in range(100)] == [expected] * 100
    assert len(dumps) == 1
    assert plan.n_rows == 2
