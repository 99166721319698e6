"""Issue 16's scenarios: what the bed file does not show — boxes and a rod on planned rows,
found by the blocked detector, marked, and driven round after a replan: ``raptor demo
--unmapped`` keeps its planner service running, so the robot asks it first and falls back to
the local replan when it does not answer.

Both run ``raptor demo`` (planner, simulator and runtime in lockstep on virtual time, so a
loaded host makes them slower, not different — the campaign's real-time bed harness starves on
a busy machine and a detour is about driving, not timing) and are judged on
:func:`tools.faults.unmapped_figures.run_figures`:

* ``unmapped-box`` (short set): B1 (``b1-rods-4x2``, planned with ``--pop 12 --gens 3``) with
  ``tests/sim/data/b1-unmapped-box.json`` (a 8 × 8 cm box on row 1), ``--speed 10``;
* ``unmapped-b3`` (long set): ``raptor demo --bed-file b3-l-shape --unmapped
  tests/sim/data/b3-unmapped.json`` (two 0.3 × 0.3 m boxes and a 1 cm rod; 10–25 min wall).

Verdicts: the mission ``done``; every obstacle touched is detected (a back-off after its first
contact within :data:`LATENCY_S`) with at most :data:`MAX_CONTACTS` contacts; no more
back-offs than obstacles touched (no false detection); no fall; no push
(contact while not backing off) longer than :data:`LATENCY_S`; visible coverage of what the
marks leave seeable ≥ :data:`COVERAGE_MIN` (issue 16's 98 %).
"""

from __future__ import annotations

import asyncio
import os
import sys

from tools.faults.bed import ROOT
from tools.faults.scenarios import Context, Scenario, ScenarioFn
from tools.faults.unmapped_figures import run_figures
from tools.faults.verdict import Result

#: detection within 0.5 s of first contact, plus one control tick (the detector runs in it)
LATENCY_S = 0.52
MAX_CONTACTS = 2
COVERAGE_MIN = 0.98
DATA = ROOT / "tests" / "sim" / "data"


def demo_scenario(bed_file: str, unmapped: str, *extra: str, timeout_s: int) -> ScenarioFn:
    """A scenario running ``raptor demo`` on ``bed_file`` with ``unmapped`` (under
    tests/sim/data) and judging it; see the module docstring."""
    async def fn(ctx: Context, res: Result) -> None:
        out = ctx.dir(res)
        out.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "raptor", "demo", "--bed-file", bed_file, "--unmapped",
               str(DATA / unmapped), *extra, "--timeout", str(timeout_s),
               "--out", str(out / "demo")]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        with (out / "demo.log").open("wb") as log:
            proc = await asyncio.create_subprocess_exec(*cmd, stdout=log, stderr=log, env=env,
                                                        cwd=str(ROOT))
            try:
                code = await proc.wait()
            except asyncio.CancelledError:
                proc.terminate()
                await proc.wait()
                raise
        res.metrics["demo_exit"] = code
        if not (out / "demo" / "report.json").is_file():
            res.error = f"raptor demo exited {code} without a report (see {out / 'demo.log'})"
            return
        f = run_figures(out / "demo", DATA / unmapped)
        res.metrics.update(f)
        contacts = {k: v for k, v in f["contacts"].items() if v}
        latency = f["latency_s"]
        res.check("mission", f["mission"] == "done", f"ended {f['mission']!r}")
        res.check("detected", bool(latency) and all(
            v is not None and v <= LATENCY_S for v in latency.values()),
            f"latency from first contact per obstacle {latency} (limit {LATENCY_S} s)")
        res.check("contacts", all(n <= MAX_CONTACTS for n in contacts.values()),
                  f"contacts per obstacle {contacts}")
        res.check("no false detection", f["detections"] <= len(contacts),
                  f"{f['detections']} back-offs for {len(contacts)} obstacles touched")
        res.check("no fall", not f["falls"], f"{f['falls']} falls")
        res.check("no push", f["longest_push_s"] <= LATENCY_S,
                  f"longest push {f['longest_push_s']:.2f} s")
        cov = f["reachable_coverage"]
        res.check("coverage", cov >= COVERAGE_MIN,
                  f"visible coverage of what remains seeable {100 * cov:.2f} % "
                  f"(threshold {100 * COVERAGE_MIN:.0f} %)")
        res.outcome = f"{f['mission']}, {f['detections']} back-off(s), {f['marks']} mark(s)"
        res.figure = (f"coverage {100 * cov:.2f} % of the seeable; latency "
                      + ", ".join(f"{v:.2f} s" if v is not None else "none"
                                  for v in latency.values())
                      + f"; {f['mission_time_s']:.0f} s, {f['executed_path_m']:.1f} m")
    return fn


SCENARIOS: list[Scenario] = [
    Scenario("unmapped-box", "10 unmapped", "B1 with an unmapped 8 cm box on row 1 (raptor "
             "demo, replanned)",
             demo_scenario("b1-rods-4x2", "b1-unmapped-box.json", "--pop", "12", "--gens", "3",
                           "--speed", "10", timeout_s=600)),
    Scenario("unmapped-b3", "10 unmapped", "B3 with two unmapped boxes and a rod "
             "(raptor demo, replanned)",
             demo_scenario("b3-l-shape", "b3-unmapped.json", timeout_s=3300), short=False),
]
