"""`raptor demo` end to end: router and planner service as processes, world and runtime in
lockstep on a paced virtual clock (the default)."""

import json
import subprocess
import sys

import matplotlib.image as mpimg
import pytest

from raptor.capture.reader import read_capture
from raptor.plan import load_plan


@pytest.mark.slow
def test_short_demo_completes_with_coverage_and_path_in_bounds(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "raptor", "demo", "--bed", "2x2", "--speed", "5",
         "--pop", "8", "--gens", "2", "--out", str(out), "--timeout", "240"],
        capture_output=True, text=True, timeout=400)
    if proc.returncode != 0:
        logs = "".join(f"\n--- {p.name}\n" + p.read_text()[-2500:]
                       for p in sorted((out / "logs").glob("*.log")))
        pytest.fail(f"demo exited {proc.returncode}\n{proc.stdout[-3000:]}{proc.stderr[-2000:]}"
                    f"{logs}")
    report = json.loads((out / "report.json").read_text())
    assert report["mission_state"] == "done"
    assert report["clock"].startswith("lockstep")
    assert 0 < report["achieved_speed"] <= 5.0 * 1.05
    assert "rows done" in proc.stdout and "row None" not in proc.stdout
    assert abs(report["executed_path_m"] / report["planned_path_m"] - 1) < 0.05
    assert report["true_coverage_fraction"] >= report["predicted_coverage_fraction"] - 0.03
    assert report["ekf_rms_m"] < 0.05
    assert report["final_pose_error_m"] < 0.08
    assert report["collisions"] == 0
    for png in report["plots"]:
        assert mpimg.imread(png).shape[0] > 100
    load_plan(out / "plan.json")
    capture = read_capture(report["capture"])
    assert not capture.problems
    assert {"roboclaw_front", "roboclaw_back", "hedgehog"} <= set(capture.ports)
    assert any(r.topic == "/pose" for r in capture.json)
    assert (out / "sim" / "truth.jsonl").stat().st_size > 1000
    assert "Raptor" in proc.stdout and "paper Table 3" in proc.stdout
