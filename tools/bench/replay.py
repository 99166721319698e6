"""Replay cost: the CPU ``raptor replay`` spends on a recorded mission, per 120 s of it.

Issue 17's target is a 120 s mission replayed in ≤ 5 s, the whole command. Each capture is
replayed in a fresh process (``python -m tools.bench.replay --phases FILE``: the replay of
``raptor replay FILE`` — :func:`raptor.capture.replay_cli.run_runtime` and its report — with
``time.process_time()`` read between its phases), so the figures hold what a user pays:

* **imports**: ``raptor.runtime`` and what it pulls in (filterpy, and with it scipy.stats),
  once per command whatever the capture's length;
* **reading** the capture (unpacking every record), and **the runtime** on the virtual loop
  (every tick, transaction and frame of the recording, every tx byte checked), both
  proportional to the mission's length: scaled to 120 s of recorded mission.

Baselines in the same run: the **import floor** (a fresh process importing the same modules
and nothing else) for the whole command, and the **20 ms control tick** for the runtime's CPU
per tick (the ratio is the share of real time a replayed tick costs). CPU time is the figure
judged: on a machine shared by other jobs, wall time mostly measures them.

``python -m tools.bench --only replay`` replays the fixtures in ``tests/captures/`` (the runtime
recordings: every one with ``/tick`` records); ``python -m tools.bench.replay FILE…`` any capture
(e.g. a ``raptor demo``'s ``out/…/sim/captures/``) and prints the same table.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

from tools.bench import Result

ROOT = Path(__file__).resolve().parents[2]
TICK_S = 0.02
TARGET_S = 5.0
MISSION_S = 120.0
_IMPORTS = "import raptor.capture.replay_cli, raptor.capture.replay, raptor.runtime.app"


def _phases(files: list[str]) -> dict[str, float | int | bool]:
    """Replay ``files`` as ``raptor replay`` does, in this (fresh) process; CPU per phase."""
    import time

    c0 = time.process_time()
    import argparse
    import gc

    import raptor.runtime.app  # noqa: F401  (its imports are the command's fixed cost)
    from raptor.capture import replay_cli
    from raptor.capture.reader import read_capture
    from raptor.capture.replay import ReplaySession

    c1 = time.process_time()
    parser = argparse.ArgumentParser()
    replay_cli.add_arguments(parser)
    args = parser.parse_args(files)
    gc.disable()  # as replay_cli.run does
    cap = read_capture(args.files)
    gc.enable()
    gc.freeze()
    session = ReplaySession(cap)
    c2 = time.process_time()
    outcome = replay_cli.run_runtime(session, args)
    c3 = time.process_time()
    summary = replay_cli.summarise(cap, outcome, session.report())
    c4 = time.process_time()
    return {"imports_s": c1 - c0, "read_s": c2 - c1, "runtime_s": c3 - c2,
            "report_s": c4 - c3, "span_s": (cap.end_ns - cap.start_ns) / 1e9,
            "ticks": len(outcome.ticks), "reproduced": bool(summary["reproduced"])}


def _child(args: list[str]) -> tuple[str, float]:
    """A fresh Python process of this checkout: its stdout and its CPU time (user + system)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=600)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({proc.returncode}): {proc.stderr[-400:]}")
    return proc.stdout, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def fixture_captures() -> list[Path]:
    """The runtime recordings among the fixtures (not the imported hedgehog stream)."""
    from raptor.capture.reader import read_capture

    return [p for p in sorted((ROOT / "tests" / "captures").glob("*.mcap"))
            if any(j.topic == "/tick" for j in read_capture(p).json)]


def bench_replay(captures: list[Path]) -> list[Result]:
    _, floor_s = _child(["-c", _IMPORTS])
    results: list[Result] = []
    runs = []
    for path in captures:
        out, cpu_s = _child(["-m", "tools.bench.replay", "--phases", str(path)])
        ph = json.loads(out)
        if not ph["reproduced"]:
            raise RuntimeError(f"replay of {path} did not reproduce it")
        runs.append(ph)
        results.append(Result("replay", f"raptor replay {path.stem} ({ph['span_s']:.0f} s, "
                                        f"{ph['ticks']} ticks), CPU", cpu_s, "s",
                              "import floor", floor_s))
    span_s = sum(r["span_s"] for r in runs)
    ticks = sum(r["ticks"] for r in runs)
    k = MISSION_S / span_s
    imports_s = sum(r["imports_s"] for r in runs) / len(runs)
    read_s = sum(r["read_s"] for r in runs) * k
    runtime_s = sum(r["runtime_s"] for r in runs) * k
    report_s = sum(r["report_s"] for r in runs) * k
    total_s = imports_s + read_s + runtime_s + report_s
    results += [
        Result("replay", "raptor replay CPU per 120 s of mission (imports once)", total_s, "s",
               "import floor", floor_s, f"<= {TARGET_S:g} s", total_s <= TARGET_S),
        Result("replay", "  imports (once per command)", imports_s, "s"),
        Result("replay", "  reading the capture, per 120 s", read_s, "s"),
        Result("replay", "  the runtime on the virtual loop, per 120 s", runtime_s, "s"),
        Result("replay", "  the report, per 120 s", report_s, "s"),
        Result("replay", "replayed runtime CPU per control tick",
               sum(r["runtime_s"] for r in runs) / ticks * 1e3, "ms", "20 ms tick",
               TICK_S * 1e3),
    ]
    return results


def run(quick: bool) -> list[Result]:
    return bench_replay(fixture_captures())


def main(argv: list[str]) -> int:
    if argv[:1] == ["--phases"]:
        print(json.dumps(_phases(argv[1:])))
        return 0
    if not argv:
        print("usage: python -m tools.bench.replay FILE|DIR ...  (or: python -m tools.bench "
              "--only replay)", file=sys.stderr)
        return 2
    for r in bench_replay([Path(a) for a in argv]):
        ratio = "" if r.ratio is None else f"  ({r.ratio:.3g} × {r.baseline})"
        print(f"{r.metric}: {r.value:.3f} {r.unit}{ratio}"
              + (f"  target {r.target}: {'met' if r.ok else 'NOT met'}" if r.target else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
