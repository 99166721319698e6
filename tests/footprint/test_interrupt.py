"""`raptor plan --model true` stops on the first Ctrl-C or SIGTERM: exit 130 / 143 within
2 s, one line saying what was not written, no traceback, no worker process left."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.footprint.proctree import alive, signal_and_wait, wait_for_descendants

ROOT = Path(__file__).resolve().parents[2]


def _start(tmp_path: Path, bed: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-m", "raptor", "plan", *bed,
            "--pop", "40", "--gens", "500", "--workers", "2",
            "--out", str(tmp_path / "plan.json"), "--plots", str(tmp_path / "plots")]
    # a session of its own, so that a signal to its group is what a terminal's Ctrl-C does
    return subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _kill_if_alive(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _assert_stopped_cleanly(proc: subprocess.Popen, sig: int, code: int, out: str, err: str,
                            took: float, tmp_path: Path, workers: list[int]) -> None:
    """Exit ``code`` within 2 s, no traceback, the last line names the signal and the plan not
    written, nothing written, no worker left."""
    assert proc.returncode == code, err
    assert took < 2.0
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"raptor plan: interrupted ({signal.Signals(sig).name}) after")
    assert f"not written: --out {tmp_path / 'plan.json'}" in last
    assert out == "" and not (tmp_path / "plan.json").exists()
    time.sleep(0.3)
    assert alive(workers) == []


@pytest.mark.parametrize(("sig", "to_group", "code", "bed"), [
    # Ctrl-C: the whole foreground group
    (signal.SIGINT, True, 130, ["--bed", "4x2", "--model", "true"]),
    # kill PID / systemd stop: the main process
    (signal.SIGTERM, False, 143, ["--bed", "4x2", "--model", "true"]),
    (signal.SIGINT, True, 130, ["--bed-file", "b3-l-shape"]),    # the ceiling planner
    (signal.SIGTERM, False, 143, ["--bed", "4x2"]),              # the ceiling planner
])
def test_first_signal_stops_the_plan_and_its_workers(tmp_path, sig, to_group, code, bed):
    proc = _start(tmp_path, bed)
    try:
        workers = wait_for_descendants(proc.pid, 2, 20.0)
        assert len(workers) >= 2, proc.stderr.read() if proc.poll() is not None else workers
        time.sleep(1.0)                 # inside the search, workers evaluating
        out, err, took = signal_and_wait(proc, sig, to_group)
    finally:
        _kill_if_alive(proc)
    _assert_stopped_cleanly(proc, sig, code, out, err, took, tmp_path, workers)


def test_unwritable_outputs_are_refused_before_the_search(tmp_path, capsys):
    from raptor.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("")
    cases = [
        (["--out", str(blocker / "plan.json")], "--out", f"{blocker} is not a directory"),
        (["--out", str(tmp_path)], "--out", "it is a directory"),
        (["--plots", str(blocker)], "--plots", "it is a file"),
        (["--coverage-plot", str(blocker / "x" / "map.png")], "--coverage-plot",
         f"{blocker} is not a directory"),
        (["--out", "/proc/no/such/plan.json"], "--out", "No such file or directory"),
    ]
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        cases.append((["--out", str(locked / "plan.json")], "--out", "Permission denied"))
    for extra, option, why in cases:
        t0 = time.monotonic()
        argv = ["plan", "--model", "true", "--pop", "200", "--gens", "500", *extra]
        assert main(argv) == 2
        assert time.monotonic() - t0 < 1.0         # refused at once, not after the search
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"raptor plan: error: {option}: cannot write")
        assert why in err[0]
    assert not any(tmp_path.glob("**/*.png"))


def test_folders_made_for_an_interrupted_run_are_removed(tmp_path):
    from raptor.footprint.cli import _remove_empty, check_writable

    created = check_writable("--out", tmp_path / "a" / "b" / "plan.json", directory=False)
    assert created == [tmp_path / "a", tmp_path / "a" / "b"] and (tmp_path / "a" / "b").is_dir()
    _remove_empty(created)
    assert not (tmp_path / "a").exists()


def _wait_for_line(proc: subprocess.Popen, text: str, timeout_s: float) -> list[str]:
    """stderr lines up to and including the first containing ``text`` (or all by the timeout)."""
    import select

    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        ready, _, _ = select.select([proc.stderr], [], [], 0.2)
        if ready:
            lines.append(proc.stderr.readline())
            if text in lines[-1]:
                break
    return lines


@pytest.mark.parametrize(("sig", "to_group", "code"), [
    (signal.SIGINT, True, 130), (signal.SIGTERM, False, 143)])
def test_the_refinement_stops_on_the_first_signal_too(tmp_path, sig, to_group, code):
    """Interrupted in the local refinement after NSGA-II (its progress line seen), with a
    budget it could not finish in the test's life: the same exit, line and clean-up."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-m", "raptor", "plan", "--bed", "3x2", "--pop", "6", "--gens", "1",
            "--refine", "100000", "--workers", "2", "--out", str(tmp_path / "plan.json")]
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        before = _wait_for_line(proc, "planning: refine ", 60.0)
        assert before and "planning: refine " in before[-1], "".join(before)
        workers = wait_for_descendants(proc.pid, 2, 5.0)
        assert len(workers) >= 2
        time.sleep(1.0)                              # a few batches into the refinement
        out, err, took = signal_and_wait(proc, sig, to_group)
    finally:
        _kill_if_alive(proc)
    _assert_stopped_cleanly(proc, sig, code, out, err, took, tmp_path, workers)
