"""``raptor replay FILE``: run the real runtime on a capture and report what it did.

The runtime gets a :class:`~raptor.capture.replay.ReplayTransport` for every port instead of a
serial device, the configuration recorded in the capture (or ``--config``), the plan recorded on
``/plan`` as ``{"plan": <plan JSON>, "start": bool}`` (or ``--plan``/``--start``), a private
state directory and no link; the commands recorded on ``/cmd`` are issued again at their
recorded times and their replies compared, and a blocked robot's replan results recorded on
``/replan`` are handed to the core at their recorded ticks (nothing is replanned again). It
runs on a virtual loop whose ticks fall on the recorded tick grid, as fast as possible, until
the recorded shutdown request (a ``/shutdown`` record, else the end of the capture or just
before the tick after the last recorded one; or the first divergence with
``--stop-on-divergence``);
``--paced`` runs on an ordinary loop at recorded speed (``--speed K``: K times faster).

It prints, in at most a screen, whether the replay reproduced the recording — every tx byte,
every tick's state, command and pose (:data:`TICK_KEYS`), every ``/pose`` estimate
(:data:`POSE_KEYS`) and every command reply, all compared exactly — then the mission outcome,
the counts, and the first difference of each kind with its values; ``--json`` gives the same
as data with the drivers' counters. Exit code 0 when the replay reproduced the recording, 1
when anything differs, 2 for a bad option or capture.

The call into ``raptor.runtime`` is :func:`run_runtime`, the only place that knows its API.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import itertools
import json
import math
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from raptor.errors import RaptorError, UsageError
from raptor.interrupt import Interrupted, raise_on_sigterm


@dataclass
class RuntimeOutcome:
    """What the replayed runtime did: its exit, its mission's progress, what it logged (the
    decoded channels, by topic) and its error counters (per device, and the estimator's)."""

    exit_code: int
    exit_reason: str
    mission_state: str
    logged: dict[str, list[Any]] = field(default_factory=dict)
    command_mismatches: list[dict[str, Any]] = field(default_factory=list)
    progress: dict[str, Any] = field(default_factory=dict)
    counters: dict[str, Any] = field(default_factory=dict)
    #: how many recorded /cmd commands were issued again
    commands: int = 0

    @property
    def ticks(self) -> list[dict[str, Any]]:
        return self.logged.get("/tick", [])


class _Collector:
    """The replayed runtime's "recorder": keeps its decoded channels; the transports are not
    tapped (the replay transports see every byte already)."""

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

    if not 0.01 <= args.speed <= 1000:
        raise UsageError("--speed", f"must be in [0.01, 1000], got {args.speed:g}")
    if args.start and not args.plan:
        raise UsageError("--start", "needs --plan FILE")
    if args.speed != 1.0 and not args.paced:
        raise UsageError("--speed", "only with --paced (the default replay is as fast as possible)")
    previous = signal.signal(signal.SIGTERM, raise_on_sigterm)  # like Ctrl-C, not a kill
    try:
        # reading makes ~10^5 records that live as long as the replay: no collection can free
        # any of them, and the collector's full passes over them cost more than the reading
        gc.disable()
        try:
            cap = read_capture(args.files)
        finally:
            gc.enable()
        gc.freeze()
        try:
            return _replay(cap, args)
        finally:
            gc.unfreeze()
    finally:
        signal.signal(signal.SIGTERM, previous)


def _replay(cap: Any, args: argparse.Namespace) -> int:
    from raptor.capture.replay import ReplaySession

    for p in cap.problems:
        print(f"warning: {p}", file=sys.stderr)
    session = ReplaySession(cap)
    outcome = run_runtime(session, args)
    if outcome.exit_reason in ("SIGINT", "SIGTERM"):  # the runtime took the signal itself
        raise Interrupted(outcome.exit_reason, "the replay did not finish: no verdict")
    report = session.report()
    summary = summarise(cap, outcome, report)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        _print(summary)
    return 0 if summary["reproduced"] else 1


#: what a replayed tick must reproduce of the recorded one, exactly. Not compared: ``start_s``,
#: ``late_s`` and ``waited`` (the replay's inputs: it runs each tick when the recorded one
#: woke up), ``end_s`` and ``overrun`` (how long the tick took on the recording machine)
TICK_KEYS = ("n", "nominal_s", "state", "v_m_s", "omega_rad_s", "cut", "pose")
#: a recorded tick this late shows a starved process (see the note printed after a difference)
STALL_S = 0.05
#: the /pose fields compared exactly
POSE_KEYS = ("x_m", "y_m", "yaw_rad", "v_m_s", "omega_rad_s", "position_sigma_m", "health")


def _differences(a: dict, b: dict, keys: tuple[str, ...] | None = None) -> dict[str, list]:
    """``{key: [replayed, recorded]}`` for the keys whose values differ (nested dicts by
    ``a.b`` keys)."""
    out: dict[str, list] = {}
    for k in keys if keys is not None else sorted({*a, *b}):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out |= {f"{k}.{kk}": v for kk, v in _differences(x, y).items()}
        elif x != y:
            out[k] = [x, y]
    return out


def summarise(cap: Any, outcome: RuntimeOutcome, report: Any) -> dict[str, Any]:
    """The replay's report as plain data (what ``--json`` prints)."""
    recorded: dict[str, list] = {}
    for j in cap.json:
        recorded.setdefault(j.topic, []).append(j.obj)
    ticks, rec_ticks = outcome.ticks, recorded.get("/tick", [])
    differing = [(i, d) for i, (a, b) in enumerate(zip(ticks, rec_ticks, strict=False))
                 if (d := _differences(a, b, TICK_KEYS))]
    first_tick = None
    if differing:
        i, d = differing[0]
        first_tick = {"index": i, "n": rec_ticks[i].get("n"),
                      "t_s": rec_ticks[i].get("nominal_s"),
                      "since_start_s": rec_ticks[i].get("nominal_s", 0.0) - cap.start_ns / 1e9,
                      "differences": d,
                      # the tick before it (which matched), for context
                      "previous": None if i == 0 else {
                          k: rec_ticks[i - 1].get(k) for k in TICK_KEYS}}
    states = [j.get("state") for j in outcome.logged.get("/mission/state", [])]
    rec_states = [j.get("state") for j in recorded.get("/mission/state", [])]
    n_ticks_differing = len(differing) + abs(len(ticks) - len(rec_ticks))
    traj = _trajectory(outcome.logged.get("/pose", []), recorded.get("/pose", []))
    divergence = report.divergence
    start_s = cap.start_ns / 1e9
    # times in the text are seconds since the capture's start, as in `raptor capture dump`
    shown = None if divergence is None else dataclasses.replace(
        divergence, t_s=divergence.t_s - start_s,
        recorded_t_s=None if divergence.recorded_t_s is None
        else divergence.recorded_t_s - start_s)
    reproduced = (report.ok and not outcome.command_mismatches and n_ticks_differing == 0
                  and traj["differing"] == 0 and traj["poses"] == traj["recorded_poses"])
    first_t = [t for t in (
        None if divergence is None else (divergence.recorded_t_s or divergence.t_s),
        None if first_tick is None else first_tick["t_s"],
        None if traj["first_differing"] is None else traj["first_differing"]["t_s"],
        *(m["t_s"] + start_s for m in outcome.command_mismatches[:1])) if t is not None]
    until = min(first_t) if first_t else math.inf
    stalled = [t.get("late_s", 0.0) for t in rec_ticks
               if t.get("late_s", 0.0) > STALL_S and t.get("nominal_s", 0.0) <= until]
    return {
        "reproduced": reproduced,
        # ticks of the recording (before the first difference) that ran over STALL_S late
        "stalls_before_first_difference": {"ticks": len(stalled),
                                           "max_late_s": max(stalled, default=0.0)},
        "exit_code": outcome.exit_code,
        "exit_reason": outcome.exit_reason,
        "mission_state": outcome.mission_state,
        "progress": outcome.progress,
        "mission_states": {"replayed": states, "recorded": rec_states},
        "ticks": {"replayed": len(ticks), "recorded": len(rec_ticks),
                  "differing": n_ticks_differing, "compared_keys": list(TICK_KEYS),
                  "first_differing": first_tick},
        "trajectory": traj,
        "divergence": None if shown is None else str(shown),
        "divergence_detail": None if divergence is None else {
            "port": divergence.port, "t_s": divergence.t_s,
            "recorded_t_s": divergence.recorded_t_s, "tx_offset": divergence.tx_offset,
            "expected": divergence.expected.hex(" "), "got": divergence.got.hex(" "),
            "expected_decoded": _requests(divergence.port, cap, divergence.expected),
            "got_decoded": _requests(divergence.port, cap, divergence.got),
            "reason": divergence.reason},
        "commands": {"replayed": outcome.commands, "differing": len(outcome.command_mismatches),
                     "mismatches": outcome.command_mismatches},
        "counters": outcome.counters,
        "ports": {p: vars(r) | {"complete": r.complete} for p, r in report.ports.items()},
    }


def _requests(port: str, cap: Any, data: bytes) -> list[str]:
    """The RoboClaw requests in ``data`` (empty for other ports, or bytes that start mid-frame)."""
    from raptor.capture.frames import Decoder, device_of

    dec = Decoder(device_of(port, cap.devices.get(port, {})))
    return [str(f) for f in dec.tx(data) if str(f).startswith("-> ") and "not a" not in str(f)]


def _trajectory(replayed: list[dict], recorded: list[dict]) -> dict[str, Any]:
    """The replayed ``/pose`` estimates, compared with the recorded ones at the same times."""
    rec = {p.get("t_s"): p for p in recorded}
    pairs = [(p, r) for p in replayed if (r := rec.get(p.get("t_s"))) is not None]
    diffs = [math.hypot(p["x_m"] - r["x_m"], p["y_m"] - r["y_m"]) for p, r in pairs]
    differing = [(p, d) for p, r in pairs if (d := _differences(p, r, POSE_KEYS))]
    xs = [p["x_m"] for p in replayed]
    ys = [p["y_m"] for p in replayed]
    path_m = sum(math.dist(a, b) for a, b in itertools.pairwise(zip(xs, ys, strict=True)))

    def pose(p: dict | None) -> list[float] | None:
        return None if p is None else [p["x_m"], p["y_m"], p["yaw_rad"]]

    return {
        "poses": len(replayed),
        "recorded_poses": len(recorded),
        "compared": len(diffs),
        "differing": len(differing) + len(replayed) - len(pairs),
        "first_differing": None if not differing else
        {"t_s": differing[0][0].get("t_s"), "differences": differing[0][1]},
        "first": pose(replayed[0] if replayed else None),
        "last": pose(replayed[-1] if replayed else None),
        "recorded_last": pose(recorded[-1] if recorded else None),
        "path_m": path_m,
        "bounds_m": None if not xs else [min(xs), min(ys), max(xs), max(ys)],
        "max_diff_from_recorded_m": max(diffs) if diffs else None,
    }


def _print(s: dict[str, Any]) -> None:
    """At most a screen: the verdict, the outcome, the counts, the first difference."""
    t, tr, c = s["ticks"], s["trajectory"], s["commands"]
    if s["reproduced"]:
        print(f"replay:     reproduced: every tx byte, {t['recorded']} ticks, "
              f"{tr['recorded_poses']} poses and {c['replayed']} command replies as recorded")
    else:
        what = [w for w, bad in (("tx bytes", s["divergence"] is not None),
                                 ("ticks", t["differing"] > 0),
                                 ("poses", tr["differing"] > 0
                                  or tr["poses"] != tr["recorded_poses"]),
                                 ("command replies", c["differing"] > 0),
                                 ("bytes served", not all(p["complete"]
                                                          for p in s["ports"].values())))
                if bad]
        print(f"replay:     NOT reproduced: {', '.join(what)} differ (details: --json)")
    print(f"mission:    {s['mission_state']} (runtime exit {s['exit_code']}: {s['exit_reason']})")
    p = s["progress"]
    if p:
        print(f"progress:   rows {p.get('rows_completed')} of {p.get('n_rows')}, "
              f"motion {p.get('motion_index')}/{p.get('n_motions')}")
    print(f"ticks:      {t['replayed']} replayed, {t['recorded']} recorded, "
          f"{t['differing']} differing")

    def fmt_pose(pose: list[float] | None) -> str:
        return "-" if pose is None else "({:.3f}, {:.3f}, {:.3f})".format(*pose)

    diff = tr["max_diff_from_recorded_m"]
    print(f"trajectory: {tr['poses']} poses ({tr['recorded_poses']} recorded, "
          f"{tr['differing']} differing), {tr['path_m']:.3f} m, first {fmt_pose(tr['first'])}, "
          f"last {fmt_pose(tr['last'])}; max distance from the recorded "
          f"{'-' if diff is None else f'{diff:.3g}'} m")
    print(f"commands:   {c['replayed']} issued again, {c['differing']} replies differing")
    print(f"divergence: {s['divergence'] or 'none: every transmitted byte as recorded'}")
    d = s["divergence_detail"]
    if d and (d["expected_decoded"] or d["got_decoded"]):
        print(f"            expected {'; '.join(d['expected_decoded']) or '?'}, "
              f"got {'; '.join(d['got_decoded']) or '?'}")
    for port, r in sorted(s["ports"].items()):
        print(f"port {port}: tx {r['tx_bytes_matched']}/{r['tx_bytes_recorded']} bytes "
              f"reproduced, rx {r['rx_bytes_served']}/{r['rx_bytes_recorded']} served"
              + (f" (+{r['rx_bytes_after_shutdown']} arrived while stopping)"
                 if r.get("rx_bytes_after_shutdown") else "") + ", "
              f"{r['losses_replayed']} losses, {r['opens']} opens")
    st = s["stalls_before_first_difference"]
    if not s["reproduced"] and st["ticks"]:
        print(f"note:       before its first difference the recorded process was starved "
              f"({st['ticks']} ticks over {STALL_S * 1000:.0f} ms late, up to "
              f"{st['max_late_s']:.2f} s): what a driver decides on waking from such a stall "
              "depends on how late it woke, which no capture holds (docs/capture.md, Known "
              "limits)")
    first = t["first_differing"]
    if first:
        print(f"first differing tick: n={first['n']} at {first['since_start_s']:.6f} s "
              f"(tick {first['index'] + 1} of {t['recorded']}):")
        _print_differences(first["differences"])
        prev = first["previous"]
        if prev:
            print(f"    the tick before (as recorded and replayed): state {prev['state']}, "
                  f"v {_short(prev['v_m_s'])} m/s, ω {_short(prev['omega_rad_s'])} rad/s")
    if tr["first_differing"]:
        print(f"first differing pose: at t_s={tr['first_differing']['t_s']:.6f}:")
        _print_differences(tr["first_differing"]["differences"])
    if c["mismatches"]:
        m = c["mismatches"][0]
        print(f"first differing reply: {m['verb']} at {m['t_s']:.6f} s"
              f" ({c['differing']} in all):")
        _print_differences(m["differences"])


def _print_differences(d: dict[str, list], limit: int = 6) -> None:
    for k, (a, b) in list(d.items())[:limit]:
        print(f"    {k}: replayed {_short(a)}, recorded {_short(b)}")
    if len(d) > limit:
        print(f"    … and {len(d) - limit} more (--json)")


def _short(v: Any) -> str:
    text = json.dumps(v)
    return text if len(text) <= 80 else text[:77] + "..."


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
    from raptor.runtime.blocked_replan import ReplanResult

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
        # a replan's result arrived from a worker thread at a moment no clock reproduces: the
        # recording says at which tick it entered the core, and the replay hands it in there
        replans = {int(j.obj["n"]): ReplanResult.from_json(j.obj["result"])
                   for j in cap.json if j.topic == "/replan" and isinstance(j.obj, dict)}
        runtime = Runtime(cfg, plan=plan, start=start, recorder=collector, journal_fsync=False,
                          transport_factory=lambda port, path, baudrate: session.transport(port),
                          tap_transports=False, replan_results=replans)
        commands = [j for j in cap.json if j.topic == "/cmd"]
        mismatches: list[dict[str, Any]] = []

        async def issue_commands() -> None:
            loop = asyncio.get_running_loop()
            for j in commands:
                await asyncio.sleep(max(0.0, j.t_s + session.offset_s - loop.time()))
                reply = await runtime.handle_command(j.obj["verb"], j.obj.get("args", {}))
                recorded_reply = j.obj.get("reply")
                if reply != recorded_reply:
                    diff = (_differences(reply, recorded_reply) if isinstance(reply, dict)
                            and isinstance(recorded_reply, dict)
                            else {"reply": [reply, recorded_reply]})
                    mismatches.append({"verb": j.obj["verb"], "t_s": j.t_s - session.start_s,
                                       "differences": diff})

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
                feeders = [tg.create_task(issue_commands()), tg.create_task(until_end())]

                def stopped_by_signal(_: asyncio.Task) -> None:
                    if runtime.exit_reason in ("SIGINT", "SIGTERM"):  # paced: do not wait
                        for f in feeders:                             # for the capture's end
                            f.cancel()
                rt.add_done_callback(stopped_by_signal)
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
                              collector.json, mismatches, progress, counters, len(commands))
