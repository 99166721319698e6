"""`raptor sim`: serve the simulated robot's devices on ptys until stopped.

It prints one line per device (``<name> <path>``), ``robot <name>`` (what ``raptor ctl --robot``
needs) and then ``config <path>`` — the ``raptor run`` configuration written for this simulated
robot — and ``ready``, flushing each line, so a supervising process (``raptor demo``, the fault
campaign, a person) can start the runtime against it. Every path it prints or writes into the
config is absolute, so ``raptor run --config`` works from any directory. The ground truth goes
to ``OUT/truth.jsonl``. The folder is locked while it runs (a second ``raptor sim`` there is
refused, naming the holder). The first SIGTERM or SIGINT ends it (exit 130) and removes its
device links. SIGUSR1 swaps the battery (a full pack of the configured make; it prints
``battery swapped <volts> V``): stop ``raptor run`` before, start it again after, as a swap
powers the robot down.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
from pathlib import Path
from typing import TYPE_CHECKING, Any

from raptor.errors import UsageError

if TYPE_CHECKING:
    from raptor.sim.world import WorldConfig


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="simulator config (TOML; see docs/sim.md)")
    p.add_argument("--out", metavar="DIR", default="out/sim",
                   help="where devices, truth log and runtime config go (default out/sim)")
    p.add_argument("--speed", type=float, default=1.0, metavar="K",
                   help="time scale: the world runs K times faster than real time (default 1)")
    p.add_argument("--bed", metavar="LxB", help="bed size in metres, overrides the config")
    p.add_argument("--bed-file", metavar="FILE|NAME",
                   help="the ceiling: a raptor.bed/1 file or a shipped bed name")
    p.add_argument("--unmapped", metavar="FILE",
                   help="raptor.bed/1 features in the world but not in the robot's bed "
                        "(boxes, rods, steps; docs/sim.md)")
    p.add_argument("--start", metavar="X,Y,YAW", help="start pose (m, m, rad)")
    p.add_argument("--robot-name", default="raptor-sim", help="name in the runtime config")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint the runtime listens on (repeatable)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint the runtime connects to (repeatable)")
    p.add_argument("--no-link", action="store_true", help="runtime config without Zenoh")
    p.add_argument("--capture", action="store_true", help="runtime config records captures")
    p.add_argument("--replan", default=None, metavar="service|local|none",
                   help="the runtime config's [blocked] replan (default: the runtime's, "
                        "service)")


def _floats(option: str, text: str, n: int, sep: str = ",") -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.lower().split(sep))
    except ValueError:
        values = ()
    if len(values) != n:
        raise UsageError(option, f"expected {n} numbers separated by '{sep}', got {text!r}")
    return values


def build_world_config(args: argparse.Namespace) -> WorldConfig:
    import dataclasses

    from raptor.sim.config import load_world_config, with_bed_bounds
    from raptor.sim.world import WorldConfig

    cfg = load_world_config(args.config) if args.config else WorldConfig()
    changes: dict[str, Any] = {}
    if args.bed and args.bed_file:
        raise UsageError("--bed-file", "give --bed or --bed-file, not both")
    if args.bed_file:
        changes["bed_file"] = args.bed_file
    if args.bed:
        changes["bed_file"] = ""
        length_m, width_m = _floats("--bed", args.bed, 2, "x")
        if not (0 < length_m <= 100 and 0 < width_m <= 100):
            raise UsageError("--bed", f"sides must be in (0, 100] m, got {args.bed}")
        changes.update(bed_length_m=length_m, bed_width_m=width_m)
    if args.unmapped:
        changes["unmapped_file"] = args.unmapped
    if args.start:
        changes["start"] = _floats("--start", args.start, 3)
    cfg = dataclasses.replace(cfg, **changes)
    return with_bed_bounds(cfg) if cfg.bed_file else cfg


def check_replan(replan: str | None) -> None:
    """``--replan``: one of :data:`raptor.mission.blocked.REPLAN_MODES` (or not given)."""
    from raptor.mission.blocked import REPLAN_MODES

    if replan is not None and replan not in REPLAN_MODES:
        raise UsageError("--replan", f"must be one of {', '.join(REPLAN_MODES)}, got "
                                     f"{replan!r}")


async def serve(args: argparse.Namespace) -> int:
    from raptor.sim.config import dumps_toml, runtime_config
    from raptor.sim.world import SimWorld

    out = Path(args.out).resolve()
    cfg = build_world_config(args)
    check_replan(args.replan)
    try:
        world = SimWorld(cfg, out / "dev", out / "truth.jsonl")
    except ValueError as exc:
        raise UsageError("--start", str(exc)) from exc
    await world.open()
    doc = runtime_config(cfg, world.device_paths, out / "state", robot_name=args.robot_name,
                         listen=tuple(args.listen), connect=tuple(args.connect),
                         link_enabled=not args.no_link,
                         capture_dir=out / "captures" if args.capture else None,
                         speed=args.speed, replan=args.replan)
    config_path = out / "raptor.toml"
    config_path.write_text(dumps_toml(doc))
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    assert task is not None
    stopped_by: list[str] = []

    def stop(sig: signal.Signals) -> None:
        stopped_by.append(sig.name)
        task.cancel()

    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop, sig)

    def swap() -> None:
        world.swap_battery()
        print(f"battery swapped {world.plant.battery_v:.2f} V", flush=True)

    loop.add_signal_handler(signal.SIGUSR1, swap)
    for name, path in world.device_paths.items():
        print(name, path, flush=True)
    print("robot", args.robot_name, flush=True)
    print("config", config_path, flush=True)
    print("ready", flush=True)
    with contextlib.suppress(asyncio.CancelledError):
        await world.run()
    if world.fall_event is not None:
        print("fall", json.dumps(world.fall_event), flush=True)
        return 1
    return 130 if stopped_by else 0


def run(args: argparse.Namespace) -> int:
    import logging

    from raptor import clock
    from raptor.sim.lock import FolderLock, command_line

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if not 0 < args.speed <= 1000:
        raise UsageError("--speed", f"must be in (0, 1000], got {args.speed}")
    build_world_config(args)  # every option checked before the folder is touched
    signal.signal(signal.SIGTERM, _interrupt)  # until the loop takes over: like Ctrl-C
    with FolderLock(args.out, command_line()):
        return clock.run(serve(args), clock.ClockSpec.from_speed(args.speed))


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
