"""`raptor demo`: the whole system on one machine, end to end.

A Zenoh router and the planner service run as their own processes, as on the real system; the
demo plans the bed through the planner service. Then the mission runs in one of two ways:

* **lockstep** (the default): the simulated world (two RoboClaws and a hedgehog over one
  physical plant) and the real runtime — the ``Runtime`` that ``raptor run`` uses — share one
  paced virtual event loop in the demo's process (:mod:`raptor.sim.lockstep`), joined by
  in-memory null modems. Nothing can be late on that clock, so a loaded host (a console and a
  browser watching, a build beside it) makes the run slower than ``--speed``, never faulty; the
  summary says how fast it really ran. The runtime's link joins the router, so ``raptor ctl``
  and the console follow it as usual.
* **processes** (``--processes``): ``raptor sim`` (devices on ptys) and ``raptor run`` as
  separate processes on a clock scaled by ``--speed``, driven with ``raptor ctl`` — the real
  system's process layout, and exactly as sensitive to the host's scheduling as it.

The bed is a ``raptor.bed/1`` bed: ``--bed-file NAME|FILE``, or ``--bed LxB``, which is exactly
the empty rectangle's bed file (:func:`raptor.bed.rectangle`). Either way the ceiling planner
plans it through the service (the request carries the bed document, the plan names the bed, so
the robot holds it to the bed's polygons: the plan/bed check and the per-tick geofence), the
world is that bed, and the report measures the run on it (:mod:`raptor.sim.bed_report`). With
a bed file the runtime's ``[mission] bed_file`` names it. ``--model paper`` (the paper's
experiment) and ``--model true`` (the older single-cell zig-zag) plan an empty rectangle as the
comparisons they are. ``--unmapped FILE`` adds obstacles to the world only; ``--replan
service|local|none`` is the robot's ``[blocked] replan`` (what a blocked robot does after its
back-off). With ``local`` or ``none`` the planner service is stopped once the bed is planned,
as without ``--unmapped``: the robot replans with no laptop to ask (``local``) or waits for an
operator (``none``, the demo then ends at that pause).

Either way it follows the mission until it ends, stops everything and writes a report comparing
the executed run with the plan and with the paper's Table 3: ``DIR/report.json``, plots, the
serial capture and the ground truth. Every option is checked before anything starts; the output
folder is locked (a second demo in it is refused, naming the holder); the first Ctrl-C or
SIGTERM ends the demo within a second or two with exit 130, stops every process it started and
says what it left in the folder.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from raptor.errors import UsageError

if TYPE_CHECKING:
    from raptor.bed import Bed

BEDS = ("2x2", "3x2", "4x2")
ROBOT = "raptor-sim"


#: the default ``--timeout``: the plan's predicted mission time (loop seconds, i.e. wall seconds
#: at real-time scale) times this, at least the floor — a host too busy to keep even real time
#: (B3 ran at x0.83 of the x5 asked on the shared 2-core machine) still finishes
TIMEOUT_FACTOR = 3.0
TIMEOUT_FLOOR_S = 600.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bed", default=None, metavar="LxB",
                   help="bed size in metres (the paper's: 2x2, 3x2, 4x2; default 4x2)")
    p.add_argument("--bed-file", default=None, metavar="NAME|FILE",
                   help="the ceiling: a raptor.bed/1 file or a shipped bed name (b1-rods-4x2 "
                        "...); planned by the ceiling planner, the world and the robot's "
                        "geofence are that bed (not with --bed)")
    p.add_argument("--unmapped", default=None, metavar="FILE",
                   help="obstacles only the world holds (raptor sim --unmapped): the planner "
                        "and the robot get the mapped bed; the report counts contacts with each")
    p.add_argument("--replan", default="service", metavar="service|local|none",
                   help="the robot's [blocked] replan after a back-off: service (default: the "
                        "planner service, then locally), local (the planner service is "
                        "stopped once planned: the robot replans by itself), none (it waits "
                        "for an operator)")
    p.add_argument("--speed", type=float, default=5.0, metavar="K",
                   help="time scale of simulator and runtime (default 5: five times real time)")
    p.add_argument("--model", choices=("ceiling", "paper", "true"), default="ceiling",
                   help="ceiling: the planner of every bed (default); paper: re-run the paper's "
                        "experiment; true: the older single-cell true-coverage zig-zag (an "
                        "empty rectangle only)")
    p.add_argument("--out", default="out/demo", metavar="DIR", help="output folder")
    p.add_argument("--pop", type=int, default=None,
                   help="planner population (default: the ceiling planner's by the bed's "
                        "area, 48 for the true model, 2000 for paper)")
    p.add_argument("--gens", type=int, default=None,
                   help="planner generations (default: the ceiling planner's by the bed's "
                        "area, 30 for the true model, 10 for paper)")
    p.add_argument("--seed", type=int, default=1, help="planner seed")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="give up when the mission has not finished after S wall seconds "
                        f"(default: the plan's predicted mission time at real-time scale "
                        f"x{TIMEOUT_FACTOR:g}, at least {TIMEOUT_FLOOR_S:g} s)")
    p.add_argument("--processes", action="store_true",
                   help="run simulator and runtime as separate processes on a scaled clock "
                        "(the real system's layout; sensitive to a loaded host) instead of in "
                        "lockstep on a paced virtual clock")


def _bed(text: str) -> tuple[float, float]:
    try:
        length_m, width_m = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError("--bed", f"expected LxB in metres like 4x2, got {text!r}") from None
    if not (0.5 <= length_m <= 20 and 0.5 <= width_m <= 20):
        raise UsageError("--bed", f"sides must be in [0.5, 20] m for the demo, got {text}")
    return length_m, width_m


def paper_path_m(length_m: float, width_m: float) -> float:
    """The path of the paper's reported optimum on this bed (15.089 m on 4 x 2): the true-
    coverage plan must see more of the bed without driving further."""
    from raptor.footprint import paper_model

    terms = paper_model.evaluate(*paper_model.PAPER_DESIGN, length_m=length_m, width_m=width_m)
    return float(terms.path_length_m)


DEFAULT_POP_GENS = {"true": (48, 30), "paper": (2000, 10)}


def bed_label(args: argparse.Namespace) -> str:
    """The bed as the report names it: ``--bed-file``'s name or the rectangle's ``LxB``."""
    return mapped_bed(args).name


def mapped_bed(args: argparse.Namespace) -> Bed:
    """The bed the planner and the robot get (``--bed-file``, else the ``--bed`` rectangle)."""
    from raptor.bed import load_bed, rectangle

    return load_bed(args.bed_file) if args.bed_file else rectangle(*_bed(args.bed or "4x2"))


def plan_request_of(args: argparse.Namespace) -> dict[str, Any]:
    """The planner service request of the demo: the bed's document (``--bed LxB``: the
    rectangle's, so it plans exactly as the equivalent file) for the ceiling planner; the
    comparisons plan ``--bed``'s rectangle as they always did (no bed named in the plan)."""
    a = args
    bed = mapped_bed(a)
    where = ({"bed_file": bed.doc} if a.model == "ceiling" or a.bed_file else
             {"bed": {"length_m": bed.length_m, "width_m": bed.width_m}})
    request: dict[str, Any] = {**where, "model": a.model, "seed": a.seed, "evaluate": True}
    request.update({k: v for k, v in (("pop", a.pop), ("gens", a.gens)) if v is not None})
    if a.model != "ceiling":
        pop, gens = DEFAULT_POP_GENS[a.model]
        request.setdefault("pop", pop)
        request.setdefault("gens", gens)
    if a.model == "true":
        request["max_path_m"] = paper_path_m(bed.length_m, bed.width_m)
    return request


def check_args(args: argparse.Namespace) -> None:
    """Every option, before anything starts (a bad one is a one-line error, exit 2)."""
    from raptor.bed import BedError

    if args.bed and args.bed_file:
        raise UsageError("--bed-file", "give --bed or --bed-file, not both")
    _bed(args.bed or "4x2")
    try:
        bed = mapped_bed(args)
    except BedError as exc:
        raise UsageError("--bed-file", str(exc)) from None
    from raptor.footprint.service import is_plain_rectangle

    if args.model != "ceiling" and not is_plain_rectangle(bed):
        raise UsageError("--model", f"--model {args.model} plans an empty rectangle only; bed "
                                    f"{bed.name!r} has features or another outline: drop "
                                    f"--model (the ceiling planner)")
    if args.unmapped:
        from raptor.sim.unmapped import read_unmapped, world_bed

        try:
            world_bed(bed, read_unmapped(args.unmapped), args.unmapped)
        except BedError as exc:
            raise UsageError("--unmapped", str(exc)) from None
    from raptor.sim.cli import check_replan

    check_replan(args.replan)
    if not 0 < args.speed <= 50:
        raise UsageError("--speed", f"must be in (0, 50], got {args.speed:g}")
    if args.pop is not None and not 4 <= args.pop <= 100_000:
        raise UsageError("--pop", f"must be in [4, 100000], got {args.pop}")
    if args.gens is not None and not 1 <= args.gens <= 10_000:
        raise UsageError("--gens", f"must be in [1, 10000], got {args.gens}")
    if args.timeout is not None and not (args.timeout > 0 and math.isfinite(args.timeout)):
        raise UsageError("--timeout", f"must be a positive number of seconds, got "
                                      f"{args.timeout:g}")


def progress_line(status: dict[str, Any], n_rows: int) -> str:
    """One line of mission progress (``row`` is the row being driven, absent between rows)."""
    row = status.get("row")
    where = f"row {row + 1} of {n_rows}" if isinstance(row, int) else "between rows"
    return (f"mission {status.get('state')}  {where}  "
            f"rows done {len(status.get('rows_completed') or [])}/{n_rows}  "
            f"motion {status.get('motion_index')}/{status.get('n_motions')}")


def mission_over(status: dict[str, Any]) -> bool:
    """Whether ``raptor ctl status`` shows a mission the unattended demo is done following:
    ``done``, ``fault``, ``estop``, or ``paused`` — nobody resumes it — but not while a
    blocked robot is paused for its replan (``health.blocked.replanning``), as lockstep waits
    on ``Runtime.replanning``."""
    state = status.get("state")
    if state in ("done", "fault", "estop"):
        return True
    blocked = (status.get("health") or {}).get("blocked") or {}
    return state == "paused" and not blocked.get("replanning")


def _on_sigterm(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def mission_timeout_s(args: argparse.Namespace, plan_doc: dict[str, Any]) -> float:
    """``--timeout`` when given, else the default that follows the plan (above)."""
    if args.timeout is not None:
        return float(args.timeout)
    predicted = (plan_doc.get("predicted") or {}).get("time_s")
    if not isinstance(predicted, int | float) or not math.isfinite(predicted):
        return TIMEOUT_FLOOR_S
    return max(TIMEOUT_FLOOR_S, TIMEOUT_FACTOR * float(predicted))


class Demo:
    def __init__(self, args: argparse.Namespace) -> None:
        from raptor.sim.procs import ProcessGroup, free_port

        self.args = args
        self.out = Path(args.out)
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.procs = ProcessGroup(self.out / "logs")
        self.t0 = time.monotonic()
        self.phase = "starting"
        self.last_status: dict[str, Any] = {}
        self.timeout_s = TIMEOUT_FLOOR_S if args.timeout is None else float(args.timeout)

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
        request_path = self.out / "plan_request.json"
        request_path.write_text(json.dumps(plan_request_of(self.args), indent=2))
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
        deadline = time.monotonic() + self.timeout_s
        last = None
        while time.monotonic() < deadline:
            self.procs.check_alive()
            status = self.ctl("--robot", ROBOT, "status", timeout_s=3.0, check=False)
            if status.get("state"):
                self.last_status = status
            line = progress_line(status, n_rows)
            if line != last:
                self.say(line)
                last = line
            if mission_over(status):
                return status
            time.sleep(0.5)
        from raptor.sim.procs import ProcessError

        raise ProcessError(f"the mission did not finish within {self.timeout_s:g} s")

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

    def start_services(self) -> None:
        procs = self.procs
        self.say(f"router on {self.endpoint}")
        router = procs.start("router", "router", "--listen", self.endpoint, stdout_pipe=True)
        procs.wait_line(router, "router: listening", 30.0)
        planner = procs.start("planner", "planner", "serve", "--connect", self.endpoint,
                              stdout_pipe=True)
        procs.wait_line(planner, "planner: serving", 60.0)

    def plan_bed(self) -> dict:
        a = self.args
        self.phase = "planning"
        self.say(f"planning the bed {bed_label(a)} ({a.model} model) on the planner service")
        plan_doc = self.plan()
        tc = plan_doc.get("true_coverage") or {
            "coverage_fraction": (plan_doc.get("ceiling") or {}).get("coverage_visible",
                                                                     float("nan"))}
        from raptor.plan import plan_from_json

        drive_m = plan_from_json(plan_doc).path_length_m
        self.say(f"plan: {plan_doc['zigzag']['n_rows']} rows, drive path {drive_m:.2f} m "
                 f"(the model's path objective {plan_doc['objectives']['path_length_m']:.2f} "
                 f"m), predicted true coverage "
                 f"{100 * tc.get('coverage_fraction', float('nan')):.2f} %")
        return plan_doc

    def world_options(self) -> list[str]:
        """``raptor sim``'s options for the world: the bed, and what is not mapped."""
        a = self.args
        out = ["--bed-file", a.bed_file] if a.bed_file else ["--bed", a.bed or "4x2"]
        return out + (["--unmapped", a.unmapped] if a.unmapped else []) + (
            ["--replan", a.replan] if a.replan != "service" else [])

    def run_processes(self, plan_doc: dict) -> dict[str, Any]:
        """The mission with ``raptor sim`` and ``raptor run`` as processes (``--processes``)."""
        a, procs = self.args, self.procs
        s = plan_doc["start"]
        yaw_rad = math.remainder(s["yaw_rad"], math.tau)
        sim = procs.start("sim", "sim", "--out", str(self.out / "sim"), "--speed",
                          str(a.speed), *self.world_options(), "--robot-name", ROBOT,
                          "--start", f"{s['x_m']},{s['y_m']},{yaw_rad}",
                          "--connect", self.endpoint, "--capture", stdout_pipe=True)
        lines = procs.wait_line(sim, "ready", 30.0)
        procs.start("run", "run", "--config", lines["config"], "--speed", str(a.speed))
        self.phase = "running the mission"
        self.say("simulator and runtime started; waiting for the robot")
        self.wait_robot()
        self.ctl("--robot", ROBOT, "upload", str(self.out / "plan.json"))
        self.ctl("--robot", ROBOT, "start")
        self.say("mission started")
        wall0 = time.monotonic()
        self.follow(plan_doc)
        wall_s = time.monotonic() - wall0
        telemetry = self.telemetry()
        code = procs.stop("run")
        procs.stop("sim")
        self.say(f"runtime exited with code {code}")
        return {"clock": f"scaled x{a.speed:g} (processes)", "telemetry": telemetry,
                "mission_wall_s": wall_s, "interrupted": False}

    def run_lockstep(self, plan_doc: dict) -> dict[str, Any]:
        """The mission with world and runtime in lockstep in this process (the default)."""
        import dataclasses

        from raptor.plan import plan_from_json
        from raptor.sim.config import with_bed_bounds
        from raptor.sim.lockstep import FINAL_STATES, LockstepSetup, run_lockstep
        from raptor.sim.world import WorldConfig

        a = self.args
        s = plan_doc["start"]
        start = (s["x_m"], s["y_m"], math.remainder(s["yaw_rad"], math.tau))
        if a.bed_file:
            world = with_bed_bounds(dataclasses.replace(
                WorldConfig(), bed_file=a.bed_file, start=start,
                unmapped_file=a.unmapped or ""))
        else:
            length_m, width_m = _bed(a.bed or "4x2")
            world = dataclasses.replace(WorldConfig(), bed_length_m=length_m,
                                        bed_width_m=width_m, start=start,
                                        unmapped_file=a.unmapped or "")
        setup = LockstepSetup(world, self.out / "sim", robot_name=ROBOT,
                              connect=(self.endpoint,), wall_timeout_s=self.timeout_s,
                              stop_states=(*FINAL_STATES, "paused"),
                              replan=None if a.replan == "service" else a.replan)
        n_rows = plan_doc["zigzag"]["n_rows"]
        self.phase = "running the mission"
        self.say(f"simulator and runtime in lockstep on a paced virtual clock (at most "
                 f"x{a.speed:g}); robot {ROBOT} on {self.endpoint}")

        def on_state(status: dict[str, Any], t_s: float) -> None:
            self.last_status = status
            self.say(f"{progress_line(status, n_rows)}  (t {t_s:.1f} s)")

        result = run_lockstep(setup, plan_from_json(plan_doc), a.speed, on_state=on_state)
        signal.signal(signal.SIGTERM, _on_sigterm)  # the runtime's own handler is gone now
        speed_note = (f"ran at x{result.achieved_speed:.2f} of the x{a.speed:g} asked: "
                      f"the host was busy" if result.achieved_speed < 0.9 * a.speed
                      else f"ran at x{result.achieved_speed:.2f}")
        self.say(f"runtime exited with code {result.exit_code} ({result.stop_reason}); "
                 f"{speed_note}")
        if not result.interrupted and result.stop_reason.startswith("not finished"):
            from raptor.sim.procs import ProcessError

            raise ProcessError(f"the mission did not finish within {self.timeout_s:g} s")
        return {"clock": f"lockstep, paced virtual x{a.speed:g}",
                "telemetry": result.telemetry, "mission_wall_s": result.wall_s,
                "achieved_speed": result.achieved_speed, "interrupted": result.interrupted,
                "pace_behind_s": result.pace.behind_s}

    def bed_section(self, plan_doc: dict, truth: Any, capture: Any, truth_path: Path,
                    telemetry: dict[str, Any], mission_time_s: float | None) -> dict[str, Any]:
        """The report's ceiling figures (:mod:`raptor.sim.bed_report`) over the mission."""
        from raptor.sim import bed_report
        from raptor.sim import report as rep

        window = rep.mission_window(rep.mission_states(capture))
        driven = truth.between(*window) if window else truth
        battery_j = (bed_report.truth_energy_j(str(truth_path), *window) if window else None)
        return bed_report.bed_figures(plan_doc, driven, mapped_bed(self.args),
                                      rep.truth_events(truth_path), telemetry.get("energy"),
                                      battery_j, mission_time_s)

    def asks_planner(self) -> bool:
        """Whether the planner service stays up for the mission: a blocked robot asks it for
        a replan (``--unmapped`` with ``--replan service``); ``--processes`` keeps it as it
        always did (the real system's layout)."""
        a = self.args
        return a.replan == "service" and (a.processes or bool(a.unmapped))

    def left_behind(self) -> str:
        """What an interrupted demo leaves in its folder."""
        have = [name for name, path in (
            ("the plan", self.out / "plan.json"),
            ("the runtime config", self.out / "sim" / "raptor.toml"),
            ("a partial capture", self.out / "sim" / "captures"),
            ("a partial ground truth", self.out / "sim" / "truth.jsonl"),
            ("the logs", self.out / "logs")) if path.exists()]
        where = f"; {self.out}/ holds " + ", ".join(have) if have else ""
        st = self.last_status
        progress = (f" at {progress_line(st, st.get('n_rows') or 0)}" if st else "")
        return f"interrupted while {self.phase}{progress}: no report written{where}"

    def run(self) -> int:
        from raptor.capture.reader import read_capture
        from raptor.sim import report as rep

        a = self.args
        self.out.mkdir(parents=True, exist_ok=True)
        try:
            with self.procs:
                self.start_services()
                plan_doc = self.plan_bed()
                self.timeout_s = mission_timeout_s(a, plan_doc)
                self.say(f"mission timeout {self.timeout_s:.0f} wall s" + (
                    "" if a.timeout is not None else f" (the plan's predicted time "
                    f"x{TIMEOUT_FACTOR:g}, at least {TIMEOUT_FLOOR_S:g} s; --timeout sets it)"))
                if not self.asks_planner():
                    self.procs.stop("planner")  # planned: its workers' memory is free
                if a.processes:
                    outcome = self.run_processes(plan_doc)
                else:
                    outcome = self.run_lockstep(plan_doc)
                if not outcome["interrupted"]:
                    self.phase = "stopping"
        except KeyboardInterrupt:
            outcome = {"interrupted": True}
        if outcome["interrupted"]:
            print(self.left_behind(), file=sys.stderr, flush=True)
            return 130
        telemetry = outcome["telemetry"]
        counters = {**(telemetry.get("drivers") or {}),
                    "estimator": telemetry.get("estimator") or {}}
        self.phase = "writing the report"
        capture_dir = self.out / "sim" / "captures"
        capture = read_capture(capture_dir)
        truth_path = self.out / "sim" / "truth.jsonl"
        truth = rep.load_truth(truth_path)
        report = rep.build_report(
            plan_doc, truth, capture, bed=bed_label(a),
            speed=a.speed, wall_s=time.monotonic() - self.t0, driver_counters=counters,
            out_dir=self.out, capture_path=str(capture_dir),
            collisions=rep.truth_collisions(truth_path))
        if a.model == "ceiling" or a.bed_file or a.unmapped:
            report["ceiling_bed"] = self.bed_section(plan_doc, truth, capture, truth_path,
                                                     telemetry, report["mission_time_s"])
        report["clock"] = outcome["clock"]
        report["mission_wall_s"] = outcome["mission_wall_s"]
        report["achieved_speed"] = outcome.get("achieved_speed")
        report["advice"] = rep.advice(report, lockstep=not a.processes)
        (self.out / "report.json").write_text(json.dumps(report, indent=2))
        print(rep.format_report(report), flush=True)
        self.say(f"report, plots, capture and ground truth in {self.out}/")
        return 0 if report["mission_state"] == "done" else 1


def run(args: argparse.Namespace) -> int:
    from raptor.sim.lock import FolderLock, command_line

    check_args(args)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        with FolderLock(args.out, command_line()):
            return Demo(args).run()
    except KeyboardInterrupt:
        print("raptor demo: interrupted", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
