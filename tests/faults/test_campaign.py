"""The fault campaign's own harness: the fuzzer finds what it must find, a scenario runs end to
end through ``tools/faults/run``, and the table is written as markdown and JSON."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools.faults import fuzz as F
from tools.faults.campaign import commit_label, markdown
from tools.faults.verdict import Result

ROOT = Path(__file__).resolve().parents[2]


def test_fuzz_reports_crashes_and_hangs_not_allowed_errors():
    def case(rng):
        k = rng.randrange(3)
        if k == 0:
            raise ValueError("allowed")
        if k == 1:
            raise KeyError("a crash")

    out = F.fuzz("toy", 300, 1, case, (ValueError,))
    assert out.cases <= 300 and out.crashes and "KeyError" in out.crashes[0]
    assert out.clear_errors > 0

    def hang(rng):
        if rng.random() < 0.5:
            time.sleep(10)

    F_HANG = F.HANG_S
    try:
        F.HANG_S = 0.01
        out = F.fuzz("hang", 4, 1, hang, ())
    finally:
        F.HANG_S = F_HANG
    assert out.hangs and not out.crashes


def test_mutations_are_reproducible_and_change_the_input():
    import random

    data = bytes(range(64))
    a = [F.mutate(random.Random(f"s:{i}"), data, [data]) for i in range(50)]
    b = [F.mutate(random.Random(f"s:{i}"), data, [data]) for i in range(50)]
    assert a == b and sum(x != data for x in a) > 40
    doc = {"a": {"b": [1, 2, {"c": 3}]}, "d": "x"}
    assert F.mutate_doc(random.Random(3), doc) != doc and doc["a"]["b"][2] == {"c": 3}


def test_every_fuzz_target_survives_a_small_run(tmp_path):
    async def go():
        bad = {}
        for name, _n, case, allowed, check in F.targets(300, tmp_path):
            out = F.fuzz(name, 150, 7, case, allowed, check)
            if out.crashes or out.hangs:
                bad[name] = out.crashes + out.hangs
        return bad

    assert asyncio.run(go()) == {}


def test_markdown_table_names_failures():
    ok = Result("a", "1 g", "a fault", "done", "1.0 s")
    ok.check("mission", True)
    bad = Result("b", "2 g", "b | fault", "fault", "n/a")
    bad.check("motors", False, "wheels turned 2.00 s in a stopped state")
    text = markdown([ok, bad], {"size": "short", "date": "today", "commit": "abc",
                                "speed": 2.0, "wall_s": 3.0})
    assert "1/2 passed" in text and "| `a` |" in text and "b \\| fault" in text
    assert "**FAIL**: motors: wheels turned" in text


@pytest.mark.slow
def test_one_scenario_end_to_end_through_the_run_script(tmp_path):
    """The real thing, smallest: a controller unplugged for 2 s mid-row."""
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "faults" / "run"), "--short",
                           "--only", "unplug-2s", "--out", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    table = json.loads((tmp_path / "faults.json").read_text())
    (row,) = table["results"]
    assert row["id"] == "unplug-2s"
    assert proc.returncode == (0 if row["passed"] else 1)
    assert (tmp_path / "faults.md").read_text().count("`unplug-2s`") == 1
    checks = {c["name"]: c for c in row["checks"]}
    assert {"mission", "motors", "safe stop", "capture", "journal", "pose", "crash"} <= set(checks)
    assert checks["safe stop"]["ok"], checks["safe stop"]
    assert checks["motors"]["ok"] and checks["crash"]["ok"] and checks["capture"]["ok"]


def test_usage_errors_exit_2(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "faults" / "run"), "--short",
                           "--speed", "50"], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "--speed" in proc.stderr
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "faults" / "run"), "--short",
                           "--only", "nope", "--out", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "nope" in proc.stderr


def test_the_commit_is_the_one_the_campaign_started_on():
    assert commit_label("abc1234", "abc1234") == "abc1234"
    assert commit_label("abc1234", "def5678") == "abc1234 (tree at the end: def5678)"
