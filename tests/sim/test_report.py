"""The demo report's measures, checked against the planner's own true-coverage implementation."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from raptor.footprint.camera import CameraModel
from raptor.footprint.true_model import evaluate_plan_coverage
from raptor.plan import Rotate, Straight, plan_from_json
from raptor.sim.report import Trajectory, load_truth, position_errors, trajectory_coverage


@pytest.fixture(scope="module")
def plan_doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "plan.json"
    subprocess.run([sys.executable, "-m", "raptor", "plan", "--bed", "2x2", "--model", "paper",
                    "--design", "0,-0.0999,0.0,0.6", "--out", str(out)],
                   check=True, capture_output=True)
    return json.loads(out.read_text())


def _sample(plan) -> Trajectory:
    """Dense poses along a plan's motions, as a perfect robot would drive them."""
    rows, t = [], 0.0
    x, y, yaw = plan.start.x_m, plan.start.y_m, plan.start.yaw_rad
    for m in plan.motions:
        if isinstance(m, Straight):
            yaw = m.heading_rad
            n = max(2, int(m.length_m / 0.005))
            for s in np.linspace(0, 1, n):
                x = m.from_m[0] + s * (m.to_m[0] - m.from_m[0])
                y = m.from_m[1] + s * (m.to_m[1] - m.from_m[1])
                rows.append((t, x, y, yaw))
                t += 0.01
        elif isinstance(m, Rotate):
            delta = math.remainder(m.heading_rad - yaw, math.tau)
            for s in np.linspace(0, 1, max(2, int(abs(delta) / 0.01))):
                rows.append((t, x, y, yaw + s * delta))
                t += 0.01
            yaw = m.heading_rad
    a = np.array(rows)
    return Trajectory(a[:, 0], a[:, 1], a[:, 2], a[:, 3])


def test_coverage_of_a_perfectly_driven_plan_matches_the_planners_measure(plan_doc):
    plan = plan_from_json(plan_doc)
    d = plan_doc["design"]
    cam = CameraModel(**plan_doc["camera"])
    mount = (d["x_m"], d["y_m"], d["alpha_rad"], d["beta_rad"])
    expected = evaluate_plan_coverage(plan, cam, mount)
    fraction, missed, covered = trajectory_coverage(_sample(plan), plan_doc)
    assert covered.shape == expected.covered.shape
    assert fraction == pytest.approx(expected.coverage_fraction, abs=0.005)
    assert missed == pytest.approx((1 - fraction) * 4.0)


def test_an_offset_trajectory_covers_differently(plan_doc):
    traj = _sample(plan_from_json(plan_doc))
    shifted = Trajectory(traj.t_s, traj.x_m, traj.y_m + 0.3, traj.yaw_rad)
    assert trajectory_coverage(shifted, plan_doc)[0] < trajectory_coverage(traj, plan_doc)[0]


def test_position_errors_interpolate_truth_in_time():
    truth = Trajectory(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.zeros(2), np.zeros(2))
    fused = Trajectory(np.array([0.5, 2.0]), np.array([0.5, 9.0]), np.array([0.1, 0.0]),
                       np.zeros(2))
    assert position_errors(fused, truth) == pytest.approx([0.1])


def test_truth_loader_skips_a_torn_last_line(tmp_path):
    p = tmp_path / "truth.jsonl"
    p.write_text('{"t_s": 1.0, "x_m": 1, "y_m": 2, "yaw_rad": 0}\n{"t_s": 1.02, "x_')
    assert len(load_truth(p)) == 1


def _figures(**kw):
    base = {"mission_state": "done", "mission_reason": "", "planned_path_m": 7.0,
            "executed_path_m": 7.1, "mission_time_s": 93.0, "true_coverage_fraction": 0.99,
            "predicted_coverage_fraction": 0.99, "area_missed_m2": 0.01, "ekf_rms_m": 0.003,
            "ekf_max_m": 0.02, "final_pose_error_m": 0.001, "collisions": 0, "wall_s": 40.0,
            "speed": 5.0, "capture": "out/demo/sim/captures", "paper_table3": None}
    return {**base, **kw}


def test_a_faulted_demo_says_why_and_what_to_try():
    from raptor.sim.report import advice, format_report

    r = _figures(mission_state="fault",
                 mission_reason="control loop off its 20 ms schedule for 1.01 s")
    r["advice"] = advice(r, lockstep=False)
    text = format_report(r)
    assert "mission ended fault: control loop off its 20 ms schedule for 1.01 s" in text
    assert "without --processes" in text and "lower --speed" in text
    r = _figures(mission_state="fault", mission_reason="main battery 10.20 V below the cut-off")
    assert "battery" in advice(r, lockstep=True)[0]


def test_a_slowed_lockstep_run_says_how_fast_it_ran_and_names_the_drive_path():
    from raptor.sim.report import advice, format_report

    r = _figures(achieved_speed=1.5, clock="lockstep, paced virtual x5")
    r["advice"] = advice(r, lockstep=True)
    text = format_report(r)
    assert "speed asked / achieved [x real time]" in text and "5 / 1.50" in text
    assert "ran at x1.50 instead of x5" in text
    assert "planned drive path [m]" in text and "mission ended" not in text
    assert advice(_figures(achieved_speed=4.8), lockstep=True) == []


def test_a_ceiling_run_does_not_set_the_rectangle_against_the_visible_prediction():
    """On B3 the bounding rectangle's coverage (80.77 %, voids counted as target) stood as
    "true coverage, executed" above the plan's visible-target prediction (99.61 %)."""
    from raptor.sim.report import format_report

    plain = format_report(_figures())
    assert "true coverage, executed [%]" in plain and "true coverage, predicted [%]" in plain
    bed = {"name": "b3-l-shape", "target_is_rectangle": False, "visible_coverage_executed": 0.9959,
           "visible_coverage_predicted": 0.9961, "bed_collisions": 0, "falls": 0,
           "min_clearance_m": 0.043, "min_clearance_part": "rod", "time_s_measured": 918.8,
           "time_s_predicted": 911.6, "energy_j_measured": 4933.0,
           "energy_j_battery_truth": 4933.0, "energy_j_predicted": 4838.2,
           "row_j_per_m": 26.27, "turn_j_per_rad": 12.3, "unmapped_contacts": {}}
    text = format_report(_figures(ceiling_bed=bed))
    assert "true coverage" not in text
    assert "bounding rectangle seen, executed [%]" in text
    assert "visible coverage executed / predicted [%]  99.59 / 99.61" in text
    on_rectangle = format_report(_figures(ceiling_bed={**bed, "target_is_rectangle": True}))
    assert "true coverage, executed [%]" in on_rectangle
