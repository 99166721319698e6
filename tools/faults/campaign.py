"""The fault campaign: run every scenario, print the table, write it as markdown and JSON.

``tools/faults/run --short`` (CI: the short bed, a subset, small fuzz sizes) or ``--long`` (the
2 × 2 m bed with four rows, every scenario, ≥ 100 000 fuzz cases per target). Exit status 0 when
every scenario passed, 1 otherwise, 2 for a usage error. Mission scenarios run one after another
on one scaled event loop (``--speed K``), each with its own simulated world and ``raptor run``
process; see :mod:`tools.faults.bed` for why.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import time
import traceback
from pathlib import Path

from raptor.clock import ClockSpec
from raptor.clock import run as run_on_clock
from tools.faults.verdict import Result

ROOT = Path(__file__).resolve().parents[2]


def all_scenarios():
    from tools.faults import battery_swap, fuzz, linkfaults, scenarios, unmapped

    return (scenarios.SCENARIOS + battery_swap.SCENARIOS + linkfaults.SCENARIOS
            + fuzz.SCENARIOS + unmapped.SCENARIOS)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="tools/faults/run", description=__doc__.split("\n\n")[0])
    size = p.add_mutually_exclusive_group(required=True)
    size.add_argument("--short", action="store_true", help="the CI subset (≤ ~6 min)")
    size.add_argument("--long", action="store_true", help="the full campaign")
    size.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--out", default="out/faults", metavar="DIR",
                   help="where the table (faults.md, faults.json) and runs go (default "
                        "out/faults)")
    p.add_argument("--speed", type=float, default=2.0, metavar="K",
                   help="scaled clock of simulator and runtime (default 2)")
    p.add_argument("--retries", type=int, default=1, metavar="N",
                   help="attempts more for a scenario that failed only because the machine "
                        "starved the control loop (reported in the table; default 1)")
    p.add_argument("--only", action="append", default=[], metavar="ID",
                   help="run only scenarios whose id contains this (repeatable)")
    args = p.parse_args(argv)
    if not 1.0 <= args.speed <= 10.0:
        p.error(f"--speed: must be in [1, 10], got {args.speed:g}")
    return args


def selected(args: argparse.Namespace) -> list:
    chosen = [s for s in all_scenarios() if args.long or s.short]
    if args.only:
        chosen = [s for s in chosen if any(o in s.id for o in args.only)]
    return chosen


#: the runtime's answer to being starved of CPU; on a shared machine the scaled clock makes it
#: K times more likely, so such a failure (and only such) gets another attempt, reported
STARVED = "off its 20 ms schedule"


async def _attempt(sc, ctx) -> Result:
    shutil.rmtree(ctx.out / "runs" / sc.id, ignore_errors=True)
    res = Result(sc.id, sc.group, sc.fault)
    t0 = time.monotonic()
    try:
        await sc.fn(ctx, res)
    except Exception as exc:  # a broken scenario is a failing row, never a lost table
        res.error = f"scenario error: {exc!r}"
        res.metrics["traceback"] = traceback.format_exc()
    res.wall_s = time.monotonic() - t0
    res.metrics.setdefault("load_avg", round(os.getloadavg()[0], 2))
    return res


async def _run_all(chosen: list, ctx, results: list[Result], progress, retries: int) -> None:
    for sc in chosen:
        res = await _attempt(sc, ctx)
        earlier: list[str] = []
        while (not res.passed and len(earlier) < retries and sc.id != "cpu-hog"
               and any(STARVED in f for f in res.failures())):
            earlier.append(f"attempt {len(earlier) + 1} (load {res.metrics['load_avg']}): "
                           + "; ".join(res.failures())[:160])
            progress(res, retry=True)
            res = await _attempt(sc, ctx)
        if earlier:
            res.metrics["earlier_attempts"] = earlier
            res.figure += f" [attempt {len(earlier) + 1}: starved before]"
        results.append(res)
        progress(res)


def commit() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, capture_output=True, text=True, timeout=10).stdout
        return rev + ("+dirty" if dirty.strip() else "") if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def commit_label(at_start: str, at_end: str) -> str:
    """The commit a campaign ran on: read when it starts (each scenario runs the tree as it is
    then); when the tree moved during the run, both, since later scenarios ran other code."""
    return at_start if at_start == at_end else f"{at_start} (tree at the end: {at_end})"


def markdown(results: list[Result], meta: dict) -> str:
    lines = [f"Fault campaign ({meta['size']}), {meta['date']}, commit {meta['commit']}, "
             f"speed {meta['speed']:g}×, {meta['wall_s']:.0f} s wall, "
             f"{sum(r.passed for r in results)}/{len(results)} passed.", "",
             "| # | scenario | fault | outcome | key figure | result |",
             "|---|---|---|---|---|---|"]

    def cell(text: str) -> str:
        return text.replace("|", "\\|").replace("\n", " ")

    for r in results:
        verdict = "pass" if r.passed else "**FAIL**: " + "; ".join(r.failures())[:200]
        lines.append(f"| {r.group} | `{r.id}` | {cell(r.fault)} | {cell(r.outcome)} | "
                     f"{cell(r.figure)} | {cell(verdict)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.list:
        for s in all_scenarios():
            print(f"{s.id:28} {'short+long' if s.short else 'long':10} {s.fault}")
        return 0
    from tools.faults.scenarios import Context

    chosen = selected(args)
    if not chosen:
        print(f"--only: no scenario matches {args.only}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(out=out, speed=args.speed, long=bool(args.long))
    results: list[Result] = []
    started_at = commit()
    t0 = time.monotonic()

    def progress(r: Result, retry: bool = False) -> None:
        mark = "RETRY" if retry else "pass" if r.passed else "FAIL"
        print(f"[{time.monotonic() - t0:6.1f} s] {mark} {r.id}: {r.outcome} | {r.figure}"
              + ("" if r.passed else "\n        " + "\n        ".join(r.failures())),
              flush=True)

    run_on_clock(_run_all(chosen, ctx, results, progress, args.retries),
                 ClockSpec.from_speed(args.speed))
    meta = {"size": "long" if args.long else "short", "commit": commit_label(started_at, commit()),
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "speed": args.speed, "wall_s": time.monotonic() - t0,
            "load_avg_end": os.getloadavg()[0]}
    table = markdown(results, meta)
    (out / "faults.md").write_text(table)
    (out / "faults.json").write_text(json.dumps(
        {**meta, "passed": all(r.passed for r in results),
         "results": [r.to_json() for r in results]}, indent=2, default=str))
    print()
    print(table)
    print(f"table: {out / 'faults.md'}, {out / 'faults.json'}")
    return 0 if all(r.passed for r in results) else 1
