"""``python -m tools.bench`` refuses what it cannot run; the replay bench measures a replay."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_an_unknown_benchmark_is_a_usage_error_naming_the_valid_ones():
    """``--only nonsense`` printed an empty table and exited 0."""
    proc = subprocess.run([sys.executable, "-m", "tools.bench", "--only", "capture", "nonsense"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "'nonsense'" in proc.stderr and "capture" in proc.stderr and "footprint" in proc.stderr
    assert "running" not in proc.stderr and proc.stdout == ""


def test_the_replay_bench_measures_the_phases_of_a_real_replay():
    """``tools.bench.replay`` times ``raptor replay``'s phases in a fresh process: imports,
    reading, the runtime, the report — of a replay that reproduced the recording."""
    proc = subprocess.run([sys.executable, "-m", "tools.bench.replay", "--phases",
                           str(ROOT / "tests" / "captures" / "roboclaw-replug.mcap")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    phases = json.loads(proc.stdout)
    assert phases["reproduced"] is True and phases["ticks"] > 500
    assert 10.0 < phases["span_s"] < 15.0
    assert all(phases[k] > 0 for k in ("imports_s", "read_s", "runtime_s", "report_s"))
    usage = subprocess.run([sys.executable, "-m", "tools.bench.replay"], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    assert usage.returncode == 2 and "usage" in usage.stderr
