"""`raptor run` at 50 Hz against the simulated robot: CPU, loop jitter, overruns.

Two processes, as on a real system: ``raptor sim`` serves the two RoboClaws and the hedgehog on
ptys (real time, 4 × 2 m bed), ``raptor run`` drives a zig-zag on it with its default config
(capture recording on). Measured over a window while the mission drives:

* CPU of the runtime process in percent of one core, from ``/proc/<pid>/stat`` (utime + stime,
  every thread: the recorder's writer included);
* loop jitter p50/p99 — how late each tick started after its nominal time — and overruns (ticks
  missed entirely) per minute, from the ``/tick`` channel of the run's own capture.

Baseline in the same run: a bare asyncio loop sleeping to the same 50 Hz schedule in this
process — the jitter floor of this machine, which no control loop on it can beat.
Targets: ≤ 10 % of one core, p99 jitter ≤ 2 ms, zero overruns.

``python -m tools.bench.runtime [--quick] [--json]`` runs it alone.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tools.bench import Result, proc_cpu_s, stop_process

ROOT = Path(__file__).resolve().parents[2]
PERIOD_S = 0.02


def _zigzag(length_m: float, width_m: float, margin_m: float, spacing_m: float) -> dict:
    motions = []
    y, row, forward = margin_m, 0, True
    x0, x1 = margin_m, length_m - margin_m
    while y <= width_m - margin_m + 1e-9:
        a, b = (x0, x1) if forward else (x1, x0)
        motions.append({"kind": "straight", "from_m": [a, y], "to_m": [b, y], "row": row})
        if y + spacing_m > width_m - margin_m + 1e-9:
            break
        motions.append({"kind": "rotate", "at_m": [b, y], "heading_rad": math.pi / 2})
        motions.append({"kind": "straight", "from_m": [b, y], "to_m": [b, y + spacing_m],
                        "row": None})
        motions.append({"kind": "rotate", "at_m": [b, y + spacing_m],
                        "heading_rad": math.pi if forward else 0.0})
        y, row, forward = y + spacing_m, row + 1, not forward
    return {"schema": "raptor.plan/1", "bed": {"length_m": length_m, "width_m": width_m},
            "start": {"x_m": x0, "y_m": margin_m, "yaw_rad": 0.0}, "motions": motions}


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))] if s else math.nan


async def _bare_loop_jitter(duration_s: float) -> list[float]:
    """The same fixed-rate schedule as the control loop, doing nothing."""
    loop = asyncio.get_running_loop()
    t_next = loop.time()
    late: list[float] = []
    end = t_next + duration_s
    while t_next < end:
        now = loop.time()
        if now < t_next:
            await asyncio.sleep(t_next - now)
            now = loop.time()
        missed = math.floor((now - t_next) / PERIOD_S) if now - t_next > PERIOD_S else 0
        t_nom = t_next + missed * PERIOD_S
        late.append(now - t_nom)
        t_next = t_nom + PERIOD_S
    return late


def _ticks(capture_dir: Path, t_from: float, t_to: float) -> list[dict]:
    from raptor.capture.reader import read_capture

    ticks = []
    for path in sorted(capture_dir.glob("*.mcap")):
        for j in read_capture(path).json:
            if j.topic == "/tick" and t_from <= j.obj["nominal_s"] <= t_to:
                ticks.append(j.obj)
    ticks.sort(key=lambda o: o["nominal_s"])
    return ticks


def measure(window_s: float, warmup_s: float = 2.0) -> dict:
    py = sys.executable
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryDirectory(prefix="raptor-bench-") as tmp:
        out = Path(tmp)
        sim = subprocess.Popen(
            [py, "-m", "raptor", "sim", "--out", str(out), "--bed", "4x2", "--start",
             "0.3,0.3,0", "--no-link", "--capture"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=ROOT)
        runtime = None
        try:
            config = None
            for line in sim.stdout:  # type: ignore[union-attr]
                if line.startswith("config "):
                    config = line.split(" ", 1)[1].strip()
                if line.strip() == "ready":
                    break
            if config is None:
                raise RuntimeError("raptor sim did not start")
            plan = out / "plan.json"
            plan.write_text(json.dumps(_zigzag(4.0, 2.0, 0.3, 0.35)))
            notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            notify.bind(str(out / "notify"))
            notify.settimeout(60.0)
            runtime = subprocess.Popen(
                [py, "-m", "raptor", "run", "--config", config, "--plan", str(plan), "--start",
                 "--log-level", "warning"],
                stderr=subprocess.PIPE, text=True, cwd=ROOT,
                env=env | {"NOTIFY_SOCKET": str(out / "notify")})
            while not notify.recv(4096).startswith(b"READY=1"):
                pass  # start-up (imports, devices, first pose) is not part of the figure
            time.sleep(warmup_s)
            if runtime.poll() is not None:
                raise RuntimeError(f"raptor run exited: {runtime.stderr.read()[-2000:]}")
            cpu0, sim_cpu0, wall0 = proc_cpu_s(runtime.pid), proc_cpu_s(sim.pid), time.monotonic()
            time.sleep(window_s)
            cpu1, sim_cpu1, wall1 = proc_cpu_s(runtime.pid), proc_cpu_s(sim.pid), time.monotonic()
            runtime.send_signal(signal.SIGTERM)
            runtime.wait(30)
        finally:
            for proc in (runtime, sim):
                stop_process(proc, 10)
        ticks = _ticks(out / "captures", wall0, wall1)
    if len(ticks) < 10:
        raise RuntimeError("the capture holds no control ticks for the window")
    late = [t["start_s"] - t["nominal_s"] for t in ticks]
    missed = sum(max(0, round((b["nominal_s"] - a["nominal_s"]) / PERIOD_S) - 1)
                 for a, b in itertools.pairwise(ticks))
    minutes = (ticks[-1]["nominal_s"] - ticks[0]["nominal_s"]) / 60.0
    bare = asyncio.run(_bare_loop_jitter(min(window_s, 10.0)))
    span = wall1 - wall0
    return {
        "cpu_percent": 100.0 * (sum(cpu1) - sum(cpu0)) / span,
        "cpu_user_percent": 100.0 * (cpu1[0] - cpu0[0]) / span,
        "cpu_system_percent": 100.0 * (cpu1[1] - cpu0[1]) / span,
        "sim_cpu_percent": 100.0 * (sum(sim_cpu1) - sum(sim_cpu0)) / span,
        "load_avg_1min": os.getloadavg()[0],
        "jitter_p50_ms": 1e3 * _percentile(late, 0.5),
        "jitter_p99_ms": 1e3 * _percentile(late, 0.99),
        "overruns_per_min": missed / minutes if minutes > 0 else math.nan,
        "ticks": len(ticks),
        "bare_jitter_p50_ms": 1e3 * _percentile(bare, 0.5),
        "bare_jitter_p99_ms": 1e3 * _percentile(bare, 0.99),
        "window_s": wall1 - wall0,
    }


def run(quick: bool) -> list[Result]:
    m = measure(window_s=15.0 if quick else 60.0)
    b = "runtime"
    return [
        Result(b, "CPU of raptor run at 50 Hz (one core)", m["cpu_percent"], "%",
               "raptor sim (same window)", m["sim_cpu_percent"], "<= 10 %",
               m["cpu_percent"] <= 10.0),
        Result(b, "loop jitter p50", m["jitter_p50_ms"], "ms", "bare 50 Hz asyncio loop",
               m["bare_jitter_p50_ms"]),
        Result(b, "loop jitter p99", m["jitter_p99_ms"], "ms", "bare 50 Hz asyncio loop",
               m["bare_jitter_p99_ms"], "<= 2 ms", m["jitter_p99_ms"] <= 2.0),
        Result(b, "overruns per minute", m["overruns_per_min"], "1/min", target="0",
               ok=m["overruns_per_min"] == 0),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.runtime", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="15 s window instead of 60 s")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    m = measure(window_s=15.0 if args.quick else 60.0)
    if args.json:
        print(json.dumps(m))
    else:
        for k, v in m.items():
            print(f"{k:22s} {v:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
