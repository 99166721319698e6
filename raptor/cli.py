"""`raptor` — one entry point whose subcommands delegate to the modules that own them.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and ``run(args) -> int``.
Those modules import their heavy dependencies (pymoo, filterpy, matplotlib, zenoh) inside
``run`` so that ``raptor --help`` and fast commands stay fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from raptor import __version__
from raptor.errors import RaptorError
from raptor.interrupt import Interrupted

#: subcommand -> (module, one-line help). Modules are imported only to build their parser.
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("raptor.footprint.cli", "find the camera mounting and zig-zag plan for a bed"),
    "run": ("raptor.programs.run", "run the robot (the systemd service)"),
    "config": ("raptor.programs.config", "check a runtime configuration file"),
    "bed": ("raptor.programs.bed", "check a raptor.bed/1 ceiling file"),
    "energy": ("raptor.programs.energy", "fit the energy model to recorded missions"),
    "sim": ("raptor.sim.cli", "serve the simulated robot's devices on pseudo-terminals"),
    "demo": ("raptor.sim.demo", "plan, simulate and drive a whole mission on this machine"),
    "capture": ("raptor.capture.cli", "inspect, dump, extract and import serial captures"),
    "replay": ("raptor.capture.replay_cli", "replay a capture through the real runtime"),
    "planner": ("raptor.link.planner_service", "serve the planner over Zenoh"),
    "ctl": ("raptor.link.ctl", "command and watch a robot over Zenoh"),
    "router": ("raptor.link.router", "run a loopback Zenoh router"),
    "console": ("raptor.console.server", "serve the operator's web console"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="raptor",
        description="Raptor false-ceiling inspection robot: planner, runtime, simulator.",
    )
    parser.add_argument("--version", action="version", version=f"raptor {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module_name.startswith(exc.name):
                raise
            continue
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except RaptorError as exc:
        print(f"raptor {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        left = f"; {exc.left}" if exc.left else ""
        print(f"raptor {args.command}: interrupted ({exc.signal_name}){left}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"raptor {args.command}: interrupted (SIGINT)", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``| head``): not an error; stdout must not be flushed again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
