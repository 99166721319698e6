"""The battery-swap scenario (issue 15 §5): a mission on a shipped ceiling whose pack cannot
finish it stops safely part-way, is resumed after a swap across a restart of ``raptor run``,
and completes with nothing driven twice beyond the row it stopped in.

Why a *worn* pack: the runtime checks the plan's predicted energy against the battery before it
starts (``check_start``), so a pack that is honestly too low is refused at the start, never
stopped part-way. What stops a mission part-way on a real robot is a pack that holds less than
the runtime takes it for — a worn or wrong pack (the runtime assumes the robot's 2800 mAh
nameplate, ``raptor.estimation.battery.DEFAULT_PACK``). So the simulated pack here is small
(``capacity_mah``) and started at a state of charge whose voltage says enough for the whole plan
on the nameplate; the runtime's battery estimator (voltage fused with coulomb counting) sees the
charge fall faster than counted and the policy ends the row and stops for a swap. The runtime's
``battery_cutoff_soc`` is raised to 0.12 (a site's rule; the default is 0.10) because the
estimator follows the voltage with a 60 s time constant: on a pack 3–13 × smaller than it
thinks, it lags the true charge by 1–3 points, and 0.10 would leave the row's end close to the
controllers' 10.5 V cut-off. (The same lag makes an early stop impossible: a pack whose voltage
passes the start check for the whole plan takes at least a time constant or so to be seen
short, so the stop comes past the first half of B1's 100 s mission and about half way through
B3's.)

A swap powers the robot down, so the runtime is shut down (as systemd stops it: motors
stopped, cursor journaled), the simulated pack swapped for a full one and a fresh runtime started
on the same state folder; it resumes from the journal by itself. The run is
:func:`raptor.sim.swap.run_swap`, in lockstep and in a process of its own
(``python -m tools.faults.battery_swap --case short|long --out DIR``): unlike the campaign's
other scenarios on the 2 × 1 m bed, a mission on a real ceiling lasts minutes, and on the
campaign's scaled clock a loaded host starves it into overrun faults long before the battery
runs down (both attempts on B1 under load 10–15, 2026-12-17); in lockstep it is slower, never
faulty.

Checks (:func:`judge`): the runtimes exited cleanly, the stop's reason published
(``battery: …``), paused for a swap, the wheels at rest in every stopped state, the stop pose
safe (the policy's own rule on the ground truth: the body's turning disc at least
``safe_gap_m`` − 5 cm of tracking from every opening), the restart resuming at the motion after
the stop (the restarted runtime's capture: ``start, resuming at motion N``), the mission
``done`` with every row in the journal, both captures readable, the fused pose within 0.10 m of
the truth, no contact, no fall, and the rows driven twice (ground truth, before the swap and
after it) at most the one it stopped in, every row driven.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from raptor.bed import load_bed
from raptor.estimation.battery import LipoPack
from raptor.geofence import DEFAULT_BODY
from raptor.mission.battery_policy import BatteryPolicyConfig
from raptor.plan import MotionRole, Plan, Straight, plan_from_json
from raptor.sim.config import with_bed_bounds
from raptor.sim.plant import BatteryConfig
from tools.faults.bed import AT_REST_STATES, ROOT, ScenarioError
from tools.faults.scenarios import Context, Scenario
from tools.faults.verdict import _TRACE, Result

#: the runtime's policy cutoff in this scenario (see the module docstring)
CUTOFF_SOC = 0.12
#: ground-truth tracking allowed against the policy's safe gap
TRACKING_M = 0.05
#: a row counts as driven in a run when this share of it was driven along (ground truth)
DRIVEN_SHARE = 0.5


@dataclass(frozen=True)
class SwapCase:
    """What to plan and which worn pack to start with."""

    bed_file: str
    pop: int | None            # the planner's budget (None: its default for the bed)
    gens: int | None
    capacity_mah: float        # the pack's true capacity (the runtime assumes 2800 mAh)
    initial_soc: float


#: the short set: B1 (4 × 2 m, 4 rows, ~100 s of mission), a small planning budget
SHORT = SwapCase("b1-rods-4x2", 12, 3, capacity_mah=220.0, initial_soc=0.15)
#: the long set: B3 (the L-shaped 10 × 8 m ceiling with a hatch, ~940 s), as the demo plans it
LONG = SwapCase("b3-l-shape", None, None, capacity_mah=940.0, initial_soc=0.19)


def make_plan(case: SwapCase, out: Path) -> dict[str, Any]:
    """``raptor plan`` for the case's bed (the ceiling planner, seed 1), as the demo asks."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "plan.json"
    cmd = [sys.executable, "-m", "raptor", "plan", "--bed-file", case.bed_file,
           "--seed", "1", "--out", str(path), "--quiet"]
    if case.pop is not None:
        cmd += ["--pop", str(case.pop)]
    if case.gens is not None:
        cmd += ["--gens", str(case.gens)]
    log_path = out / "plan.log"
    with log_path.open("w") as log:
        code = subprocess.run(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, timeout=1800,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}).returncode
    if code != 0:
        raise ScenarioError(f"raptor plan failed ({code}): "
                            f"{log_path.read_text().strip()[-200:]}")
    return json.loads(path.read_text())


def row_ids(plan: Plan) -> list[int]:
    return sorted({m.row for m in plan.motions
                   if isinstance(m, Straight) and m.role is MotionRole.ROW and m.row is not None})


def rows_driven(plan: Plan, truth: np.ndarray, bin_m: float = 0.1) -> set[int]:
    """The rows driven along in ``truth`` (rows t, x, y, yaw, v): at least
    :data:`DRIVEN_SHARE` of the row's length passed within 5 cm of its line, heading its way,
    moving."""
    out: set[int] = set()
    if len(truth) == 0:
        return out
    for m in plan.motions:
        if not (isinstance(m, Straight) and m.role is MotionRole.ROW and m.length_m > 0):
            continue
        a, b = np.array(m.from_m), np.array(m.to_m)
        u = (b - a) / m.length_m
        rel = truth[:, 1:3] - a
        along = rel @ u
        across = np.abs(rel @ np.array([-u[1], u[0]]))
        heading = math.atan2(u[1], u[0])
        dyaw = np.abs((truth[:, 3] - heading + math.pi) % (2 * math.pi) - math.pi)
        on = (across < 0.05) & (dyaw < 0.3) & (truth[:, 4] > 0.02) & (along >= 0) \
            & (along <= m.length_m)
        n_bins = max(1, int(m.length_m / bin_m))
        hit = np.unique(np.minimum((along[on] / bin_m).astype(int), n_bins - 1))
        if len(hit) >= DRIVEN_SHARE * n_bins:
            assert m.row is not None
            out.add(m.row)
    return out


def load_truth(path: Path) -> np.ndarray:
    rows = []
    with path.open() as f:
        for line in f:
            d = json.loads(line)
            rows.append((d["t_s"], d["x_m"], d["y_m"], d["yaw_rad"], d["v_m_s"]))
    return np.array(rows).reshape(-1, 5)


def stop_gap_m(bed_file: str, x_m: float, y_m: float) -> float:
    """The body's turning disc at (x, y) to the nearest opening (inf: the bed has none)."""
    bed = load_bed(bed_file)
    if bed.openings.is_empty:
        return math.inf
    return float(shapely.distance(shapely.Point(x_m, y_m), bed.openings)
                 - DEFAULT_BODY.turn_radius_m)



# ---- the run (a process of its own: the lockstep loop is not the campaign's scaled one) ------


def run_case(case: SwapCase, out: Path, speed: float, wall_timeout_s: float | None,
             resume_for_s: float | None = None, plan_path: Path | None = None) -> dict:
    """Plan the case's bed, run :func:`raptor.sim.swap.run_swap`, return what the verdict
    needs (also written to ``out/result.json``)."""
    from raptor.sim.lockstep import LockstepSetup
    from raptor.sim.swap import run_swap
    from raptor.sim.world import WorldConfig

    if plan_path is not None:
        out.mkdir(parents=True, exist_ok=True)
        plan_doc = json.loads(plan_path.read_text())
        (out / "plan.json").write_text(json.dumps(plan_doc))
    else:
        plan_doc = make_plan(case, out)
    plan = plan_from_json(plan_doc)
    s = plan.start
    world = with_bed_bounds(dataclasses.replace(
        WorldConfig(), bed_file=case.bed_file,
        start=(s.x_m, s.y_m, math.remainder(s.yaw_rad, math.tau)),
        battery=BatteryConfig(capacity_mah=case.capacity_mah, initial_soc=case.initial_soc)))
    predicted_s = float(plan_doc["predicted"]["time_s"])
    limit = wall_timeout_s or max(600.0, 3.0 * predicted_s)
    setup = LockstepSetup(world, out / "sim", link_enabled=False, wall_timeout_s=limit)

    def on_state(phase: int, st: dict[str, Any], t_s: float) -> None:
        print(f"[run {phase}] t {t_s:8.1f} s  {st.get('state')}: {st.get('reason', '')}"[:160],
              flush=True)

    r = run_swap(setup, plan, speed,
                 config_changes={"mission": {"battery_cutoff_soc": CUTOFF_SOC}},
                 resume_for_s=resume_for_s, on_state=on_state)
    doc = {"case": dataclasses.asdict(case), "plan": str(out / "plan.json"),
           "predicted_s": predicted_s, "predicted_j": float(plan_doc["predicted"]["energy_j"]),
           "phases": [None if p is None else {
               "exit_code": p.exit_code, "exit_reason": p.exit_reason, "states": p.states,
               "started_s": p.started_s, "ended_s": p.ended_s,
               "last_state": {k: v for k, v in p.last_state.items()
                              if k in ("state", "reason", "motion_index", "rows_completed",
                                       "battery_stop")}}
               for p in (r.first, r.second)],
           "swap_t_s": r.swap_t_s, "stop": r.stop, "sim_s": r.sim_s, "wall_s": r.wall_s,
           "achieved_speed": r.achieved_speed, "collisions": r.collisions, "fall": r.fall,
           "truth": str(out / "sim" / "truth.jsonl"), "captures": str(out / "sim" / "captures"),
           "journal": str(out / "sim" / "state" / "journal.json")}
    (out / "samples.json").write_text(json.dumps(r.samples))
    (out / "result.json").write_text(json.dumps(doc, indent=1, default=str))
    return doc


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m tools.faults.battery_swap",
                                description="one battery-swap run in lockstep (the campaign's "
                                            "battery-swap scenarios call it)")
    p.add_argument("--case", choices=("short", "long"), required=True)
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--speed", type=float, default=10.0, metavar="K",
                   help="lockstep pace: at most K × real time (default 10)")
    p.add_argument("--wall-timeout", type=float, default=None, metavar="S")
    p.add_argument("--capacity-mah", type=float, default=None,
                   help="the worn pack's capacity instead of the case's")
    p.add_argument("--initial-soc", type=float, default=None,
                   help="its state of charge at the start instead of the case's")
    p.add_argument("--resume-for", type=float, default=None, metavar="S",
                   help="end the resumed run after S loop seconds (a partial measurement: "
                        "the stop, the swap and the resume, not the end)")
    p.add_argument("--plan", default=None, metavar="FILE",
                   help="drive this plan (made for the case's bed) instead of planning")
    a = p.parse_args(argv)
    case = SHORT if a.case == "short" else LONG
    if a.capacity_mah is not None:
        case = dataclasses.replace(case, capacity_mah=a.capacity_mah)
    if a.initial_soc is not None:
        case = dataclasses.replace(case, initial_soc=a.initial_soc)
    doc = run_case(case, Path(a.out), a.speed, a.wall_timeout, a.resume_for,
                   None if a.plan is None else Path(a.plan))
    print(f"done: {doc['phases'][-1] and doc['phases'][-1]['last_state'].get('state')}, "
          f"x{doc['achieved_speed']:.2f}, {doc['wall_s']:.0f} s wall", flush=True)
    return 0


# ---- the verdict ----------------------------------------------------------------------------


def _moving_while_stopped_s(samples: list, grace_s: float = 1.0) -> float:
    worst, since, entered, prev = 0.0, None, None, ""
    for t, state, wheel, _v, _zero in samples:
        if state != prev:
            entered, prev = t, state
        if state in AT_REST_STATES and entered is not None and t - entered > grace_s \
                and wheel >= 0.003:
            since = t if since is None else since
            worst = max(worst, t - since)
        else:
            since = None
    return worst


def judge(res: Result, doc: dict, log_text: str) -> None:
    m = res.metrics
    case = SwapCase(**doc["case"])
    plan = plan_from_json(json.loads(Path(doc["plan"]).read_text()))
    first, second = doc["phases"]
    m.update(bed_file=case.bed_file, n_rows=len(row_ids(plan)), n_motions=len(plan.motions),
             predicted_s=round(doc["predicted_s"], 1), predicted_j=round(doc["predicted_j"], 1),
             pack_mah=case.capacity_mah, initial_soc=case.initial_soc,
             achieved_speed=round(doc["achieved_speed"], 2), wall_s=round(doc["wall_s"], 1))
    res.check("crash", not _TRACE.search(log_text) and all(
        p is None or p["exit_code"] == 0 for p in doc["phases"]),
        "traceback/CRITICAL in the log or a runtime exited non-zero")
    decided = next(((t, r) for t, _s, r in first["states"] if "battery:" in r), None)
    stop = doc["stop"]
    m["decision"] = decided[1] if decided else None
    res.check("stop reason published", decided is not None, "no state with a battery reason")
    res.check("stopped for a swap", stop.get("state") == "paused"
              and "for a swap" in str(stop.get("reason")),
              f"{stop.get('state')}: {stop.get('reason')}")
    gap = stop_gap_m(case.bed_file, stop["x_m"], stop["y_m"])
    safe_gap = BatteryPolicyConfig().safe_gap_m
    true_pack = LipoPack(capacity_ah=case.capacity_mah / 1000.0)
    m.update(stop_pose=[round(stop["x_m"], 3), round(stop["y_m"], 3),
                        round(stop["yaw_rad"], 3)],
             stop_soc=round(stop["soc"], 4), stop_v=round(stop["battery_v"], 2),
             stop_left_j=round(true_pack.remaining_j(stop["soc"]), 1),
             stop_gap_m=None if math.isinf(gap) else round(gap, 3),
             energy_before_swap_j=round(stop["energy_j"], 1))
    res.check("safe stop pose", gap >= safe_gap - TRACKING_M,
              f"turning disc {gap:.3f} m from an opening, needs {safe_gap} m")
    samples = json.loads((Path(doc["plan"]).parent / "samples.json").read_text())
    moving = m["moving_while_stopped_s"] = round(_moving_while_stopped_s(samples), 3)
    res.check("motors", moving == 0.0, f"wheels turned {moving:.2f} s in a stopped state")
    stop_after = (stop.get("battery_stop") or {}).get("stop_after")
    if second is None:
        res.check("resumed", False, "no second run (no swap)")
        return
    resumed = _resume_reason(Path(doc["captures"]))
    m["resume_status"] = resumed
    want = f"resuming at motion {stop_after + 1}" if stop_after is not None else "resuming"
    res.check("resumed", want in resumed, f"{resumed!r}, want {want!r}")
    final = second["last_state"]
    res.check("mission", final.get("state") == "done",
              f"{final.get('state')}: {final.get('reason')}")
    _journal(res, doc, plan)
    _capture_and_pose(res, doc)
    res.check("walls", doc["collisions"] == 0, f"{doc['collisions']} contacts with the bed")
    res.check("falls", doc["fall"] is None, f"fell: {doc['fall']}")
    truth = load_truth(Path(doc["truth"]))
    swap = doc["swap_t_s"]
    before = rows_driven(plan, truth[truth[:, 0] < swap])
    after = rows_driven(plan, truth[truth[:, 0] >= swap])
    twice = sorted(before & after)
    stopped_row = None
    if stop_after is not None:
        rows = [mo.row for mo in plan.motions[:stop_after + 1]
                if isinstance(mo, Straight) and mo.role is MotionRole.ROW]
        stopped_row = rows[-1] if rows else None
    m.update(rows_before=sorted(before), rows_after=sorted(after), rows_twice=twice,
             stopped_row=stopped_row, stop_after_motion=stop_after)
    res.check("rows twice", set(twice) <= {stopped_row},
              f"rows {twice} driven before and after the swap (stopped in row {stopped_row})")
    missing = sorted(set(row_ids(plan)) - before - after)
    res.check("rows driven", not missing, f"rows {missing} never driven (ground truth)")
    t_start = next((t for t, st, _r in first["states"] if st not in ("idle", "")),
                   first["started_s"])
    t_resumed = next((t for t, st, _r in second["states"] if st not in ("idle", "")),
                     second["started_s"])
    t_done = next((t for t, st, _r in second["states"] if st == "done"), None)
    t_paused = next((t for t, st, r in first["states"] if st == "paused" and "swap" in r),
                    None)
    if t_done is not None and t_paused is not None:
        m["mission_s"] = round(t_paused - t_start + t_done - t_resumed, 1)
        m["mission_to_stop_s"] = round(t_paused - t_start, 1)


def _resume_reason(captures: Path) -> str:
    """The restarted runtime's first mission transition, from its capture (the newest file):
    ``start, resuming at motion N``."""
    from raptor.capture.reader import CaptureError, read_capture

    files = sorted(captures.glob("*.mcap"))
    try:
        cap = read_capture(files[-1]) if files else None
    except CaptureError as exc:
        return f"(capture unreadable: {exc})"
    first = next((j.obj for j in cap.json if j.topic == "/mission/state"), None) if cap else None
    return str(first.get("reason", "")) if isinstance(first, dict) else ""


def _journal(res: Result, doc: dict, plan: Plan) -> None:
    from raptor.mission.journal import Journal
    from raptor.plan import plan_hash

    try:
        entry = Journal(Path(doc["journal"])).read()
    except ValueError as exc:
        res.check("journal", False, f"unreadable: {exc}")
        return
    rows = row_ids(plan)
    ok = entry is not None and entry.plan_id == plan_hash(plan) and entry.state == "done" \
        and sorted(entry.rows_completed) == rows
    res.metrics["rows_completed"] = None if entry is None else list(entry.rows_completed)
    res.check("journal", ok, "missing" if entry is None else
              f"{entry.state}, rows {list(entry.rows_completed)}, want {rows}")


def _capture_and_pose(res: Result, doc: dict) -> None:
    from raptor.capture.reader import CaptureError, read_capture
    from raptor.sim import report as rep

    try:
        cap = read_capture(Path(doc["captures"]))
    except CaptureError as exc:
        res.check("capture", False, str(exc))
        return
    res.metrics["capture_files"] = len(cap.files)
    res.check("capture", not cap.problems and len(cap.files) >= 2,
              f"{len(cap.files)} files, problems {[str(p) for p in cap.problems][:2]}")
    errors = rep.position_errors(rep.fused_from_capture(cap), rep.load_truth(doc["truth"]))
    worst = float(errors.max()) if len(errors) else math.inf
    res.metrics["pose_max_m"] = round(worst, 4)
    res.check("pose", worst <= 0.10, f"max error {worst:.3f} m > 0.10 m")


def battery_swap(which: str) -> Any:
    async def fn(ctx: Context, res: Result) -> None:
        out = ctx.dir(res)
        out.mkdir(parents=True, exist_ok=True)
        log_path = out / "run.log"
        with log_path.open("w") as log:
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "tools.faults.battery_swap", "--case", which, "--out",
                str(out), cwd=str(ROOT), stdout=log, stderr=subprocess.STDOUT,
                stdin=asyncio.subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(ROOT)})
            try:
                code = await proc.wait()
            finally:
                if proc.returncode is None:
                    proc.kill()
                    await proc.wait()
        text = log_path.read_text(errors="replace")
        if code != 0 or not (out / "result.json").exists():
            res.error = f"the swap run failed ({code}): {text.strip()[-300:]}"
            return
        judge(res, json.loads((out / "result.json").read_text()), text)
        m = res.metrics
        res.outcome = (f"stopped after row {m.get('stopped_row')} of {m.get('n_rows')} rows, "
                       f"swapped, restarted, {(m.get('resume_status') or '')[:30]}; done"
                       if res.passed else "see the checks")
        res.figure = (f"stop after motion {m.get('stop_after_motion')} at "
                      f"{m.get('stop_pose')}, soc {m.get('stop_soc')} ({m.get('stop_left_j')} "
                      f"J left), rows twice {m.get('rows_twice')}, mission "
                      f"{m.get('mission_s')} s of {m.get('predicted_s')} s predicted")

    return fn


SCENARIOS: list[Scenario] = [
    Scenario("battery-swap-b1", "7 battery", "worn pack on B1: too little to finish, stop "
             "for a swap, restart, resume", battery_swap("short")),
    Scenario("battery-swap-b3", "7 battery", "worn pack on B3: too little to finish, stop "
             "for a swap, restart, resume", battery_swap("long"), short=False),
]


if __name__ == "__main__":
    sys.exit(main())
