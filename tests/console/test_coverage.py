"""Live coverage along an estimated path, front members and their predicted coverage."""

from __future__ import annotations

import base64
import math

import numpy as np
import pytest

from raptor.console import designs, protocol
from raptor.console.coverage import Footprint, LiveCoverage, _hull, pack_bits, runs
from raptor.errors import PlanError
from raptor.footprint.camera import CameraModel, footprint_robot, polygon_area
from raptor.footprint.service import plan_request
from raptor.plan import plan_from_json

MOUNT = {"x_m": 0.0, "y_m": -0.0999, "alpha_rad": 0.0, "beta_rad": 0.5}


def plan_doc(length_m=4.0, width_m=2.0) -> dict:
    return {"schema": "raptor.plan/1", "bed": {"length_m": length_m, "width_m": width_m},
            "start": {"x_m": 0.2, "y_m": 1.0, "yaw_rad": 0.0},
            "motions": [{"kind": "straight", "from_m": [0.2, 1.0], "to_m": [3.0, 1.0],
                         "row": 0}],
            "camera": {"height_m": 0.2251, "fov_rad": 0.92412}, "design": MOUNT}


def test_hull_of_two_copies_of_a_square():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    hull = _hull(np.vstack([sq, sq + np.array([2.0, 0.0])]))
    assert polygon_area(hull) == pytest.approx(3.0)


def test_runs_and_bits_describe_the_mask():
    mask = np.zeros((3, 5), dtype=bool)
    mask[0, 1:3] = mask[2, 0] = mask[2, 4] = True
    assert runs(mask) == [1, 2, 10, 1, 14, 1]
    bits = np.unpackbits(np.frombuffer(base64.b64decode(pack_bits(mask)), np.uint8))
    assert bits[:15].astype(bool).tolist() == mask.ravel().tolist()


def test_a_straight_drive_covers_the_footprint_band():
    fp = Footprint.of_plan(plan_doc())
    assert fp is not None
    cov = LiveCoverage(fp, resolution_m=0.01)
    new = 0
    for i in range(21):
        cells = cov.add_pose(1.0 + 0.05 * i, 1.0, 0.0)
        new += sum(cells[1::2])
    assert new == int(cov.covered.sum())
    poly = footprint_robot(CameraModel(), tuple(MOUNT.values()))
    band_m = poly[:, 1].max() - poly[:, 1].min()
    expected = polygon_area(poly) + band_m * 1.0  # the footprint, plus 1 m of its swept band
    assert cov.covered.sum() * 1e-4 == pytest.approx(expected, rel=0.05)
    assert cov.add_pose(2.0, 1.0, 0.0) == []  # nothing new where it has been


def test_a_turn_in_place_paints_an_arc_not_its_chord():
    cov = LiveCoverage(Footprint.of_plan(plan_doc()), resolution_m=0.01)
    cov.add_pose(2.0, 1.0, 0.0)
    cov.add_pose(2.0, 1.0, math.pi)
    poly = footprint_robot(CameraModel(), tuple(MOUNT.values()))
    a, b = poly, np.roll(poly, -1, axis=0)
    t = np.clip(-(a * (b - a)).sum(1) / ((b - a) ** 2).sum(1), 0, 1)
    r_in = float(np.hypot(*(a + t[:, None] * (b - a)).T).min())  # nearest point to the centre
    ys, xs = np.nonzero(cov.covered)
    dist = np.hypot((xs + 0.5) * 0.01 - 2.0, (ys + 0.5) * 0.01 - 1.0)
    assert dist.min() > r_in - 0.015, "the hole around the rotation centre stays unseen"


def test_a_jump_and_a_lost_estimate_start_a_new_stroke():
    cov = LiveCoverage(Footprint.of_plan(plan_doc()), resolution_m=0.02)
    cov.add_pose(0.5, 0.5, 0.0)
    before = cov.covered.sum()
    cov.add_pose(3.0, 1.5, 0.0)  # 2.6 m in one sample: not painted in between
    one = LiveCoverage(Footprint.of_plan(plan_doc()), resolution_m=0.02)
    one.add_pose(3.0, 1.5, 0.0)
    assert cov.covered.sum() == before + one.covered.sum()


def test_no_camera_no_footprint():
    doc = plan_doc()
    del doc["design"]
    assert Footprint.of_plan(doc) is None


def test_front_members_become_uploadable_plans_with_predicted_coverage():
    doc = plan_request({"bed": {"length_m": 3, "width_m": 2}, "model": "paper", "pop": 12,
                        "gens": 4, "seed": 2})
    front = designs.front_of(doc)
    assert len(front) >= 2
    chosen = doc["selection"]["index"]
    assert designs.member_plan(doc, chosen) is doc
    other = next(i for i in range(len(front)) if i != chosen)
    member = designs.member_plan(doc, other)
    plan_from_json(member)
    assert member["design"] == front[other]["design"]
    assert member["selection"] == {"rule": "operator", "index": other}
    again = plan_request({"bed": {"length_m": 3, "width_m": 2}, "model": "paper",
                          "design": front[other]["design"]})
    assert member["motions"] == again["motions"], "the planner would have built the same plan"
    cov = designs.predicted_coverage(member)
    assert 0.5 < cov["fraction"] <= 1.0 and cov["nx"] == 150 and cov["ny"] == 100
    with pytest.raises(Exception, match="index must be in"):
        designs.member_plan(doc, len(front))


def test_planner_request_fields_are_type_checked():
    assert protocol.check_planner_request({"bed": {}, "pop": 3, "model": "true"})
    with pytest.raises(protocol.BadMessage, match="unknown field"):
        protocol.check_planner_request({"workers": 64})
    with pytest.raises(protocol.BadMessage, match="must be a number"):
        protocol.check_planner_request({"max_path_m": float("nan")})


def test_dumps_never_writes_nan():
    assert protocol.dumps({"a": [float("inf"), 1.0]}) == '{"a":[null,1.0]}'


def test_true_model_members_are_rebuilt_from_their_zigzag_variables():
    doc = plan_request({"bed": {"length_m": 2, "width_m": 1}, "model": "true", "pop": 6,
                        "gens": 2, "seed": 3, "workers": 1})
    front = designs.front_of(doc)
    chosen = doc["selection"]["index"]
    again = designs.member_plan({**doc, "selection": {"index": None}}, chosen)
    assert again["motions"] == doc["motions"], "the selected member, rebuilt, is the plan"
    for i in range(len(front)):
        plan_from_json(designs.member_plan(doc, i))


def test_ceiling_members_are_rebuilt_by_the_ceiling_planner():
    """The default model's front members: rebuilt from their design vectors with the ceiling
    planner (never as a paper zig-zag), the selected one giving the plan again."""
    doc = plan_request({"bed": {"length_m": 2, "width_m": 2}, "pop": 4, "gens": 1, "seed": 1,
                        "workers": 1})
    assert doc["model"] == "ceiling"
    front = designs.front_of(doc)
    chosen = doc["selection"]["index"]
    again = designs.member_plan({**doc, "selection": {"index": None}}, chosen)
    assert again["motions"] == doc["motions"], "the selected member, rebuilt, is the plan"
    assert again["model"] == "ceiling"
    for key in ("coverage_visible", "path_m", "time_s", "energy_j", "sweep_rad"):
        assert again["ceiling"][key] == pytest.approx(doc["ceiling"][key])
    for i in range(len(front)):
        member = designs.member_plan(doc, i)
        plan = plan_from_json(member)
        assert plan.path_length_m == pytest.approx(front[i]["objectives"]["path_length_m"])
        assert member["zigzag"]["search"] == front[i]["search"]
        if i != chosen:
            assert member["selection"] == {"rule": "operator", "index": i}


def test_a_ceiling_member_the_plan_cannot_rebuild_is_refused():
    doc = plan_request({"bed": {"length_m": 2, "width_m": 2}, "pop": 4, "gens": 1, "seed": 1,
                        "workers": 1})
    front = [dict(m) for m in designs.front_of(doc)]
    front[0]["objectives"] = {**front[0]["objectives"], "time_s": 1.0}
    with pytest.raises(PlanError, match=r"member 0 rebuilt gives time_s.*robot_config"):
        designs.member_plan({**doc, "front": front, "selection": {"index": None}}, 0)
    with pytest.raises(PlanError, match="cannot rebuild a front member of a 'magic' model"):
        designs.member_plan({**doc, "model": "magic", "selection": {"index": None}}, 0)
