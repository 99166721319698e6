"""The simulated world and the real runtime in lockstep, on one paced virtual loop.

Run as separate processes on a scaled clock (``raptor sim`` + ``raptor run --speed K``), a
simulated mission is only as good as the host's scheduling: a loaded machine makes the control
loop miss its 20 ms schedule and the overrun fault stops the mission — a fault of the host, not
of the robot. Here the plant, the twins and the :class:`~raptor.runtime.app.Runtime` that ``raptor
run`` uses (built through its public constructor with a ``transport_factory``, as replay builds
it) share one :class:`~raptor.clock.PacedEventLoop`: the devices are joined to the drivers by
:mod:`drivers.nullmodem` lines, loop time stands still while any of them computes, so no tick
can be late, and it is held to at most K × the wall clock, so the console can watch it live.
On a loaded host the run is slower than K ×, and :class:`LockstepResult` says by how much. The
runtime keeps the real robot's timing limits (the generated config is not widened by K: nothing
here is scaled) and its overrun fault is untouched.

The runtime records its capture as ``raptor run`` does (a ``TappedTransport`` around each
null-modem host end: the real bytes, stamped with loop time). Its Zenoh link works
as usual (``raptor ctl``, the console): Zenoh's threads hand over with ``call_soon_threadsafe``,
and what they bring takes effect at the paced time it arrives; the link's timeouts are loop time,
so they last at least T/K wall seconds, as on the scaled clock. :class:`FollowingLink` wraps the
link to keep the latest state, health and telemetry the runtime published, which is how the
demo follows the mission without asking over the network.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time
from collections.abc import AsyncGenerator, Callable
from contextlib import aclosing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.nullmodem import NullModem
from raptor.clock import Pace, PacedEventLoop
from raptor.link.errors import LinkUnreachable
from raptor.plan import Plan
from raptor.runtime.api import CommandHandler, RobotLink
from raptor.runtime.blocked_replan import PlannerClient
from raptor.sim.config import dumps_toml, runtime_config
from raptor.sim.world import SimWorld, WorldConfig

log = logging.getLogger("raptor.sim")

#: runtime port name → the simulated device serving it
PORTS = {"roboclaw_front": "roboclaw-front", "roboclaw_back": "roboclaw-back",
         "hedgehog": "hedgehog"}
FINAL_STATES = ("done", "fault", "estop")
#: each transfer's latency on the null modems: a USB full-speed frame
LINE_LATENCY_S = 0.001


class FollowingLink:
    """A telemetry sink that keeps what the runtime published last and passes everything on to
    ``inner`` (the Zenoh link), when there is one."""

    def __init__(self, inner: RobotLink | None = None) -> None:
        self.inner = inner
        self.state: dict[str, Any] = {}
        self.health: dict[str, Any] = {}
        self.telemetry: dict[str, Any] = {}
        self.obstacles: list[dict[str, Any]] = []
        self.changed = asyncio.Event()
        self.telemetry_count = 0
        self._telemetry_published = asyncio.Event()

    def publish_pose(self, pose: dict[str, Any]) -> None:
        if self.inner is not None:
            self.inner.publish_pose(pose)

    def publish_state(self, state: dict[str, Any]) -> None:
        self.state = state
        self.changed.set()
        if self.inner is not None:
            self.inner.publish_state(state)

    async def changes(self, key: Callable[[dict[str, Any]], tuple[Any, ...]],
                      poll_s: float = 0.5) -> AsyncGenerator[tuple[dict[str, Any], bool]]:
        """The state published last, each time one is published and at least every ``poll_s``
        (so that a watcher checks its own limits), with whether its ``key`` changed since the
        one yielded before (an empty state, none published yet, never has)."""
        last: tuple[Any, ...] = ()
        while True:
            try:
                async with asyncio.timeout(poll_s):
                    await self.changed.wait()
            except TimeoutError:
                pass
            self.changed.clear()
            s, k = self.state, key(self.state)
            yield s, bool(s) and k != last
            last = k

    def publish_health(self, health: dict[str, Any]) -> None:
        self.health = health
        if self.inner is not None:
            self.inner.publish_health(health)

    def publish_telemetry(self, telemetry: dict[str, Any]) -> None:
        self.telemetry = telemetry
        self.telemetry_count += 1
        self._telemetry_published.set()
        if self.inner is not None:
            self.inner.publish_telemetry(telemetry)

    async def telemetry_after(self, count: int, timeout_s: float) -> bool:
        """Wait until a telemetry message beyond the ``count``-th is published (at most
        ``timeout_s``); whether one was. A run stopped at a final state waits for it, so that
        its figures (the mission's energy) are the final ones, not up to a period old."""
        try:
            async with asyncio.timeout(timeout_s):
                while self.telemetry_count <= count:
                    self._telemetry_published.clear()
                    await self._telemetry_published.wait()
        except TimeoutError:
            return False
        return True

    def publish_obstacle(self, obstacle: dict[str, Any]) -> None:
        self.obstacles.append(obstacle)
        if self.inner is not None:
            self.inner.publish_obstacle(obstacle)

    def ask_replan(self, request: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """The planner service's replan through the Zenoh link (a blocked robot's)."""
        if not isinstance(self.inner, PlannerClient):
            raise LinkUnreachable("planner/replan: the runtime has no Zenoh link")
        return self.inner.ask_replan(request, timeout_s)

    async def run(self, handler: CommandHandler) -> None:
        if self.inner is not None:
            await self.inner.run(handler)
        else:
            await asyncio.get_running_loop().create_future()


@dataclass(frozen=True)
class LockstepResult:
    """How a lockstep run ended. ``stop_reason``: why it was stopped (the mission reached a
    final state, the wall-time limit, a signal); ``sim_s`` / ``wall_s``: loop and wall time
    from the start of the runtime to its exit; ``pace``: how the paced clock kept up."""

    exit_code: int
    exit_reason: str
    stop_reason: str
    state: dict[str, Any]
    health: dict[str, Any]
    telemetry: dict[str, Any]
    sim_s: float
    wall_s: float
    speed: float
    pace: Pace

    @property
    def interrupted(self) -> bool:
        return self.exit_reason in ("SIGINT", "SIGTERM")

    @property
    def achieved_speed(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("nan")


@dataclass(frozen=True)
class LockstepSetup:
    """Everything a lockstep run needs: the world, where its files go, the runtime's link."""

    world: WorldConfig
    out: Path
    robot_name: str = "raptor-sim"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    link_enabled: bool = True
    capture: bool = True
    wall_timeout_s: float = 600.0
    #: mission states that end the run (the demo adds ``paused``: unattended, nobody resumes)
    stop_states: tuple[str, ...] = FINAL_STATES
    #: the runtime's ``[blocked] replan`` (None: its default)
    replan: str | None = None


def write_runtime_config(setup: LockstepSetup) -> Path:
    """The runtime config for the lockstep robot (devices named ``nullmodem:<device>``: they
    are in-process lines, not files), at real-robot tolerances (``speed`` 1)."""
    out = setup.out.resolve()
    doc = runtime_config(setup.world, {d: f"nullmodem:{d}" for d in PORTS.values()},
                         out / "state", robot_name=setup.robot_name, listen=setup.listen,
                         connect=setup.connect, link_enabled=setup.link_enabled,
                         capture_dir=out / "captures" if setup.capture else None, speed=1.0,
                         replan=setup.replan)
    path = out / "raptor.toml"
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps_toml(doc))
    return path


def build_world(setup: LockstepSetup) -> tuple[SimWorld, dict[str, NullModem]]:
    """The simulated world with its three devices on null modems instead of ptys."""
    out = setup.out.resolve()
    world = SimWorld(setup.world, out / "dev", out / "truth.jsonl")
    modems = {port: NullModem(port, latency_s=LINE_LATENCY_S) for port in PORTS}
    world.front.device = modems["roboclaw_front"].device
    world.back.device = modems["roboclaw_back"].device
    world.hedgehog.device = modems["hedgehog"].device
    return world, modems


def run_lockstep(setup: LockstepSetup, plan: Plan, speed: float, *,
                 on_state: Callable[[dict[str, Any], float], None] | None = None) -> LockstepResult:
    """Run ``plan`` (started as soon as the first pose exists) on the simulated
    robot until the mission reaches a final state, ``wall_timeout_s`` passes or a signal
    arrives. ``on_state(state, loop_t)`` sees every published state change."""
    from raptor.config import load_config
    from raptor.runtime.app import Runtime

    config_path = write_runtime_config(setup)
    cfg = load_config(config_path, check_devices=False)
    recorder = None
    if cfg.capture.enabled:
        from raptor.capture.recorder import open_recorder

        recorder = open_recorder(cfg)
    inner = None
    if cfg.link.enabled:
        from raptor.link.robot import make_robot_link

        inner = make_robot_link(cfg.link)
    follower = FollowingLink(inner)
    world, modems = build_world(setup)
    runtime = Runtime(cfg, plan=plan, start=True, recorder=recorder, link=follower,
                      journal_fsync=False,
                      transport_factory=lambda port, path, baudrate: modems[port].host)
    stop_reason = ""

    def key(s: dict[str, Any]) -> tuple[Any, ...]:
        return (s.get("state"), s.get("row"), len(s.get("rows_completed") or []),
                s.get("motion_index"))

    async def watch(loop: asyncio.AbstractEventLoop, wall0: float) -> None:
        nonlocal stop_reason
        async with aclosing(follower.changes(key)) as changes:
            async for s, changed in changes:
                if changed and on_state is not None:
                    on_state(s, loop.time())
                if s.get("state") in setup.stop_states and not (
                        s["state"] == "paused" and runtime.replanning):
                    stop_reason = f"mission {s['state']}"
                    await follower.telemetry_after(
                        follower.telemetry_count, 1.5 / cfg.link.telemetry_rate_hz)
                    runtime.request_shutdown(f"lockstep: mission {s['state']}")
                    return
                if time.monotonic() - wall0 > setup.wall_timeout_s:
                    stop_reason = f"not finished after {setup.wall_timeout_s:g} wall seconds"
                    runtime.request_shutdown("lockstep: wall-time limit")
                    return

    async def main() -> tuple[int, float, float]:
        loop = asyncio.get_running_loop()
        await world.open()
        wall0, t0 = time.monotonic(), loop.time()
        async with asyncio.TaskGroup() as tg:
            world_task = tg.create_task(world.run(), name="world")
            watcher = tg.create_task(watch(loop, wall0), name="watch")
            code = await runtime.run()
            sim_s, wall_s = loop.time() - t0, time.monotonic() - wall0
            world_task.cancel()
            watcher.cancel()
        return code, sim_s, wall_s

    loop = PacedEventLoop(speed)
    try:
        with asyncio.Runner(loop_factory=lambda: loop) as runner:
            code, sim_s, wall_s = runner.run(main())
    finally:
        if recorder is not None:
            recorder.close()
    if runtime.exit_reason in ("SIGINT", "SIGTERM"):
        stop_reason = f"interrupted ({runtime.exit_reason})"
    return LockstepResult(code, runtime.exit_reason, stop_reason, follower.state,
                          follower.health, follower.telemetry, sim_s, wall_s, speed,
                          dataclasses.replace(loop.pace))
