"""End-to-end harness: the real runtime against the simulated world over real ptys.

:class:`raptor.sim.world.SimWorld` serves two simulated RoboClaws and a hedgehog on ptys (their
real byte protocols) with a physical plant between them; the runtime opens the ptys by their
stable symlinks exactly as it opens /dev/raptor/* on the robot. Both run in one event loop on a
scaled clock (``SPEED`` times real time), so a 25 s mission takes a few seconds.

``Scenario(..., line="nullmodem")`` joins them by in-memory null modems instead
(:mod:`drivers.nullmodem`, the runtime's ``transport_factory``) and is run on the virtual loop
(:data:`VIRTUAL`): deterministic, as fast as the CPU allows, immune to a loaded machine — and so
with the real robot's timing limits, not the widened ones the scaled clock needs.
"""

from __future__ import annotations

import asyncio
import copy
import tomllib
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from drivers.nullmodem import NullModem
from drivers.transport import Transport
from raptor.capture.recorder import open_recorder
from raptor.clock import ClockKind, ClockSpec
from raptor.config import Config, parse_config
from raptor.plan import Plan
from raptor.runtime.api import RobotLink
from raptor.runtime.app import Runtime
from raptor.runtime.notify import Notifier
from raptor.sim.world import SimWorld, WorldConfig

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "systemd" / "raptor.toml"
SPEED = 3.0
BED = (2.0, 1.0)
START = (0.3, 0.3, 0.0)
VIRTUAL = ClockSpec(ClockKind.VIRTUAL)


def config_doc(tmp_path: Path, device_dir: Path, *, widen: bool = True) -> dict[str, Any]:
    """The example config pointed at the simulated devices and a temporary state dir."""
    doc = tomllib.loads(EXAMPLE.read_text())
    dev = doc["devices"]
    dev["roboclaw_front"]["path"] = str(device_dir / "roboclaw-front")
    dev["roboclaw_back"]["path"] = str(device_dir / "roboclaw-back")
    dev["hedgehog"]["path"] = str(device_dir / "hedgehog")
    doc["geometry"]["track_m"] = 0.30
    doc["estimator"]["track_slip_factor"] = 1.25  # the plant's skid-steer turn slip
    doc["mission"].update(bed_length_m=BED[0], bed_width_m=BED[1],
                          state_dir=str(tmp_path / "state"), initial_yaw_rad=START[2])
    doc["link"]["enabled"] = False
    doc["capture"]["enabled"] = False
    if not widen:
        return doc
    # the scaled clock shrinks every wall-time margin by SPEED, on a machine shared by many
    # test runs: widen the ones a scheduling hiccup would trip (the tests that exercise them
    # set their own)
    doc["limits"].update(max_overrun_s=1.0, device_timeout_s=0.5)
    for name in ("roboclaw_front", "roboclaw_back"):
        dev[name]["reply_margin_s"] = 0.03
    return doc


def make_config(tmp_path: Path, device_dir: Path,
                overrides: dict[str, dict[str, Any]] | None = None, *,
                widen: bool = True) -> Config:
    doc = config_doc(tmp_path, device_dir, widen=widen)
    for section, values in (overrides or {}).items():
        target = doc
        for part in section.split("."):
            target = target.setdefault(part, {})
        target.update(copy.deepcopy(values))
    return parse_config(doc, "e2e.toml")


def toml_text(doc: dict[str, Any]) -> str:
    """Enough of a TOML writer for a config document (tables, inline tables for m1/m2)."""
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines: list[str] = []

    def table(prefix: str, t: dict[str, Any]) -> None:
        lines.append(f"[{prefix}]")
        subtables = {}
        for k, v in t.items():
            if isinstance(v, dict) and k not in ("m1", "m2"):
                subtables[k] = v
            else:
                lines.append(f"{k} = {value(v)}")
        for k, v in subtables.items():
            table(f"{prefix}.{k}", v)

    for name, t in doc.items():
        table(name, t)
    return "\n".join(lines) + "\n"


def world_config(**kw: Any) -> WorldConfig:
    return WorldConfig(bed_length_m=BED[0], bed_width_m=BED[1], start=START, **kw)


def _bounded_accel(source: Callable[[float], Any]) -> Callable[[float], Any]:
    """Work around the world's acceleration estimate, which divides by the physics loop's
    remainder step (can be ~1 µs) and then overflows the fused-IMU frame's int16 mm/s²."""
    import dataclasses

    def bounded(t_s: float) -> Any:
        p = source(t_s)
        return dataclasses.replace(p, ax_m_s2=max(-20.0, min(20.0, p.ax_m_s2)),
                                   ay_m_s2=max(-20.0, min(20.0, p.ay_m_s2)))

    return bounded


async def wait_until(cond: Callable[[], bool], timeout_s: float,
                     what: str | Callable[[], str] = "") -> None:
    """Poll ``cond`` on loop time (scaled) until true; AssertionError after ``timeout_s``
    (``what`` may be a callable, evaluated then, to show the state at the timeout)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not cond():
        if loop.time() > deadline:
            text = what() if callable(what) else what
            raise AssertionError(f"timed out after {timeout_s} s (loop time) waiting for {text}")
        await asyncio.sleep(0.02)


class Scenario:
    """A world and a runtime; ``await run(script)`` serves both while ``script`` runs, then
    shuts the runtime down (SIGTERM's path) and returns (exit code, script result)."""

    def __init__(self, tmp_path: Path, *, plan: Plan | None = None, start: bool = False,
                 overrides: dict[str, dict[str, Any]] | None = None,
                 world: WorldConfig | None = None, notifier: Notifier | None = None,
                 line: str = "pty", link: RobotLink | None = None,
                 capture: bool = False) -> None:
        self.device_dir = tmp_path / "dev"
        self.cfg = make_config(tmp_path, self.device_dir, overrides, widen=line == "pty")
        self.world = SimWorld(world or world_config(), self.device_dir)
        self.world.hedgehog.pose_source = _bounded_accel(self.world.beacon_truth)
        factory = None
        if line == "nullmodem":
            self.modems = {port: NullModem(port, latency_s=0.001)
                           for port in ("roboclaw_front", "roboclaw_back", "hedgehog")}
            self.world.front.device = self.modems["roboclaw_front"].device
            self.world.back.device = self.modems["roboclaw_back"].device
            self.world.hedgehog.device = self.modems["hedgehog"].device
            factory = self.host_end
        #: ``capture``: record as ``raptor run`` does (``[capture]`` of the overrides)
        self.recorder = open_recorder(self.cfg) if capture else None
        self.runtime = Runtime(self.cfg, plan=plan, start=start, notifier=notifier or
                               Notifier({}), journal_fsync=False, transport_factory=factory,
                               link=link, recorder=self.recorder)
        self.code: int | None = None

    async def run(self, script: Callable[[Scenario], Awaitable[Any]]) -> tuple[int, Any]:
        await self.world.open()
        async with asyncio.TaskGroup() as tg:
            world_task = tg.create_task(self.world.run())
            self.runtime_task = tg.create_task(self.runtime.run())
            try:
                result = await script(self)
            finally:
                self.runtime.request_shutdown("end of test")
                self.code = await self.runtime_task
                await asyncio.sleep(0.3)  # the simulated motors' lag after the stop
                self.world_motor_speeds = self.motor_speeds()
                world_task.cancel()
                if self.recorder is not None:
                    self.recorder.close()
        return self.code, result

    def host_end(self, port: str, path: str, baudrate: int) -> Transport:
        """The runtime's ``transport_factory`` on the null-modem line (a restarted runtime in a
        test takes it too)."""
        return self.modems[port].host

    async def ready(self, timeout_s: float = 10.0) -> None:
        await wait_until(lambda: self.runtime.ready_sent, timeout_s, "READY (first pose)")

    def motor_speeds(self) -> list[float]:
        return [m.speed_qpps for sim in (self.world.front, self.world.back) for m in sim.motors]

    def commanded(self) -> list[int]:
        return [m.commanded_qpps for sim in (self.world.front, self.world.back)
                for m in sim.motors]

    @property
    def state(self) -> str:
        return self.runtime.mission.state.value

    async def command(self, verb: str, args: dict[str, Any] | None = None) -> dict[str, Any]:
        return await self.runtime.handle_command(verb, args or {})
