"""Stopping `raptor sim` and `raptor demo` cleanly, one writer per folder, options checked
first — as a user meets them: subprocesses, signals sent as a terminal sends them."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

RAPTOR = [sys.executable, "-m", "raptor"]


def env() -> dict[str, str]:
    root = str(Path(__file__).resolve().parents[2])
    return {**os.environ, "PYTHONPATH": root, "PYTHONUNBUFFERED": "1"}


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            parents[int(d)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def alive(pids: set[int]) -> set[int]:
    out = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.add(p)
    return out


def start_sim(out: str, cwd: Path) -> tuple[subprocess.Popen, dict[str, str]]:
    proc = subprocess.Popen([*RAPTOR, "sim", "--out", out, "--bed", "2x2"], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env(), start_new_session=True)
    lines: dict[str, str] = {}
    assert proc.stdout is not None
    for line in proc.stdout:
        key, _, value = line.strip().partition(" ")
        lines[key] = value
        if key == "ready":
            return proc, lines
    raise AssertionError(f"sim ended: {proc.stderr.read() if proc.stderr else ''}")


def test_sim_paths_are_absolute_names_its_robot_locks_its_folder_and_stops_on_ctrl_c(tmp_path):
    proc, lines = start_sim("rel/out", tmp_path)
    try:
        assert lines["robot"] == "raptor-sim"
        for key in ("roboclaw-front", "roboclaw-back", "hedgehog", "config"):
            assert os.path.isabs(lines[key]), key
        text = Path(lines["config"]).read_text()
        assert str(tmp_path / "rel" / "out" / "dev" / "hedgehog") in text
        assert str(tmp_path / "rel" / "out" / "state") in text
        second = subprocess.run([*RAPTOR, "sim", "--out", "rel/out"], cwd=tmp_path,
                                capture_output=True, text=True, env=env(), timeout=60)
        assert second.returncode == 2
        assert f"in use by raptor sim --out rel/out --bed 2x2 (pid {proc.pid}" in second.stderr
        assert "Traceback" not in second.stderr
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(10) == 130
        assert time.monotonic() - t0 < 2.0
        assert not os.path.exists(lines["hedgehog"])
    finally:
        if proc.poll() is None:
            proc.kill()
    # the lock went with the process: the folder is free again
    again, _ = start_sim("rel/out", tmp_path)
    again.send_signal(signal.SIGTERM)
    assert again.wait(10) == 130


@pytest.mark.parametrize("option, value", [("--pop", "0"), ("--gens", "0"),
                                           ("--timeout", "0"), ("--speed", "0"),
                                           ("--bed", "4by2"),
                                           ("--out", "/proc/raptor-demo")])
def test_demo_checks_every_option_before_it_starts(tmp_path, option, value):
    out = tmp_path / "demo"
    proc = subprocess.run([*RAPTOR, "demo", "--out", str(out), option, value],
                          capture_output=True, text=True, env=env(), timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"raptor demo: error: {option}") and "Traceback" not in \
        proc.stderr
    assert not out.exists()  # nothing started, nothing written


def test_demo_ctrl_c_while_planning_exits_130_and_leaves_no_process(tmp_path):
    out = tmp_path / "demo"
    # a long plan: the interrupt comes while the planner service's workers are busy
    demo = subprocess.Popen([*RAPTOR, "demo", "--out", str(out), "--bed", "4x2", "--pop",
                             "200", "--gens", "200"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env(),
                            start_new_session=True)
    try:
        assert demo.stdout is not None
        for line in demo.stdout:
            if "planning the" in line:
                break
        time.sleep(3.0)
        second = subprocess.run([*RAPTOR, "demo", "--out", str(out), "--bed", "2x2"],
                                capture_output=True, text=True, env=env(), timeout=60)
        assert second.returncode == 2
        assert f"is in use by raptor demo --out {out}" in second.stderr
        assert f"(pid {demo.pid}," in second.stderr
        below = descendants(demo.pid)
        assert len(below) >= 3  # router, planner service and its workers, raptor ctl
        t0 = time.monotonic()
        os.killpg(demo.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        _, err = demo.communicate(timeout=15)
        assert demo.returncode == 130
        assert time.monotonic() - t0 < 4.0
        assert "interrupted while planning" in err and "no report written" in err
        assert "Traceback" not in err
        time.sleep(0.5)
        assert alive(below) == set()
    finally:
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)


@pytest.mark.slow
def test_demo_sigterm_mid_mission_stops_runtime_and_children_and_exits_130(tmp_path):
    out = tmp_path / "demo"
    demo = subprocess.Popen([*RAPTOR, "demo", "--out", str(out), "--bed", "2x2", "--pop", "8",
                             "--gens", "2", "--speed", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env(),
                            start_new_session=True)
    try:
        assert demo.stdout is not None
        for line in demo.stdout:
            if "mission row" in line:
                break
        else:
            pytest.fail(f"no mission: {demo.stderr.read() if demo.stderr else ''}")
        below = descendants(demo.pid)
        assert below  # the router at least
        t0 = time.monotonic()
        demo.send_signal(signal.SIGTERM)
        _, err = demo.communicate(timeout=20)
        assert demo.returncode == 130
        assert time.monotonic() - t0 < 4.0
        assert "interrupted while running the mission" in err and "Traceback" not in err
        assert "a partial capture" in err
        time.sleep(0.5)
        assert alive(below) == set()
    finally:
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)
