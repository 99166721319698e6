"""``raptor replay FILE``: run the real runtime on a capture and report what it did.

The runtime gets a :class:`~raptor.capture.replay.ReplayTransport` for every port instead of a
serial device, the configuration recorded in the capture (or ``--config``), the plan recorded on
``/plan`` as ``{"plan": <plan JSON>, "start": bool}`` (or ``--plan``/``--start``), a private
state directory and no link; the commands recorded on ``/cmd`` are issued again at their
recorded times and their replies compared. It runs on a virtual loop whose ticks fall on the
recorded tick grid, as fast as possible, until the recorded shutdown request (a ``/shutdown``
record, else the end of the capture or just before the tick after the last recorded one; or the
first divergence with ``--stop-on-divergence``);
``--paced`` runs on an ordinary loop at recorded speed (``--speed K``: K times faster).

It prints the mission outcome, the trajectory (from the replayed ``/tick`` poses, compared with
the recorded ones), the first divergence if the runtime sent anything other than what was
recorded (time, port and bytes), and the per-port byte counts. Exit code 0 when the replay
reproduced the recording, 1 when it diverged, 2 for a bad option or capture.

The call into ``raptor.runtime`` is :func:`run_runtime`, the only place that knows its API.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from raptor.errors import RaptorError, UsageError


@dataclass
class RuntimeOutcome:
    """What the replayed runtime did: its exit, its mission's progress, what it logged (the
    decoded channels, by topic) and its error counters (per device, and the estimator's)."""

    exit_code: int
    exit_reason: str
    mission_state: str
    logged: dict[str, list[Any]] = field(default_factory=dict)
    command_mismatches: list[str] = field(default_factory=list)
    progress: dict[str, Any] = field(default_factory=dict)
    counters: dict[str, Any] = field(default_factory=dict)

    @property
    def ticks(self) -> list[dict[str, Any]]:
        return self.logged.get("/tick", [])


class _Collector:
    """The replayed runtime's "recorder": keeps its decoded channels, ignores bytes (the replay
    transports already see them)."""

    def __init__(self) -> None:
        self.json: dict[str, list[Any]] = {}

    def on_rx(self, port: str, data: bytes, t_s: float) -> None:
        pass

    def on_tx(self, port: str, data: bytes, t_s: float) -> None:
        pass

    def on_event(self, port: str, event: Any, detail: str, t_s: float) -> None:
        pass

    def log_json(self, topic: str, obj: Any, t_s: float) -> None:
        self.json.setdefault(topic, []).append(obj)

    def set_device_info(self, port: str, **info: object) -> None:
        pass

    def start(self, t_s: float | None = None) -> None:
        pass

    def request_flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE",
                        help="the capture (files of a rotated run, or their directory)")
    parser.add_argument("--config", type=Path, metavar="FILE",
                        help="runtime config to use instead of the one recorded in the capture")
    parser.add_argument("--plan", type=Path, metavar="FILE",
                        help="plan to load at start-up instead of the one recorded on /plan")
    parser.add_argument("--start", action="store_true",
                        help="with --plan: start it as soon as the first pose exists")
    parser.add_argument("--paced", action="store_true",
                        help="replay at recorded speed on an ordinary loop, not a virtual one")
    parser.add_argument("--speed", type=float, default=1.0, metavar="K",
                        help="with --paced: K times faster than recorded (default 1)")
    parser.add_argument("--stop-on-divergence", action="store_true",
                        help="stop at the first divergence instead of running to the end")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args: argparse.Namespace) -> int:
    from raptor.capture.reader import read_capture
    from raptor.capture.replay import ReplaySession

    if not 0.01 <= args.speed <= 1000:
        raise UsageError("--speed", f"must be in [0.01, 1000], got {args.speed:g}")
    if args.start and not args.plan:
        raise UsageError("--start", "needs --plan FILE")
    if args.speed != 1.0 and not args.paced:
        raise UsageError("--speed", "only with --paced (the default replay is as fast as possible)")
    cap = read_capture(args.files)
    for p in cap.problems:
        print(f"warning: {p}", file=sys.stderr)
    session = ReplaySession(cap)
    outcome = run_runtime(session, args)
    report = session.report()
    summary = summarise(cap, outcome, report)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        _print(summary)
    return 0 if report.ok and not outcome.command_mismatches else 1


#: what a replayed tick must reproduce of the recorded one (its timing is the replay's own)
TICK_KEYS = ("n", "nominal_s", "state", "v_m_s", "omega_rad_s", "cut")


def summarise(cap: Any, outcome: RuntimeOutcome, report: Any) -> dict[str, Any]:
    """The replay's report as plain data (what ``--json`` prints)."""
    recorded = {}
    for j in cap.json:
        recorded.setdefault(j.topic, []).append(j.obj)
    ticks, rec_ticks = outcome.ticks, recorded.get("/tick", [])
    differing = [(a, b) for a, b in zip(ticks, rec_ticks, strict=False)
                 if any(a.get(k) != b.get(k) for k in TICK_KEYS)]
    states = [j.get("state") for j in outcome.logged.get("/mission/state", [])]
    rec_states = [j.get("state") for j in recorded.get("/mission/state", [])]
    return {
        "exit_code": outcome.exit_code,
        "exit_reason": outcome.exit_reason,
        "mission_state": outcome.mission_state,
        "progress": outcome.progress,
        "mission_states": {"replayed": states, "recorded": rec_states},
        "ticks": {"replayed": len(ticks), "recorded": len(rec_ticks),
                  "differing": len(differing) + abs(len(ticks) - len(rec_ticks)),
                  "first_differing": None if not differing else
                  {"replayed": differing[0][0], "recorded": differing[0][1]}},
        "trajectory": _trajectory(outcome.logged.get("/pose", []), recorded.get("/pose", [])),
        "divergence": None if report.divergence is None else str(report.divergence),
        "command_mismatches": outcome.command_mismatches,
        "counters": outcome.counters,
        "ports": {p: vars(r) | {"complete": r.complete} for p, r in report.ports.items()},
    }


def _trajectory(replayed: list[dict], recorded: list[dict]) -> dict[str, Any]:
    """The replayed ``/pose`` estimates, compared with the recorded ones at the same times."""
    rec = {p.get("t_s"): p for p in recorded}
    diffs = [math.hypot(p["x_m"] - r["x_m"], p["y_m"] - r["y_m"]) for p in replayed
             if (r := rec.get(p.get("t_s"))) is not None]
    xs = [p["x_m"] for p in replayed]
    ys = [p["y_m"] for p in replayed]
    path_m = sum(math.dist(a, b) for a, b in itertools.pairwise(zip(xs, ys, strict=True)))

    def pose(p: dict | None) -> list[float] | None:
        return None if p is None else [p["x_m"], p["y_m"], p["yaw_rad"]]

    return {
        "poses": len(replayed),
        "recorded_poses": len(recorded),
        "compared": len(diffs),
        "first": pose(replayed[0] if replayed else None),
        "last": pose(replayed[-1] if replayed else None),
        "recorded_last": pose(recorded[-1] if recorded else None),
        "path_m": path_m,
        "bounds_m": None if not xs else [min(xs), min(ys), max(xs), max(ys)],
        "max_diff_from_recorded_m": max(diffs) if diffs else None,
    }


def _print(s: dict[str, Any]) -> None:
    print(f"mission:    {s['mission_state']} (runtime exit {s['exit_code']}: {s['exit_reason']})")
    p = s["progress"]
    if p:
        print(f"progress:   rows {p.get('rows_completed')} of {p.get('n_rows')}, "
              f"motion {p.get('motion_index')}/{p.get('n_motions')}")
    t = s["ticks"]
    print(f"ticks:      {t['replayed']} replayed, {t['recorded']} recorded, "
          f"{t['differing']} differing")
    tr = s["trajectory"]

    def fmt_pose(pose: list[float] | None) -> str:
        return "-" if pose is None else "({:.3f}, {:.3f}, {:.3f})".format(*pose)

    diff = tr["max_diff_from_recorded_m"]
    print(f"trajectory: {tr['poses']} poses, {tr['path_m']:.3f} m, first "
          f"{fmt_pose(tr['first'])}, last {fmt_pose(tr['last'])}; max difference from the "
          f"recorded poses {'-' if diff is None else f'{diff:.6f}'} m over {tr['compared']}")
    print(f"divergence: {s['divergence'] or 'none: every transmitted byte as recorded'}")
    for m in s["command_mismatches"]:
        print(f"command:    {m}")
    for port, r in sorted(s["ports"].items()):
        print(f"port {port}: tx {r['tx_bytes_matched']}/{r['tx_bytes_recorded']} bytes "
              f"reproduced, rx {r['rx_bytes_served']}/{r['rx_bytes_recorded']} served"
              + (f" (+{r['rx_bytes_after_shutdown']} arrived while stopping)"
                 if r.get("rx_bytes_after_shutdown") else "") + ", "
              f"{r['losses_replayed']} losses, {r['opens']} opens")


def run_runtime(session: Any, args: argparse.Namespace) -> RuntimeOutcome:
    """Run ``raptor.runtime`` on the session's transports; the one seam to the runtime's API."""
    try:
        from raptor.config import load_config
        from raptor.runtime.app import Runtime
    except ModuleNotFoundError as exc:
        raise RaptorError(
            "replay needs the robot runtime (raptor.runtime, raptor.config), which is not in "
            f"this installation ({exc.name} is missing); `raptor capture info` works without it"
        ) from exc
    import asyncio
    import dataclasses
    import tempfile

    from raptor.clock import ScaledEventLoop
    from raptor.plan import load_plan, plan_from_json

    cap = session.capture
    with tempfile.TemporaryDirectory(prefix="raptor-replay-") as tmp:
        if args.config is not None:
            config_path = args.config
        elif cap.config_text is not None:
            config_path = Path(tmp) / "recorded.toml"
            config_path.write_text(cap.config_text)
        else:
            raise UsageError("--config", "the capture holds no config file text; give the "
                                         "runtime config it was recorded with")
        cfg = load_config(config_path, check_devices=False)
        cfg = dataclasses.replace(
            cfg, mission=dataclasses.replace(cfg.mission, state_dir=str(Path(tmp) / "state")),
            link=dataclasses.replace(cfg.link, enabled=False))
        recorded_plans = [j.obj for j in cap.json if j.topic == "/plan"]
        if args.plan is not None:
            plan, start = load_plan(args.plan), args.start
        elif recorded_plans:
            plan = plan_from_json(recorded_plans[0]["plan"])
            start = bool(recorded_plans[0].get("start", False))
        else:
            plan, start = None, False
        collector = _Collector()
        runtime = Runtime(cfg, plan=plan, start=start, recorder=collector, journal_fsync=False,
                          transport_factory=lambda port, path, baudrate: session.transport(port))
        commands = [j for j in cap.json if j.topic == "/cmd"]
        mismatches: list[str] = []

        async def issue_commands() -> None:
            loop = asyncio.get_running_loop()
            for j in commands:
                await asyncio.sleep(max(0.0, j.t_s + session.offset_s - loop.time()))
                reply = await runtime.handle_command(j.obj["verb"], j.obj.get("args", {}))
                if reply != j.obj.get("reply"):
                    mismatches.append(f"{j.obj['verb']} at {j.t_s:.3f} s: replied {reply}, "
                                      f"recorded {j.obj.get('reply')}")

        # Shut down when the recorded run was asked to: at its /shutdown record; without one,
        # at the end of the capture but before the tick after the last recorded one (the
        # request came between them: later would run a tick the recording does not have).
        shutdowns = [j.t_s for j in cap.json if j.topic == "/shutdown"]
        rec_ticks = [j.obj for j in cap.json if j.topic == "/tick" and isinstance(j.obj, dict)
                     and "nominal_s" in j.obj and "start_s" in j.obj]
        tick_nominal = [t["nominal_s"] for t in rec_ticks]
        stop_s = session.end_s
        if shutdowns:
            stop_s = shutdowns[0]
        elif len(tick_nominal) >= 2:
            stop_s = min(stop_s, tick_nominal[-1]
                         + 0.999 * (tick_nominal[-1] - tick_nominal[-2]))

        async def until_end() -> None:
            loop = asyncio.get_running_loop()
            end = asyncio.create_task(asyncio.sleep(stop_s + session.offset_s - loop.time()))
            waits = {end}
            if args.stop_on_divergence:
                waits.add(asyncio.create_task(session.diverged.wait()))
            _, pending = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            for p in pending:
                p.cancel()
            runtime.request_shutdown("replay: end of the capture")

        async def main() -> int:
            offset = session.anchor(asyncio.get_running_loop())
            if rec_ticks:
                # the recorded tick grid, each tick run when the recorded one woke up
                runtime.tick_times = [(t["nominal_s"] + offset, t["start_s"] - t["nominal_s"],
                                       bool(t.get("waited", True))) for t in rec_ticks]
            async with asyncio.TaskGroup() as tg:
                rt = tg.create_task(runtime.run())
                tg.create_task(issue_commands())
                tg.create_task(until_end())
            return rt.result()

        if args.paced:
            def factory() -> asyncio.AbstractEventLoop:
                return asyncio.new_event_loop() if args.speed == 1.0 else ScaledEventLoop(
                    args.speed)
        else:
            factory = session.virtual_loop
        with asyncio.Runner(loop_factory=factory) as runner:
            code = runner.run(main())
        state = runtime.mission.state
        progress = runtime.state_dict(0.0)
        progress.pop("t_s", None)
        counters: dict[str, Any] = {d.name: {**d.client.stats.as_dict(), "errors": d.errors,
                                             "connects": d.connects}
                                    for d in runtime.roboclaws}
        counters["hedgehog"] = {k: v for k, v in runtime.hedgehog.reader.stats.items()
                                if k != "connected"} | {
            "fixes": runtime.hedgehog.fixes, "invalid_fixes": runtime.hedgehog.invalid_fixes}
        if runtime.estimator is not None:
            counters["estimator"] = dict(runtime.estimator.stats)
        return RuntimeOutcome(code, runtime.exit_reason, str(getattr(state, "value", state)),
                              collector.json, mismatches, progress, counters)
