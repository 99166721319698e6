"""``python -m tools.bench`` refuses what it cannot run before running anything."""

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
