"""`raptor demo --bed-file` / `--unmapped`: options checked before anything starts, the
report's ceiling figures, and a small bed end to end (ceiling planner on the service, world and
geofence on the bed)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raptor.bed import load_bed, rectangle
from raptor.sim.bed_report import event_counts, min_clearance_m, visible_coverage
from raptor.sim.config import runtime_config
from raptor.sim.report import Trajectory
from raptor.sim.world import WorldConfig


def demo(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "raptor", "demo", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize(("args", "option"), [
    (["--bed", "4x2", "--bed-file", "b1-rods-4x2"], "--bed-file"),
    (["--bed-file", "no-such-bed"], "--bed-file"),
    (["--bed-file", "b1-rods-4x2", "--model", "paper"], "--model"),
    (["--bed-file", "b1-rods-4x2", "--model", "true"], "--model"),
    (["--bed-file", "b1-rods-4x2", "--unmapped", "/no/such/file.json"], "--unmapped"),
    (["--bed-file", "b1-rods-4x2", "--replan", "laptop"], "--replan"),
])
def test_bad_bed_options_are_one_line_usage_errors_before_anything_starts(tmp_path, args,
                                                                          option):
    out = tmp_path / "demo"
    proc = demo(*args, "--out", str(out))
    assert proc.returncode == 2
    assert f"error: {option}: " in proc.stderr and "Traceback" not in proc.stderr
    assert not (out / "logs").exists()


def _demo_args(*argv: str):
    import argparse

    from raptor.sim import demo as demo_mod

    p = argparse.ArgumentParser()
    demo_mod.add_arguments(p)
    args = p.parse_args(list(argv))
    demo_mod.check_args(args)
    return args


def test_bed_lxb_asks_the_planner_exactly_as_the_equivalent_bed_file(tmp_path):
    from raptor.sim.demo import bed_label, plan_request_of

    path = tmp_path / "room.json"
    path.write_text(json.dumps({**rectangle(3, 2).to_json(), "name": "room"}))
    by_size, by_file = (plan_request_of(_demo_args(*a)) for a in (["--bed", "3x2"],
                                                                    ["--bed-file", str(path)]))
    assert by_size["model"] == by_file["model"] == "ceiling" and "bed" not in by_size
    assert by_size["bed_file"] == rectangle(3, 2).to_json()
    assert {**by_size, "bed_file": None} == {**by_file, "bed_file": None}
    assert load_bed(path).hash == rectangle(3, 2).hash
    assert bed_label(_demo_args("--bed", "3.0x2")) == "3x2"     # the report's Table 3 key
    paper = plan_request_of(_demo_args("--bed", "3x2", "--model", "paper"))
    assert paper["bed"] == {"length_m": 3.0, "width_m": 2.0} and "bed_file" not in paper


def test_runtime_config_names_the_worlds_bed_file_absolute(tmp_path, monkeypatch):
    bed = tmp_path / "bed.json"
    bed.write_text(load_bed("b1-rods-4x2").canonical_json)
    monkeypatch.chdir(tmp_path)
    world = WorldConfig(bed_file="bed.json", unmapped_file="u.json")
    doc = runtime_config(world, {"roboclaw-front": "a", "roboclaw-back": "b", "hedgehog": "c"},
                         tmp_path / "state")
    assert doc["mission"]["bed_file"] == str(bed)
    assert "unmapped" not in json.dumps(doc)
    shipped = runtime_config(WorldConfig(bed_file="b3-l-shape"),
                             {"roboclaw-front": "a", "roboclaw-back": "b", "hedgehog": "c"},
                             tmp_path / "state")
    assert shipped["mission"]["bed_file"] == "b3-l-shape"
    assert "bed_file" not in runtime_config(WorldConfig(), {"roboclaw-front": "a",
                                                            "roboclaw-back": "b",
                                                            "hedgehog": "c"},
                                            tmp_path / "state")["mission"]


@pytest.mark.parametrize(("argv", "replan", "asks"), [
    (["--bed-file", "b1-rods-4x2"], None, False),
    (["--bed-file", "b1-rods-4x2", "--unmapped", "tests/sim/data/b1-unmapped-box.json"],
     None, True),
    (["--bed-file", "b1-rods-4x2", "--unmapped", "tests/sim/data/b1-unmapped-box.json",
      "--replan", "local"], "local", False),
    (["--bed-file", "b1-rods-4x2", "--replan", "none", "--processes"], "none", False),
    (["--bed-file", "b1-rods-4x2", "--processes"], None, True),
])
def test_demo_replan_reaches_the_robot_config_and_local_stops_the_planner(tmp_path, argv,
                                                                          replan, asks):
    """``--replan`` is the runtime's ``[blocked] replan`` (no section for the default) in
    both layouts, and the planner service stays up only for a robot that asks it."""
    import tomllib

    from raptor.sim.demo import Demo
    from raptor.sim.lockstep import LockstepSetup, write_runtime_config

    args = _demo_args(*argv, "--out", str(tmp_path / "demo"))
    d = Demo(args)
    assert d.asks_planner() is asks
    world = d.world_options()
    assert (world[world.index("--replan") + 1] if "--replan" in world else None) == replan
    setup = LockstepSetup(WorldConfig(), tmp_path / "sim",
                          replan=None if args.replan == "service" else args.replan)
    doc = tomllib.loads(write_runtime_config(setup).read_text())
    assert doc.get("blocked", {}).get("replan") == replan


@pytest.mark.parametrize(("status", "over"), [
    ({"state": "done"}, True), ({"state": "fault"}, True), ({"state": "row"}, False),
    ({"state": "paused", "health": {"blocked": {"replanning": False}}}, True),
    ({"state": "paused"}, True),
    ({"state": "paused", "health": {"blocked": {"replanning": True}}}, False),
    ({"state": "backing", "health": {"blocked": {"replanning": True}}}, False),
])
def test_processes_demo_waits_through_a_replan_pause_and_ends_at_any_other(status, over):
    from raptor.sim.demo import mission_over

    assert mission_over(status) is over


def test_sim_replan_option_is_checked_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "raptor", "sim", "--replan", "laptop",
                           "--out", str(tmp_path / "sim")], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "raptor sim: error: --replan: must be one of service, local, none, got 'laptop'"]


def test_event_counts_split_mapped_contacts_falls_and_each_unmapped_obstacle():
    events = [
        {"event": "collision", "feature": 2, "kind": "rod"},
        {"event": "collision", "feature": 5, "kind": "obstacle", "unmapped": True},
        {"event": "collision", "feature": 5, "kind": "obstacle", "unmapped": True},
        {"event": "collision", "feature": 6, "kind": "obstacle", "unmapped": True},
        {"event": "collision", "feature": 0, "kind": "step", "unmapped": True},
        {"event": "fall", "feature": 3, "kind": "opening"},
    ]
    counts = event_counts(events, n_mapped=5)
    assert counts == {"bed_collisions": 1, "falls": 1,
                      "unmapped_contacts": {"step 0": 1, "unmapped feature 0": 2,
                                            "unmapped feature 1": 1}}


def _line(x0: float, x1: float, y: float, n: int = 200) -> Trajectory:
    xs = np.linspace(x0, x1, n)
    return Trajectory(np.arange(n, dtype=float), xs, np.full(n, y), np.zeros(n))


def test_min_clearance_is_the_exact_body_distance_on_the_truth():
    bed = rectangle(4.0, 2.0)
    clear, part = min_clearance_m(_line(1.5, 2.5, 1.0), bed)
    assert clear == pytest.approx(1.0 - 0.35 / 2, abs=1e-6)
    assert part == "outside the outline"
    near, _ = min_clearance_m(_line(1.5, 3.7, 1.0), bed)
    assert near == pytest.approx(4.0 - 3.7 - 0.39 / 2, abs=1e-6)


def test_visible_coverage_counts_only_what_the_executed_run_swept():
    plan_doc = {"camera": {"height_m": 0.2251, "fov_rad": 0.92412},
                "design": {"x_m": -0.093, "y_m": -0.055, "alpha_rad": 0.754,
                           "beta_rad": 0.687}}
    bed = load_bed("b1-rods-4x2")
    assert visible_coverage(Trajectory(*(np.zeros(0),) * 4), plan_doc, bed) == 0.0
    half = visible_coverage(_line(0.3, 2.0, 0.3), plan_doc, bed)
    full = visible_coverage(_line(0.3, 3.7, 0.3), plan_doc, bed)
    assert 0 < half < full < 0.5
    assert math.isclose(full / half, (3.7 - 0.3) / (2.0 - 0.3), rel_tol=0.2)


@pytest.mark.slow
def test_small_bed_file_demo_done_without_collisions_or_falls(tmp_path):
    out = tmp_path / "demo"
    proc = demo("--bed-file", "b1-rods-4x2", "--pop", "12", "--gens", "3", "--speed", "10",
                "--out", str(out), "--timeout", "300", timeout=500)
    if proc.returncode != 0:
        logs = "".join(f"\n--- {p.name}\n" + p.read_text()[-2500:]
                       for p in sorted((out / "logs").glob("*.log")))
        pytest.fail(f"demo exited {proc.returncode}\n{proc.stdout[-3000:]}{proc.stderr[-2000:]}"
                    f"{logs}")
    report = json.loads((out / "report.json").read_text())
    bed = report["ceiling_bed"]
    assert report["mission_state"] == "done"
    assert bed["name"] == "b1-rods-4x2"
    assert bed["bed_collisions"] == 0 and bed["falls"] == 0 and report["collisions"] == 0
    assert bed["unmapped_contacts"] == {}
    assert abs(bed["visible_coverage_executed"] - bed["visible_coverage_predicted"]) <= 0.01
    assert bed["min_clearance_m"] > 0.0
    assert abs(bed["time_s_measured"] / bed["time_s_predicted"] - 1) < 0.10
    assert bed["energy_j_measured"] > 0 and bed["energy_j_battery_truth"] > 0
    assert bed["row_j_per_m"] > 0 and bed["turn_j_per_rad"] > 0
    assert 'bed_file = "b1-rods-4x2"' in (out / "sim" / "raptor.toml").read_text()
    request = json.loads((out / "plan_request.json").read_text())
    assert request["bed_file"]["name"] == "b1-rods-4x2" and "bed" not in request
    assert "visible coverage executed / predicted" in proc.stdout


@pytest.mark.slow
def test_unmapped_box_is_detected_replanned_around_and_the_mission_done(tmp_path):
    """The box is not in the robot's bed: it is detected, backed off from, marked, and the
    rest replanned locally around it (issue 16), so the mission ends done."""
    out = tmp_path / "demo"
    unmapped = Path(__file__).parent / "data" / "b1-unmapped-box.json"
    proc = demo("--bed-file", "b1-rods-4x2", "--unmapped", str(unmapped), "--pop", "12",
                "--gens", "3", "--speed", "10", "--out", str(out), "--timeout", "120",
                timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    bed = report["ceiling_bed"]
    assert report["mission_state"] == "done"
    assert bed["bed_collisions"] == 0 and bed["falls"] == 0
    assert 1 <= bed["unmapped_contacts"].get("unmapped feature 0", 0) <= 2
    assert "b1-unmapped-box" not in (out / "sim" / "raptor.toml").read_text()
    assert "contacts with unmapped feature 0 (unmapped)" in proc.stdout
