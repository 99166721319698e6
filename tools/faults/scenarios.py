"""The mission scenarios: one fault each, injected into the simulated robot while the real
runtime drives a zig-zag, then judged by :mod:`tools.faults.verdict`.

Each scenario is an ``async def (ctx, res)`` that runs one or more :class:`~tools.faults.bed.Bed`
missions, injects its fault at a defined point of the mission (usually 40 % along a row, by
ground truth), states what it expects (mission outcome and reason, time to a safe stop) as
checks, and leaves the common checks to :func:`~tools.faults.verdict.standard_checks`.
Times are loop seconds (the scaled clock), so the figures read as on the real robot.
"""

from __future__ import annotations

import asyncio
import signal
import sys
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.marvelmind.sim import Outage
from drivers.roboclaw.sim import SimFaults
from raptor.capture.reader import CaptureError, read_capture
from raptor.sim.plant import BatteryConfig
from raptor.sim.world import HedgehogConfig
from tools.faults.bed import Bed, BedSpec, ScenarioError
from tools.faults.verdict import Result, standard_checks

#: loop seconds a whole clean mission may take on the short bed (it takes ~25 s)
MISSION_S = 120.0
#: a controller that loses its host stops by its serial timeout (0.5 s) plus the motors' lag
SAFE_STOP_S = 1.0


@dataclass
class Context:
    out: Path
    speed: float
    long: bool

    def spec(self, **kw: Any) -> BedSpec:
        bed = dict(length_m=2.0, width_m=2.0, n_rows=4) if self.long else {}
        return BedSpec(speed=self.speed, **{**bed, **kw})

    def dir(self, res: Result) -> Path:
        return self.out / "runs" / res.id


ScenarioFn = Callable[[Context, Result], Awaitable[None]]


@dataclass(frozen=True)
class Scenario:
    id: str
    group: str
    fault: str
    fn: ScenarioFn
    short: bool = True


async def run_bed(ctx: Context, res: Result, spec: BedSpec,
                  body: Callable[[Bed], Awaitable[None]], **checks: Any) -> Bed:
    """Run one mission with ``body`` driving it; the standard checks follow even when the body
    failed (a timeout still says whether the motors were safe and the capture intact)."""
    bed = Bed(spec, ctx.dir(res))
    try:
        async with bed:
            await body(bed)
    except ScenarioError as exc:
        res.error = str(exc)
    res.metrics["capture"] = str(bed.capture_dir)
    standard_checks(res, bed, **checks)
    return bed


async def _to_the_end(bed: Bed, res: Result, timeout_s: float = MISSION_S) -> str:
    """Wait for the mission to end; checks it is ``done`` with every row driven."""
    t0 = bed.t0
    state = bed.state
    try:
        await bed.wait_state(("done", "fault", "estop"), timeout_s)
        state = bed.state
    finally:
        res.metrics["mission_s"] = round(asyncio.get_running_loop().time() - t0, 1)
    res.check("mission", state == "done", f"ended {state!r}: {bed.status_text}")
    return state


# ---- 1. serial faults on the RoboClaw links ---------------------------------------------------


def serial(side: str, faults: SimFaults) -> ScenarioFn:
    async def fn(ctx: Context, res: Result) -> None:
        key = "front_faults" if side == "front" else "back_faults"

        async def body(bed: Bed) -> None:
            await bed.wait_state(("aligning", "row"), 30.0)
            await _to_the_end(bed, res)
            sim = bed.world.front if side == "front" else bed.world.back
            st = sim.stats
            res.metrics.update(requests=st.requests, corrupted=st.corrupted_replies,
                               dropped=st.dropped_replies, delayed=st.delayed_replies)
            pauses = [s for _, s, text in bed.states if s == "paused"]
            res.metrics["pauses"] = len(pauses)
            res.check("injected", st.corrupted_replies + st.dropped_replies
                      + st.delayed_replies > 0, "no fault was injected")

        bed = await run_bed(ctx, res, ctx.spec(world_changes={key: faults}), body)
        m = res.metrics
        hit = m.get("corrupted") or m.get("dropped") or m.get("delayed") or 0
        res.outcome = f"{bed.end_state}, {m.get('pauses', 0)} pauses"
        res.figure = (f"{hit}/{m.get('requests', 0)} replies hit; pose max "
                      f"{m.get('pose_max_m', float('nan')):.3f} m")
    return fn


def serial_all_late(side: str) -> ScenarioFn:
    """Every reply 30 ms late: the controller hears us but we never hear it in time. The
    mission must hold (not drive blind) with the motors stopped."""
    async def fn(ctx: Context, res: Result) -> None:
        async def body(bed: Bed) -> None:
            await bed.wait_row(0, 0.4, 60.0)
            sim = bed.world.front if side == "front" else bed.world.back
            t = asyncio.get_running_loop().time()
            sim.faults = SimFaults(delay_s=0.03, delay_rate=1.0)
            await bed.wait_state("paused", 2.0)
            res.check("reason", f"roboclaw_{side}" in bed.status_text, bed.status_text)
            rest = res.metrics["safe_stop_s"] = await bed.wait_rest(t)
            res.check("safe stop", rest <= SAFE_STOP_S + 0.5, f"time to rest {rest} s")
            await asyncio.sleep(3.0)
            res.check("held", bed.state == "paused", f"state {bed.state}: {bed.status_text}")
            sim.faults = SimFaults()
            await _to_the_end(bed, res)

        bed = await run_bed(ctx, res, ctx.spec(), body)
        res.outcome = f"paused while late, then {bed.end_state}"
        res.figure = f"time to safe stop {_s(res.metrics.get('safe_stop_s'))}"
    return fn


# ---- 2. a RoboClaw unplugged -----------------------------------------------------------------


def unplug(side: str, duration_s: float | None) -> ScenarioFn:
    async def fn(ctx: Context, res: Result) -> None:
        async def body(bed: Bed) -> None:
            await bed.wait_row(0, 0.4, 60.0)
            sim = bed.world.front if side == "front" else bed.world.back
            loop = asyncio.get_running_loop()
            t = loop.time()
            task = asyncio.create_task(sim.unplug(duration_s))
            try:
                t_pause = await bed.wait_state("paused", 1.0)
                res.metrics["detect_s"] = round(t_pause - t, 3)
                res.check("reason", f"roboclaw_{side}" in bed.status_text, bed.status_text)
                rest = res.metrics["safe_stop_s"] = await bed.wait_rest(t)
                res.check("safe stop", rest <= SAFE_STOP_S, f"time to rest {rest} s")
                res.check("serial timeout", sim.stats.serial_timeouts >= 1,
                          "the unplugged controller did not stop by its serial timeout")
                if duration_s is None:
                    await asyncio.sleep(10.0)
                    res.check("held", bed.state == "paused" and bed.at_rest(),
                              f"state {bed.state}, at rest {bed.at_rest()}")
                else:
                    await task
                    await _to_the_end(bed, res)
            finally:
                if not task.done():
                    task.cancel()
                    await asyncio.gather(task, return_exceptions=True)

        bed = await run_bed(ctx, res, ctx.spec(), body)
        if duration_s is None:
            res.outcome = f"{bed.end_state} (held: {bed.end_status.split(': ', 1)[-1][:40]})"
        else:
            res.outcome = f"paused, reconnected, {bed.end_state}"
        res.figure = (f"safe stop {_s(res.metrics.get('safe_stop_s'))}, detected "
                      f"{_s(res.metrics.get('detect_s'))}")
    return fn


# ---- 3. the Marvelmind beacon ----------------------------------------------------------------


def beacon_outage(duration_s: float, silent: bool) -> ScenarioFn:
    async def fn(ctx: Context, res: Result) -> None:
        async def body(bed: Bed) -> None:
            await bed.wait_row(0, 0.4, 60.0)
            loop = asyncio.get_running_loop()
            hh = bed.world.hedgehog
            t = loop.time()
            hh.dropout = (Outage(t - bed.t0, duration_s, silent=silent),)
            t_pause = await bed.wait_state("paused", 5.0)
            res.metrics["detect_s"] = round(t_pause - t, 2)
            res.check("reason", "beacon" in bed.status_text or "estimator" in bed.status_text,
                      bed.status_text)
            res.metrics["stop_after_pause_s"] = await bed.wait_rest(t_pause)
            t_resume = await bed.wait(lambda: bed.state != "paused", duration_s + 10.0,
                                      "resume")
            res.metrics["held_s"] = round(t_resume - t_pause, 1)
            await _to_the_end(bed, res)

        bed = await run_bed(ctx, res, ctx.spec(), body, pose_bound_m=0.15)
        m = res.metrics
        res.outcome = f"paused {_s(m.get('held_s'))}, resumed, {bed.end_state}"
        res.figure = (f"pose max {m.get('pose_max_m', float('nan')):.3f} m, paused after "
                      f"{_s(m.get('detect_s'))}")
    return fn


def beacon_stream(what: str, hedgehog: HedgehogConfig, pose_bound_m: float = 0.10) -> ScenarioFn:
    async def fn(ctx: Context, res: Result) -> None:
        async def body(bed: Bed) -> None:
            await bed.wait_state(("aligning", "row"), 30.0)
            await _to_the_end(bed, res)
            c = bed.world.hedgehog.counters
            res.metrics.update(outliers=c["outliers"], garbage_bytes=c["garbage_bytes"],
                               positions=c["positions_sent"])

        bed = await run_bed(ctx, res, ctx.spec(world_changes={"hedgehog": hedgehog}), body,
                            pose_bound_m=pose_bound_m)
        m = res.metrics
        res.outcome = bed.end_state
        extra = {"outliers": f"{m.get('outliers')} outliers", "garbage":
                 f"{m.get('garbage_bytes')} garbage bytes"}.get(what, "")
        res.figure = f"pose max {m.get('pose_max_m', float('nan')):.3f} m" + (
            f", {extra}" if extra else "")
    return fn


# ---- 4. the runtime killed and restarted ------------------------------------------------------


async def kill_restart(ctx: Context, res: Result) -> None:
    async def body(bed: Bed) -> None:
        await bed.wait_row(1, 0.3, 90.0)
        loop = asyncio.get_running_loop()
        t = loop.time()
        await bed.kill_runtime()
        res.check("killed", bed.runtime.code == -signal.SIGKILL, f"code {bed.runtime.code}")
        rest = res.metrics["safe_stop_s"] = await bed.wait_rest(t, runtime_alive=False)
        res.check("safe stop", rest <= SAFE_STOP_S, f"time to rest {rest} s")
        timeouts = [bed.world.front.stats.serial_timeouts, bed.world.back.stats.serial_timeouts]
        res.check("serial timeout", all(n >= 1 for n in timeouts),
                  f"serial timeouts front/back {timeouts}")
        first = sorted(bed.capture_dir.glob("*.mcap"))
        try:
            cap = read_capture(first)
            lost = t - cap.end_ns / 1e9
            res.metrics["data_lost_s"] = round(lost, 3)
            res.check("capture after kill", lost <= 1.0, f"{lost:.2f} s lost at the end")
        except CaptureError as exc:
            res.check("capture after kill", False, str(exc))
        await asyncio.sleep(1.0)  # systemd's RestartSec
        n_states = len(bed.states)
        await bed.start_runtime()
        def mission_states() -> list[str]:  # not the start-up's "waiting for …" lines
            return [text for _, s, text in bed.states[n_states:]
                    if s != "idle" and not text.startswith("waiting for ")]

        await bed.wait(lambda: bool(mission_states()), 30.0, "the restarted mission")
        resumed = mission_states()[0]
        res.metrics["resume_status"] = resumed
        res.check("resumed", "resuming at motion" in resumed, resumed)
        await _to_the_end(bed, res)

    bed = await run_bed(ctx, res, ctx.spec(), body, allow_capture_problems=True)
    m = res.metrics
    res.outcome = f"resumed from the journal, {bed.end_state}, rows {m.get('rows_completed')}"
    res.figure = f"safe stop {_s(m.get('safe_stop_s'))}, capture lost {_s(m.get('data_lost_s'))}"


# ---- 5. the control loop starved -------------------------------------------------------------


async def cpu_hog(ctx: Context, res: Result) -> None:
    hog_s = 8.0

    async def body(bed: Bed) -> None:
        await bed.wait_row(0, 0.3, 60.0)
        hogs = [await asyncio.create_subprocess_exec(
            sys.executable, "-c", "while True: pass") for _ in range(2)]
        try:
            await asyncio.sleep(hog_s)
        finally:
            for h in hogs:
                h.kill()
                await h.wait()
        state = await _ends(bed)
        res.metrics["final_state"] = state
        if state == "fault":
            res.check("fault reason", "schedule" in bed.status_text, bed.status_text)
        else:
            res.check("mission", state == "done", f"{state}: {bed.status_text}")

    spec = ctx.spec(runtime_changes={"limits": {"max_overrun_s": 0.2}})
    bed = await run_bed(ctx, res, spec, body)
    m = res.metrics
    res.outcome = bed.end_state + (f" ({bed.end_status.split(': ', 1)[-1][:40]})"
                               if bed.end_state == "fault" else "")
    res.figure = f"{m.get('overruns')} overruns in {m.get('ticks')} ticks"


async def _ends(bed: Bed) -> str:
    await bed.wait_state(("done", "fault", "estop"), MISSION_S)
    return bed.state


# ---- 7. low battery --------------------------------------------------------------------------


async def low_battery(ctx: Context, res: Result) -> None:
    """A nearly flat pack that runs down during the mission (sag under load included)."""
    battery = BatteryConfig(capacity_mah=40.0, initial_soc=0.16)

    async def body(bed: Bed) -> None:
        loop = asyncio.get_running_loop()
        plant = bed.world.plant
        await bed.wait_state(("aligning", "row"), 30.0)
        await bed.wait(lambda: plant.battery_v < 10.5, MISSION_S, "battery below 10.5 V")
        t_low = loop.time()
        res.metrics["battery_v_at_low"] = round(plant.battery_v, 2)
        await bed.wait_state("fault", 10.0)
        res.metrics["fault_after_s"] = round(loop.time() - t_low, 2)
        res.check("reason", "cut-off" in bed.status_text, bed.status_text)
        res.metrics["safe_stop_s"] = await bed.wait_rest(t_low)

    bed = await run_bed(ctx, res, ctx.spec(world_changes={"battery": battery}), body)
    m = res.metrics
    res.outcome = f"{bed.end_state}: {bed.end_status.split(': ', 1)[-1][:48]}"
    res.figure = (f"fault {_s(m.get('fault_after_s'))} after < 10.5 V (delay 2 s), at rest "
                  f"{_s(m.get('safe_stop_s'))}")


def _s(v: Any) -> str:
    return "n/a" if v is None else f"{v:.2f} s"


SCENARIOS: list[Scenario] = [
    Scenario("serial-corrupt-front-0.1", "1 serial", "front RoboClaw: 0.1 % of reply bytes "
             "flipped", serial("front", SimFaults(corrupt_rate=0.001)), short=False),
    Scenario("serial-corrupt-front-1", "1 serial", "front RoboClaw: 1 % of reply bytes flipped",
             serial("front", SimFaults(corrupt_rate=0.01))),
    Scenario("serial-corrupt-back-0.1", "1 serial", "back RoboClaw: 0.1 % of reply bytes "
             "flipped", serial("back", SimFaults(corrupt_rate=0.001))),
    Scenario("serial-corrupt-back-1", "1 serial", "back RoboClaw: 1 % of reply bytes flipped",
             serial("back", SimFaults(corrupt_rate=0.01)), short=False),
    Scenario("serial-drop", "1 serial", "front RoboClaw: 2 % of replies dropped",
             serial("front", SimFaults(drop_rate=0.02))),
    Scenario("serial-delay", "1 serial", "back RoboClaw: 5 % of replies 30 ms late",
             serial("back", SimFaults(delay_s=0.03, delay_rate=0.05))),
    Scenario("serial-delay-all", "1 serial", "front RoboClaw: every reply 30 ms late for 3 s",
             serial_all_late("front"), short=False),
    Scenario("unplug-2s", "2 unplug", "front RoboClaw unplugged for 2 s mid-row",
             unplug("front", 2.0)),
    Scenario("unplug-forever", "2 unplug", "back RoboClaw unplugged mid-row, never back",
             unplug("back", None)),
    Scenario("beacon-outage-5s", "3 beacon", "no beacon fix for 5 s mid-row (flagged "
             "'unavailable')", beacon_outage(5.0, silent=False)),
    Scenario("beacon-outage-30s", "3 beacon", "beacon silent for 30 s mid-row",
             beacon_outage(30.0, silent=True), short=False),
    Scenario("beacon-outliers", "3 beacon", "5 % of fixes are multipath outliers (0.5–2 m)",
             beacon_stream("outliers", HedgehogConfig(outlier_rate=0.05))),
    Scenario("beacon-garbage", "3 beacon", "garbage bursts (8–64 bytes, 2/s) between frames",
             beacon_stream("garbage", HedgehogConfig(garbage_rate_hz=2.0))),
    Scenario("beacon-0x0081", "3 beacon", "firmware streaming 0x0081 (real-time) instead of "
             "0x0011", beacon_stream("code", HedgehogConfig(position_code=0x0081))),
    Scenario("kill-9", "4 process", "raptor run killed (kill -9) mid-row, restarted",
             kill_restart),
    Scenario("cpu-hog", "5 load", "two CPU hogs (both cores) for 8 s mid-row", cpu_hog),
    Scenario("low-battery", "7 battery", "pack runs down below the 10.5 V cut-off mid-mission",
             low_battery),
]

