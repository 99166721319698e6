"""The battery-swap scenario: its ground-truth row count, its motors check, and (slow) the
whole B1 run — stop for a swap, restart, resume, done — judged by the campaign's verdict."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raptor.plan import plan_from_json
from tools.faults.battery_swap import _moving_while_stopped_s, judge, rows_driven
from tools.faults.bed import zigzag_plan
from tools.faults.verdict import Result

ROOT = Path(__file__).resolve().parents[2]


def drive(plan, motions, speed=0.2, dt=0.02):
    """A truth trace (t, x, y, yaw, v) along the given straight motions of ``plan``."""
    rows, t = [], 0.0
    for i in motions:
        m = plan.motions[i]
        (ax, ay), (bx, by) = m.from_m, m.to_m
        yaw = math.atan2(by - ay, bx - ax)
        for f in np.linspace(0, 1, max(2, int(m.length_m / (speed * dt)))):
            rows.append((t, ax + f * (bx - ax), ay + f * (by - ay) + 0.01, yaw, speed))
            t += dt
    return np.array(rows)


def test_rows_driven_counts_a_row_once_most_of_it_was_driven_along():
    plan = plan_from_json(zigzag_plan(3.0, 2.0, 3))
    rows = [i for i, m in enumerate(plan.motions) if getattr(m, "row", None) is not None]
    assert rows_driven(plan, drive(plan, rows)) == {0, 1, 2}
    assert rows_driven(plan, drive(plan, rows[:2])) == {0, 1}
    part = drive(plan, rows[2:])
    assert rows_driven(plan, part[: len(part) // 3]) == set()     # a third of row 2
    still = part.copy()
    still[:, 4] = 0.0                                              # parked on its line
    assert rows_driven(plan, still) == set()
    back = part.copy()
    back[:, 3] += math.pi                                          # along it, the other way
    assert rows_driven(plan, back) == set()


def test_moving_in_a_stopped_state_counts_beyond_the_braking_grace():
    samples = [(0.02 * i, "row", 0.2, 0.2, False) for i in range(50)]
    samples += [(1.0 + 0.02 * i, "paused", 0.2 if i < 40 else 0.0, 0.0, True)
                for i in range(200)]
    assert _moving_while_stopped_s(samples) == 0.0                  # braked within 0.8 s
    samples += [(5.0 + 0.02 * i, "paused", 0.01, 0.0, True) for i in range(100)]
    assert _moving_while_stopped_s(samples) == pytest.approx(1.98, abs=0.03)


@pytest.mark.slow
def test_b1_stops_for_a_swap_resumes_across_a_restart_and_finishes(tmp_path):
    out = tmp_path / "swap"
    proc = subprocess.run([sys.executable, "-m", "tools.faults.battery_swap", "--case", "short",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = Result("battery-swap-b1", "7 battery", "worn pack")
    judge(res, json.loads((out / "result.json").read_text()), proc.stdout + proc.stderr)
    assert res.passed, res.failures()
    m = res.metrics
    assert m["rows_twice"] == [] and m["stopped_row"] is not None
    assert m["resume_status"] == f"start, resuming at motion {m['stop_after_motion'] + 1}"
    assert 0 < m["mission_to_stop_s"] < m["mission_s"]
