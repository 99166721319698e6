"""End to end: `raptor sim` + `raptor run` record a capture; `raptor replay` reproduces it."""

import importlib.util
import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("raptor.runtime.app") is None
                       or importlib.util.find_spec("raptor.sim.cli") is None,
                       reason="needs raptor.runtime and raptor.sim"),
]


def _start(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "raptor", *args], cwd=ROOT, text=True, **kw)


def test_a_recorded_runtime_run_replays_byte_exact(tmp_path):
    # a loaded machine takes seconds to import and start: a SIGTERM before the runtime's
    # handler is installed kills it (-15); wait for its first pose, then record a while
    _record(tmp_path, [], [], "; ready")
    out = subprocess.run([sys.executable, "-m", "raptor", "replay", str(tmp_path / "captures"),
                          "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    report = json.loads(out.stdout)
    assert report["divergence"] is None, report["divergence"]
    assert report["ticks"]["replayed"] == report["ticks"]["recorded"] > 100
    for port, r in report["ports"].items():
        assert r["tx_bytes_matched"] == r["tx_bytes_recorded"], port
        assert r["complete"], port  # every rx byte served, but what came while stopping
    assert report["ticks"]["differing"] == 0, report["ticks"]["first_differing"]
    assert out.returncode == 0, out.stderr


def _record(tmp_path: Path, sim_args: list[str], run_args: list[str], started: str) -> None:
    """``raptor sim --capture`` and ``raptor run`` beside it: once the runtime printed
    ``started``, record 5 s more and stop both; a failed wait leaves no process behind."""
    sim = _start(["sim", "--out", str(tmp_path), "--no-link", "--capture", *sim_args],
                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    run = None
    try:
        deadline = time.monotonic() + 30
        lines: list[str] = []
        while "ready" not in lines:
            assert time.monotonic() < deadline, lines
            line = sim.stdout.readline()
            assert line, f"raptor sim ended early: {lines}"
            lines.append(line.strip())
        run = _start(["run", "--config", str(tmp_path / "raptor.toml"), *run_args],
                     stderr=subprocess.PIPE)
        _wait_for_line(run, started, timeout_s=60)
        time.sleep(5.0)
        run.send_signal(signal.SIGTERM)
        _, err = run.communicate(timeout=20)
        assert run.returncode == 0, err
    finally:
        if run is not None and run.poll() is None:
            run.kill()
            run.communicate()
        os.kill(sim.pid, signal.SIGTERM)
        sim.communicate(timeout=20)


def _wait_for_line(proc: subprocess.Popen, text: str, timeout_s: float) -> None:
    """Reads the raw pipe: a buffered ``readline`` may pull several lines into Python's buffer
    at once, and ``select`` on the descriptor then waits for bytes that already arrived."""
    deadline = time.monotonic() + timeout_s
    fd = proc.stderr.fileno()
    seen = b""
    while text.encode() not in seen:
        left = deadline - time.monotonic()
        assert left > 0 and proc.poll() is None, seen.decode(errors="replace")
        if select.select([fd], [], [], left)[0]:
            seen += os.read(fd, 65536)


def _recorded_plan(tmp_path: Path) -> tuple[Path, str]:
    """The plan of the mission-2x2 fixture and its start pose, for ``raptor sim --start``."""
    from raptor.capture.reader import read_capture

    cap = read_capture([str(ROOT / "tests" / "captures" / "mission-2x2.mcap")])
    plan = next(j.obj["plan"] for j in cap.json if j.topic == "/plan")
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan))
    s = plan["start"]
    return path, f"{s['x_m']},{s['y_m']},{math.remainder(s['yaw_rad'], math.tau)}"


def test_a_mission_recorded_at_speed_3_replays_bit_for_bit(tmp_path):
    """At a speed that is not a power of two the scaled clock's times were not whole ns, so
    the stamps a replay served differed from the recorded ones in their last bits (poses and
    commands 1e-13 apart); and a run stopped while its loop was late shut down early in the
    replay. Recorded by the real sim and runtime while driving, replayed exactly: every tick,
    every pose, every tx byte, exit 0. Since the 25 Hz energy polling a loaded recording also
    times out replies more often: a timeout the starved recording ran late, after a tick that
    had come due first, is replayed as late (the tap records when a read was given up)."""
    plan, start = _recorded_plan(tmp_path)
    _record(tmp_path, ["--speed", "3", "--bed", "2x2", "--start", start],
            ["--plan", str(plan), "--start", "--speed", "3"], "-> row")  # driving its first row
    out = subprocess.run([sys.executable, "-m", "raptor", "replay", str(tmp_path / "captures"),
                          "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    report = json.loads(out.stdout)
    assert report["divergence"] is None, report["divergence"]
    assert report["ticks"]["differing"] == 0, report["ticks"]["first_differing"]
    traj = report["trajectory"]
    assert traj["path_m"] > 0.3, traj  # it drove
    assert traj["compared"] == traj["recorded_poses"] > 50
    assert traj["max_diff_from_recorded_m"] == 0.0, traj
    assert out.returncode == 0, out.stdout[-2000:]
