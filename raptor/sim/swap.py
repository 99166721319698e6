"""A battery swap on the simulated robot, in lockstep: stop for a swap, power down, swap,
restart ``raptor run``, resume from the journal.

Why lockstep (:mod:`raptor.sim.lockstep`): a swap scenario on a real ceiling runs for minutes
(B3: ~940 s of mission); on a scaled clock a loaded host starves the control loop long before
that. Here loop time stands still while anything computes, so the run is as slow as the host
makes it but never faulty because of it.

What :func:`run_swap` does, on one world (one plant, one pack history, one truth log):

1. a :class:`~raptor.runtime.app.Runtime` (what ``raptor run --start`` builds) drives ``plan``
   until the mission leaves the moving states — for a swap, ``paused`` by the battery policy
   (reason ``battery: … for a swap``); it waits there ``swap_wait_s`` (loop) and is shut down
   as systemd stops it (``request_shutdown``, as on SIGTERM: motors stopped, cursor journaled);
2. the world's pack is replaced (:meth:`~raptor.sim.world.SimWorld.swap_battery`, full) while
   nothing runs for ``swap_wait_s``;
3. a fresh ``Runtime`` on the same config, state folder and plan starts, resumes from the
   journal by itself (``resume_after_restart``), and runs until the mission ends.

Each runtime records its own capture in the setup's capture folder. ``on_state`` sees every
published state change, ``(phase, state, loop_t)``. Samples of the controllers' wheel speeds
against the mission state (every 20 ms loop) come back for the campaign's motors check.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import Callable
from contextlib import aclosing
from dataclasses import dataclass, field
from typing import Any

from raptor.clock import Pace, PacedEventLoop
from raptor.plan import Plan
from raptor.sim.lockstep import (
    FINAL_STATES,
    FollowingLink,
    LockstepSetup,
    build_world,
    write_runtime_config,
)
from raptor.sim.plant import BatteryConfig

SAMPLE_S = 0.02


@dataclass
class Phase:
    """One runtime's run: its exit, the states it published ``(loop_t, state, reason)``."""

    exit_code: int = 0
    exit_reason: str = ""
    states: list[tuple[float, str, str]] = field(default_factory=list)
    started_s: float = 0.0
    ended_s: float = 0.0
    last_state: dict[str, Any] = field(default_factory=dict)


@dataclass
class SwapResult:
    first: Phase
    second: Phase | None
    swap_t_s: float | None            # loop time of the swap (None: no swap, see ``first``)
    stop: dict[str, Any]              # the world at the stop: pose, soc, voltage, energy
    samples: list[tuple[float, str, float, float, bool]]   # t, state, wheel max, v, set-0
    sim_s: float
    wall_s: float
    pace: Pace
    collisions: int
    fall: dict[str, object] | None

    @property
    def achieved_speed(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("nan")


def run_swap(setup: LockstepSetup, plan: Plan, speed: float, *, swap_wait_s: float = 3.0,
             swap_to: BatteryConfig | None = None,
             config_changes: dict[str, dict[str, Any]] | None = None,
             resume_for_s: float | None = None,
             on_state: Callable[[int, dict[str, Any], float], None] | None = None
             ) -> SwapResult:
    """See the module docstring. ``swap_to``: the new pack (default: the same make, full);
    ``config_changes``: ``{table: {key: value}}`` over the generated runtime config;
    ``resume_for_s``: end the second run after this much loop time (a partial measurement)
    instead of at the mission's end."""
    import tomllib

    from raptor.config import load_config
    from raptor.runtime.app import Runtime
    from raptor.sim.config import dumps_toml

    config_path = write_runtime_config(setup)
    if config_changes:
        doc = tomllib.loads(config_path.read_text())
        for table, values in config_changes.items():
            doc.setdefault(table, {}).update(values)
        config_path.write_text(dumps_toml(doc))
    world, modems = build_world(setup)
    samples: list[tuple[float, str, float, float, bool]] = []
    phases: list[Phase] = []
    stop: dict[str, Any] = {}
    swap_t: list[float] = []
    wall_limit = [0.0]

    def state_now() -> str:
        return phases[-1].states[-1][1] if phases and phases[-1].states else ""

    async def sampler() -> None:
        loop = asyncio.get_running_loop()
        while True:
            speeds = world.wheel_speeds_m_s()
            zero = all(m.commanded_qpps == 0 for s in (world.front, world.back)
                       for m in s.motors)
            samples.append((loop.time(), state_now(), max(abs(v) for v in speeds),
                            world.plant.v_m_s, zero))
            await asyncio.sleep(SAMPLE_S)

    async def one_runtime(index: int, stop_states: tuple[str, ...], linger_s: float,
                          limit_s: float | None = None) -> Phase:
        loop = asyncio.get_running_loop()
        cfg = load_config(config_path, check_devices=False)
        recorder = None
        if cfg.capture.enabled:
            from raptor.capture.recorder import open_recorder
            recorder = open_recorder(cfg)
        follower = FollowingLink(None)
        runtime = Runtime(cfg, plan=plan, start=True, recorder=recorder, link=follower,
                          journal_fsync=False,
                          transport_factory=lambda port, path, baudrate: modems[port].host)
        phase = Phase(started_s=loop.time())
        phases.append(phase)

        def key(s: dict[str, Any]) -> tuple[Any, ...]:
            return (s.get("state"), s.get("reason"), s.get("motion_index"))

        async def watch() -> None:
            async with aclosing(follower.changes(key)) as changes:
                async for s, changed in changes:
                    if changed:
                        phase.states.append((loop.time(), str(s.get("state")),
                                             str(s.get("reason", ""))))
                        if on_state is not None:
                            on_state(index, s, loop.time())
                    if s.get("state") in stop_states:
                        await asyncio.sleep(linger_s)
                        runtime.request_shutdown(f"swap: mission {s['state']}")
                        return
                    if time.monotonic() > wall_limit[0]:
                        runtime.request_shutdown("swap: wall-time limit")
                        return
                    if limit_s is not None and loop.time() - phase.started_s > limit_s:
                        runtime.request_shutdown("swap: loop-time limit of the run")
                        return

        try:
            async with asyncio.TaskGroup() as tg:
                watcher = tg.create_task(watch())
                phase.exit_code = await runtime.run()
                watcher.cancel()
        finally:
            if recorder is not None:
                recorder.close()
        phase.exit_reason = runtime.exit_reason
        phase.ended_s = loop.time()
        phase.last_state = dict(follower.state)
        return phase

    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        await world.open()
        wall0, t0 = time.monotonic(), loop.time()
        wall_limit[0] = wall0 + setup.wall_timeout_s
        async with asyncio.TaskGroup() as tg:
            world_task = tg.create_task(world.run(), name="world")
            sampling = tg.create_task(sampler(), name="sampler")
            first = await one_runtime(0, ("paused", *FINAL_STATES), swap_wait_s)
            p = world.plant
            stop.update(t_s=loop.time(), x_m=p.x_m, y_m=p.y_m, yaw_rad=p.yaw_rad,
                        soc=p.soc, battery_v=p.battery_v, energy_j=p.pack.energy_j,
                        state=first.last_state.get("state"),
                        reason=first.last_state.get("reason"),
                        battery_stop=first.last_state.get("battery_stop"))
            if first.last_state.get("state") == "paused" and \
                    "battery" in str(first.last_state.get("reason", "")) and \
                    not world.fallen and first.exit_reason not in ("SIGINT", "SIGTERM"):
                world.swap_battery(swap_to)
                swap_t.append(loop.time())
                await asyncio.sleep(swap_wait_s)
                await one_runtime(1, (*FINAL_STATES, "paused"), 0.5, resume_for_s)
            sim_s, wall_s = loop.time() - t0, time.monotonic() - wall0
            world_task.cancel()
            sampling.cancel()
        return sim_s, wall_s

    loop = PacedEventLoop(speed)
    with asyncio.Runner(loop_factory=lambda: loop) as runner:
        sim_s, wall_s = runner.run(main())
    return SwapResult(phases[0], phases[1] if len(phases) > 1 else None,
                      swap_t[0] if swap_t else None, stop, samples, sim_s, wall_s,
                      dataclasses.replace(loop.pace), world.plant.collisions, world.fall_event)
