"""End to end: `raptor sim` + `raptor run` record a capture; `raptor replay` reproduces it."""

import importlib.util
import json
import os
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
    sim = _start(["sim", "--out", str(tmp_path), "--no-link", "--capture"],
                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        lines = []
        while "ready" not in lines:
            assert time.monotonic() < deadline, lines
            line = sim.stdout.readline()
            assert line, f"raptor sim ended early: {lines}"
            lines.append(line.strip())
        run = _start(["run", "--config", str(tmp_path / "raptor.toml")],
                     stderr=subprocess.PIPE)
        time.sleep(8.0)
        run.send_signal(signal.SIGTERM)
        _, err = run.communicate(timeout=20)
        assert run.returncode == 0, err
    finally:
        os.kill(sim.pid, signal.SIGTERM)
        sim.communicate(timeout=20)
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
