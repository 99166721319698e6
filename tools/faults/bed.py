"""One mission on the test bed: the simulated world in-process, the real runtime as a process.

Why this split: the campaign has to *inject* faults into the simulated devices (flip reply
bytes, unplug a controller, stop the beacon, drain the battery) and *read* what the motors do
(the simulated controllers' actual wheel speeds, the plant's ground truth) at any instant. The
cleanest way to do both is to own the :class:`~raptor.sim.world.SimWorld` in the campaign's own
event loop (a scaled clock, speed K) and to run ``raptor run --speed K`` as a separate process
against its ptys, exactly as systemd runs it on the robot: the runtime can then be killed with
``kill -9``, starved of CPU or flooded with commands without taking the observer with it, and the
shared scaled clock (``K × time.monotonic()`` in both processes) lines the ground truth up with
the runtime's capture. A fault-control channel in ``raptor sim`` would have added a protocol
to test and a second clock-domain to reconcile for no gain.

The runtime tells the campaign its state the way it tells systemd: ``READY=1`` and ``STATUS=``
datagrams on a ``NOTIFY_SOCKET`` the campaign binds (plus ``WATCHDOG=1`` pings, counted).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import math
import os
import re
import signal
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from raptor.plan import plan_from_json
from raptor.sim.config import dumps_toml, runtime_config
from raptor.sim.world import SimWorld, WorldConfig

ROOT = Path(__file__).resolve().parents[2]
#: a wheel turning slower than this (m/s at the surface) counts as stopped
STOPPED_M_S = 0.003
SAMPLE_S = 0.02
AT_REST_STATES = frozenset({"idle", "paused", "done", "fault", "estop"})


def zigzag_plan(length_m: float, width_m: float, n_rows: int,
                margin_m: float = 0.3) -> dict[str, Any]:
    """A boustrophedon plan (schema ``raptor.plan/1``): ``n_rows`` rows along X, in-place
    turns and a transition between rows — the motion primitives the planner emits."""
    x0, x1 = margin_m, length_m - margin_m
    y0, y1 = margin_m, width_m - margin_m
    ys = [y0 + (y1 - y0) * i / max(1, n_rows - 1) for i in range(n_rows)]
    motions: list[dict[str, Any]] = []
    for i, y in enumerate(ys):
        a, b = (x0, x1) if i % 2 == 0 else (x1, x0)
        motions.append({"kind": "straight", "from_m": [a, y], "to_m": [b, y], "row": i})
        if i + 1 < n_rows:
            motions.append({"kind": "rotate", "at_m": [b, y], "heading_rad": math.pi / 2})
            motions.append({"kind": "straight", "from_m": [b, y], "to_m": [b, ys[i + 1]],
                            "row": None})
            motions.append({"kind": "rotate", "at_m": [b, ys[i + 1]],
                            "heading_rad": math.pi if i % 2 == 0 else 0.0})
    rows_m = n_rows * (x1 - x0)
    return {"schema": "raptor.plan/1", "bed": {"length_m": length_m, "width_m": width_m},
            "start": {"x_m": x0, "y_m": y0, "yaw_rad": 0.0}, "motions": motions,
            "model": "campaign zig-zag",
            "zigzag": {"n_rows": n_rows, "row_length_m": x1 - x0,
                       "transition_length_m": (y1 - y0) / max(1, n_rows - 1)},
            "objectives": {"path_length_m": rows_m + (y1 - y0), "area_missed_m2": 0.0}}


@dataclass
class Sample:
    t_s: float
    state: str
    wheel_max_m_s: float
    v_m_s: float
    commanded_zero: bool


@dataclass
class RuntimeProc:
    proc: asyncio.subprocess.Process
    log_path: Path
    started_s: float
    code: int | None = None

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""


@dataclass
class BedSpec:
    """What to run: the bed, the plan, the world's faults and the runtime's config changes."""

    length_m: float = 2.0
    width_m: float = 1.0
    n_rows: int = 2
    speed: float = 5.0
    world_changes: dict[str, Any] = field(default_factory=dict)
    runtime_changes: dict[str, dict[str, Any]] = field(default_factory=dict)
    link: dict[str, Any] | None = None  # the runtime's [link] table (None: no link)
    seed: int = 0
    #: run the runtime as its systemd unit does, at the unit's ``Nice=`` (see
    #: :func:`as_the_unit_runs_it`): for a scenario that measures a cost of the runtime's own,
    #: which the host's other load must not drown (the load scenarios keep it off)
    unit_priority: bool = False


#: the robot's unit, whose ``Nice=`` the runtime gets with ``BedSpec.unit_priority``
UNIT = ROOT / "systemd" / "raptor.service"


def unit_nice(unit: Path = UNIT) -> int:
    """The unit's ``Nice=`` (0 when it sets none)."""
    m = re.search(r"^Nice=(-?\d+)\s*$", unit.read_text(), re.MULTILINE)
    return int(m.group(1)) if m else 0


def as_the_unit_runs_it(pid: int, nice: int) -> str:
    """Give a runtime started in a session of its own the unit's priority over the rest of
    the host. On the robot the service's ``Nice=`` ranks it against every other process; on a
    Linux host that groups CPU time by session (autogroup) a process's nice ranks it only within
    its session, so the session's group gets the same value. Returns what was granted, for the
    report; lowering a nice value below 0 needs root (else the runtime runs as started)."""
    granted = []
    try:
        os.setpriority(os.PRIO_PROCESS, pid, nice)
        granted.append(f"nice {nice}")
    except OSError as exc:
        granted.append(f"nice not set ({exc.strerror})")
    autogroup = Path(f"/proc/{pid}/autogroup")
    if autogroup.exists():
        try:
            autogroup.write_text(str(nice))
            granted.append(f"autogroup nice {nice}")
        except OSError as exc:
            granted.append(f"autogroup nice not set ({exc.strerror})")
    return ", ".join(granted)


class Bed:
    """``async with Bed(spec, out_dir) as bed:`` — world served, runtime started with the plan
    and ``--start``; on exit the runtime gets SIGTERM and everything is stopped."""

    def __init__(self, spec: BedSpec, out_dir: Path) -> None:
        self.spec = spec
        self.out = out_dir
        self.out.mkdir(parents=True, exist_ok=True)
        self.plan_doc = zigzag_plan(spec.length_m, spec.width_m, spec.n_rows)
        self.plan = plan_from_json(self.plan_doc)
        s = self.plan.start
        # 100 Hz physics (twice the control rate) halves the simulator's CPU next to the
        # default 200 Hz: the campaign shares two cores with the runtime it observes
        wc = WorldConfig(bed_length_m=spec.length_m, bed_width_m=spec.width_m,
                         start=(s.x_m, s.y_m, s.yaw_rad), seed=spec.seed, tick_s=0.01)
        self.world_cfg = dataclasses.replace(wc, **spec.world_changes)
        self.dev_dir = Path(f"/tmp/raptor-faults-{os.getpid()}-{id(self):x}")
        self.world = SimWorld(self.world_cfg, self.dev_dir, self.out / "truth.jsonl")
        self.state_dir = self.out / "state"
        self.capture_dir = self.out / "captures"
        self.config_path = self.out / "raptor.toml"
        self.plan_path = self.out / "plan.json"
        self.notify_path = self.out / "notify.sock"
        self.states: list[tuple[float, str, str]] = []  # (t_s, state, status text)
        self.end_state = self.end_status = ""
        self.watchdog_pings = 0
        self.ready_count = 0
        self.samples: list[Sample] = []
        self.runs: list[RuntimeProc] = []
        self.world_error: BaseException | None = None
        self.priority = ""  # what as_the_unit_runs_it granted ("" : started as is)
        self._tasks: list[asyncio.Task] = []
        self._sock: socket.socket | None = None
        self.wall_t0 = time.monotonic()

    # ---- setup / teardown ------------------------------------------------------------------

    def write_config(self) -> dict[str, Any]:
        link = self.spec.link
        doc = runtime_config(self.world_cfg, self.world.device_paths, self.state_dir,
                             robot_name="raptor-sim", link_enabled=link is not None,
                             capture_dir=self.capture_dir)
        if link is not None:
            doc["link"] = {"enabled": True, **link}
        # On a scaled clock the machine's scheduling delays become K times longer loop stalls;
        # give the runtime the robot's wall-clock tolerance (the load scenario sets it back)
        doc["limits"]["max_overrun_s"] = round(doc["limits"]["max_overrun_s"] * self.spec.speed,
                                               3)
        for section, values in self.spec.runtime_changes.items():
            doc.setdefault(section, {}).update(values)
        self.config_path.write_text(dumps_toml(doc))
        self.plan_path.write_text(json.dumps(self.plan_doc))
        return doc

    async def __aenter__(self) -> Bed:
        loop = asyncio.get_running_loop()
        await self.world.open()
        self.write_config()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        with contextlib.suppress(FileNotFoundError):
            self.notify_path.unlink()
        self._sock.bind(str(self.notify_path))
        self._sock.setblocking(False)
        loop.add_reader(self._sock.fileno(), self._on_notify)
        self.t0 = loop.time()
        self._tasks.append(asyncio.create_task(self._world_task()))
        self._tasks.append(asyncio.create_task(self._sampler()))
        await self.start_runtime()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop_runtime()
        await asyncio.sleep(0.3)
        self.final_sample = self._sample()
        with (self.out / "samples.jsonl").open("w") as f:
            for smp in self.samples:
                f.write(json.dumps(dataclasses.asdict(smp)) + "\n")
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        loop = asyncio.get_running_loop()
        if self._sock is not None:
            loop.remove_reader(self._sock.fileno())
            self._sock.close()
        with contextlib.suppress(OSError):
            for p in self.dev_dir.iterdir():
                p.unlink()
            self.dev_dir.rmdir()

    async def _world_task(self) -> None:
        try:
            await self.world.run()
        except asyncio.CancelledError:
            raise
        except BaseException as exc:  # the campaign reports a crashed simulator, not hides it
            self.world_error = exc
            raise

    # ---- the runtime process ---------------------------------------------------------------

    async def start_runtime(self, *extra: str) -> RuntimeProc:
        env = {**os.environ, "NOTIFY_SOCKET": str(self.notify_path), "WATCHDOG_USEC": "2000000",
               "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
        log_path = self.out / f"runtime-{len(self.runs)}.log"
        log = log_path.open("w")
        args = ["-m", "raptor", "run", "--config", str(self.config_path), "--plan",
                str(self.plan_path), "--start", "--speed", str(self.spec.speed), *extra]
        proc = await asyncio.create_subprocess_exec(
            sys.executable, *args, env=env, cwd=str(ROOT), stdout=log, stderr=log,
            stdin=asyncio.subprocess.DEVNULL, start_new_session=self.spec.unit_priority)
        if self.spec.unit_priority:
            self.priority = as_the_unit_runs_it(proc.pid, unit_nice())
        log.close()
        run = RuntimeProc(proc, log_path, asyncio.get_running_loop().time())
        self.runs.append(run)
        return run

    @property
    def runtime(self) -> RuntimeProc:
        return self.runs[-1]

    async def stop_runtime(self, timeout_s: float = 10.0) -> int | None:
        """SIGTERM (the runtime stops its motors and exits 0), SIGKILL after ``timeout_s``.
        Remembers the mission's state before it (``end_state``, ``end_status``)."""
        run = self.runtime
        if run.proc.returncode is None:
            self.end_state, self.end_status = self.state, self.status_text
            run.proc.send_signal(signal.SIGTERM)
            try:
                await asyncio.wait_for(run.proc.wait(), timeout_s * self.spec.speed)
            except TimeoutError:
                run.proc.kill()
                await run.proc.wait()
        run.code = run.proc.returncode
        return run.code

    async def kill_runtime(self) -> None:
        run = self.runtime
        run.proc.kill()
        await run.proc.wait()
        run.code = run.proc.returncode

    # ---- what the campaign observes --------------------------------------------------------

    def _on_notify(self) -> None:
        assert self._sock is not None
        loop = asyncio.get_running_loop()
        while True:
            try:
                data = self._sock.recv(65536).decode(errors="replace")
            except BlockingIOError:
                return
            for line in data.splitlines():
                key, _, value = line.partition("=")
                if key == "READY":
                    self.ready_count += 1
                elif key == "WATCHDOG":
                    self.watchdog_pings += 1
                elif key == "STATUS":
                    m = re.match(r"[a-z]+", value)
                    if m:
                        self.states.append((loop.time(), m.group(0), value))

    @property
    def state(self) -> str:
        return self.states[-1][1] if self.states else ""

    @property
    def status_text(self) -> str:
        return self.states[-1][2] if self.states else ""

    def wheel_speeds_m_s(self) -> tuple[float, float, float, float]:
        return self.world.wheel_speeds_m_s()

    def commanded_zero(self) -> bool:
        return all(m.commanded_qpps == 0 for s in (self.world.front, self.world.back)
                   for m in s.motors)

    def _sample(self) -> Sample:
        return Sample(asyncio.get_running_loop().time(), self.state,
                      max(abs(v) for v in self.wheel_speeds_m_s()), self.world.plant.v_m_s,
                      self.commanded_zero())

    async def _sampler(self) -> None:
        while True:
            self.samples.append(self._sample())
            await asyncio.sleep(SAMPLE_S)

    def at_rest(self) -> bool:
        return (max(abs(v) for v in self.wheel_speeds_m_s()) < STOPPED_M_S
                and abs(self.world.plant.v_m_s) < STOPPED_M_S)

    async def wait(self, cond: Callable[[], bool], timeout_s: float, what: str, *,
                   runtime_alive: bool = True) -> float:
        """Wait (loop time) until ``cond()``; returns the loop time it became true. Raises
        :class:`Timeout` naming ``what``; :class:`RuntimeDied` when the runtime exits."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not cond():
            if self.world_error is not None:
                raise ScenarioError(f"the simulator crashed: {self.world_error!r}")
            if runtime_alive and self.runtime.proc.returncode is not None:
                raise RuntimeDied(f"the runtime exited with code {self.runtime.proc.returncode}"
                                  f" while waiting for {what}")
            if loop.time() > deadline:
                raise Timeout(f"no {what} within {timeout_s:g} s (state {self.state!r}: "
                              f"{self.status_text})")
            await asyncio.sleep(0.01)
        return loop.time()

    async def wait_state(self, states: str | tuple[str, ...], timeout_s: float) -> float:
        want = (states,) if isinstance(states, str) else states
        return await self.wait(lambda: self.state in want, timeout_s, f"state {'|'.join(want)}")

    async def wait_row(self, row: int, fraction: float = 0.4, timeout_s: float = 60.0) -> float:
        """Until the robot is ``fraction`` of the way along row ``row`` (ground truth)."""
        seg = next(m for m in self.plan.motions if getattr(m, "row", None) == row)
        a, b = seg.from_m, seg.to_m
        x_target = a[0] + fraction * (b[0] - a[0])

        def there() -> bool:
            x = self.world.plant.x_m
            ahead = x >= x_target if b[0] > a[0] else x <= x_target
            return self.state == "row" and abs(self.world.plant.y_m - a[1]) < 0.1 and ahead

        return await self.wait(there, timeout_s, f"{fraction:.0%} of row {row}")

    async def wait_rest(self, since_s: float, timeout_s: float = 3.0, *,
                        runtime_alive: bool = True) -> float:
        """Wait until the robot is at rest; returns the loop seconds from ``since_s`` until
        it first was (from the samples)."""
        await self.wait(self.at_rest, timeout_s, "the robot at rest",
                        runtime_alive=runtime_alive)
        await asyncio.sleep(2 * SAMPLE_S)
        rest = self.time_to_rest(since_s)
        assert rest is not None
        return round(rest, 3)

    def time_to_rest(self, since_s: float) -> float | None:
        """Loop seconds from ``since_s`` until every wheel and the body were at rest (sampled),
        or None if they never were."""
        for s in self.samples:
            if s.t_s >= since_s and s.wheel_max_m_s < STOPPED_M_S and abs(s.v_m_s) < STOPPED_M_S:
                return s.t_s - since_s
        return None

    def moving_while_at_rest_state(self, grace_s: float = 1.0) -> float:
        """The longest time (loop s) the wheels turned while the runtime reported a state that
        must not move (paused, fault, estop, idle, done), beyond ``grace_s`` to brake."""
        worst = 0.0
        since: float | None = None
        entered: float | None = None
        prev_state = ""
        for s in self.samples:
            if s.state != prev_state:
                entered = s.t_s
                prev_state = s.state
            resting = s.state in AT_REST_STATES
            if resting and entered is not None and s.t_s - entered > grace_s and \
                    s.wheel_max_m_s >= STOPPED_M_S:
                since = s.t_s if since is None else since
                worst = max(worst, s.t_s - since)
            else:
                since = None
        return worst


class ScenarioError(Exception):
    """The scenario could not be carried out (not a verdict on the runtime by itself)."""


class Timeout(ScenarioError):
    pass


class RuntimeDied(ScenarioError):
    pass
