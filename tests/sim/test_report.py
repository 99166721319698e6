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
