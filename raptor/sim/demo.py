"""`raptor demo`: the whole system on one machine, end to end.

The real processes, as on the real system, each in its own process: a Zenoh router, the
planner service, the simulated world (``raptor sim``: two RoboClaws and a hedgehog on ptys over
one physical plant) and the robot runtime (``raptor run``). The demo plans the bed through the
planner service, starts the simulator at the plan's start pose, uploads the plan and starts the
mission with ``raptor ctl``, follows the mission until it is done, stops everything (SIGTERM, so
the runtime stops its motors) and writes a report comparing the executed run with the plan and
with the paper's Table 3: ``DIR/report.json``, plots, the serial capture and the ground truth.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

from raptor.errors import UsageError

BEDS = ("2x2", "3x2", "4x2")
ROBOT = "raptor-sim"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bed", default="4x2", metavar="LxB",
                   help="bed size in metres (the paper's: 2x2, 3x2, 4x2; default 4x2)")
    p.add_argument("--speed", type=float, default=5.0, metavar="K",
                   help="time scale of simulator and runtime (default 5: five times real time)")
    p.add_argument("--model", choices=("paper", "true"), default="true",
                   help="plan on the true coverage (default) or re-run the paper's experiment")
    p.add_argument("--out", default="out/demo", metavar="DIR", help="output folder")
    p.add_argument("--pop", type=int, default=None, help="planner population")
    p.add_argument("--gens", type=int, default=None, help="planner generations")
    p.add_argument("--seed", type=int, default=1, help="planner seed")
    p.add_argument("--timeout", type=float, default=600.0, metavar="S",
                   help="give up when the mission has not finished after S wall seconds")


def _bed(text: str) -> tuple[float, float]:
    try:
        length_m, width_m = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError("--bed", f"expected LxB in metres like 4x2, got {text!r}") from None
    if not (0.5 <= length_m <= 20 and 0.5 <= width_m <= 20):
        raise UsageError("--bed", f"sides must be in [0.5, 20] m for the demo, got {text}")
    return length_m, width_m


class Demo:
    def __init__(self, args: argparse.Namespace) -> None:
        from raptor.sim.procs import ProcessGroup, free_port

        self.args = args
        self.out = Path(args.out)
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.procs = ProcessGroup(self.out / "logs")
        self.t0 = time.monotonic()

    def say(self, text: str) -> None:
        print(f"[{time.monotonic() - self.t0:6.1f} s] {text}", flush=True)

    def ctl(self, *args: str, timeout_s: float = 10.0, check: bool = True) -> dict:
        cmd = [sys.executable, "-m", "raptor", "ctl", "--connect", self.endpoint, "--json",
               "--timeout", str(timeout_s), *args]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s + 30)
        try:
            reply = json.loads(proc.stdout) if proc.stdout.strip() else {}
        except json.JSONDecodeError:
            reply = {"raw": proc.stdout}
        if check and proc.returncode != 0:
            from raptor.sim.procs import ProcessError

            raise ProcessError(f"raptor ctl {' '.join(args)} failed ({proc.returncode}): "
                               f"{proc.stderr.strip() or reply}")
        reply["_exit"] = proc.returncode
        return reply

    def plan(self) -> dict:
        """Ask the planner service for the plan (with its true coverage evaluated)."""
        a = self.args
        length_m, width_m = _bed(a.bed)
        request: dict = {"bed": {"length_m": length_m, "width_m": width_m}, "model": a.model,
                         "seed": a.seed, "evaluate": True}
        defaults = {"true": (48, 30), "paper": (2000, 10)}[a.model]
        request["pop"], request["gens"] = a.pop or defaults[0], a.gens or defaults[1]
        request_path = self.out / "plan_request.json"
        request_path.write_text(json.dumps(request, indent=2))
        self.ctl("plan", "--request", str(request_path), "--out", str(self.out / "plan.json"),
                 timeout_s=600.0)
        return json.loads((self.out / "plan.json").read_text())

    def wait_robot(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.procs.check_alive()
            if self.ctl("--robot", ROBOT, "status", timeout_s=2.0, check=False)["_exit"] == 0:
                return
            time.sleep(0.3)
        from raptor.sim.procs import ProcessError

        raise ProcessError(f"the robot did not answer within {timeout_s} s")

    def follow(self, plan_doc: dict) -> dict:
        n_rows = plan_doc["zigzag"]["n_rows"]
        deadline = time.monotonic() + self.args.timeout
        last = None
        while time.monotonic() < deadline:
            self.procs.check_alive()
            status = self.ctl("--robot", ROBOT, "status", timeout_s=3.0, check=False)
            state = status.get("state")
            line = (f"mission {state}  row {status.get('row')}/{n_rows}  "
                    f"done rows {len(status.get('rows_completed') or [])}  "
                    f"motion {status.get('motion_index')}/{status.get('n_motions')}")
            if line != last:
                self.say(line)
                last = line
            if state in ("done", "fault", "estop"):
                return status
            time.sleep(0.5)
        from raptor.sim.procs import ProcessError

        raise ProcessError(f"the mission did not finish within {self.args.timeout} s")

    def telemetry(self, duration_s: float = 3.0) -> dict:
        """The robot's latest telemetry message (driver and estimator counters)."""
        cmd = [sys.executable, "-m", "raptor", "ctl", "--connect", self.endpoint, "--json",
               "--robot", ROBOT, "watch", "--duration", str(duration_s)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=duration_s + 30)
        latest: dict = {}
        for line in proc.stdout.splitlines():
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                continue
            if msg.get("kind") == "telemetry":
                latest = msg
        return latest

    def run(self) -> int:
        from raptor.capture.reader import read_capture
        from raptor.sim import report as rep

        a = self.args
        self.out.mkdir(parents=True, exist_ok=True)
        procs = self.procs
        with procs:
            self.say(f"router on {self.endpoint}")
            router = procs.start("router", "router", "--listen", self.endpoint,
                                 stdout_pipe=True)
            procs.wait_line(router, "router: listening", 30.0)
            planner = procs.start("planner", "planner", "serve", "--connect", self.endpoint,
                                  stdout_pipe=True)
            procs.wait_line(planner, "planner: serving", 60.0)
            self.say(f"planning the {a.bed} m bed ({a.model} model) on the planner service")
            plan_doc = self.plan()
            tc = plan_doc.get("true_coverage") or {}
            self.say(f"plan: {plan_doc['zigzag']['n_rows']} rows, path "
                     f"{plan_doc['objectives']['path_length_m']:.2f} m, predicted true coverage "
                     f"{100 * tc.get('coverage_fraction', float('nan')):.2f} %")
            s = plan_doc["start"]
            yaw_rad = math.remainder(s["yaw_rad"], math.tau)
            sim = procs.start("sim", "sim", "--out", str(self.out / "sim"), "--speed",
                              str(a.speed), "--bed", a.bed, "--robot-name", ROBOT,
                              "--start", f"{s['x_m']},{s['y_m']},{yaw_rad}",
                              "--connect", self.endpoint, "--capture", stdout_pipe=True)
            lines = procs.wait_line(sim, "ready", 30.0)
            procs.start("run", "run", "--config", lines["config"], "--speed", str(a.speed))
            self.say("simulator and runtime started; waiting for the robot")
            self.wait_robot()
            self.ctl("--robot", ROBOT, "upload", str(self.out / "plan.json"))
            self.ctl("--robot", ROBOT, "start")
            self.say("mission started")
            self.follow(plan_doc)
            telemetry = self.telemetry()
            counters = {**(telemetry.get("drivers") or {}),
                        "estimator": telemetry.get("estimator") or {}}
            code = procs.stop("run")
            procs.stop("sim")
            self.say(f"runtime exited with code {code}")
        capture_dir = self.out / "sim" / "captures"
        capture = read_capture(capture_dir)
        truth_path = self.out / "sim" / "truth.jsonl"
        report = rep.build_report(
            plan_doc, rep.load_truth(truth_path), capture, bed=a.bed,
            speed=a.speed, wall_s=time.monotonic() - self.t0, driver_counters=counters,
            out_dir=self.out, capture_path=str(capture_dir),
            collisions=rep.truth_collisions(truth_path))
        (self.out / "report.json").write_text(json.dumps(report, indent=2))
        print(rep.format_report(report), flush=True)
        self.say(f"report, plots, capture and ground truth in {self.out}/")
        return 0 if report["mission_state"] == "done" else 1


def run(args: argparse.Namespace) -> int:
    _bed(args.bed)
    if not 0 < args.speed <= 50:
        raise UsageError("--speed", f"must be in (0, 50], got {args.speed}")
    return Demo(args).run()
