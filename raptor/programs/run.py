"""`raptor run --config FILE`: the robot's process (the systemd service).

Builds what the runtime is handed: the Zenoh link (unless ``[link] enabled = false``) and the
capture recorder (when ``[capture] enabled``), then runs :class:`raptor.runtime.app.Runtime` on
the event loop's clock and closes the recorder.

Exit codes: 0 after SIGTERM/SIGINT (motors stopped), 1 after an unhandled error (motors
stopped; systemd restarts it), 2 for a bad config, plan or option (one line on stderr).
"""

from __future__ import annotations

import argparse
import logging
import sys

from raptor.errors import UsageError

log = logging.getLogger("raptor.runtime")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, metavar="FILE",
                        help="the runtime config (TOML), e.g. /etc/raptor/raptor.toml")
    parser.add_argument("--plan", metavar="FILE",
                        help="plan to load at start-up (default: the last uploaded one)")
    parser.add_argument("--start", action="store_true",
                        help="start the plan as soon as the first pose exists")
    parser.add_argument("--speed", type=float, default=1.0, metavar="K",
                        help="clock speed factor for runs against the simulator (default 1: "
                             "real time)")
    parser.add_argument("--log-level", default="info",
                        choices=["debug", "info", "warning", "error"])


def run(args: argparse.Namespace) -> int:
    """Options are checked before the runtime (filterpy, scipy: ~1.7 s on a Pi) is imported."""
    if not 0.01 <= args.speed <= 1000:
        raise UsageError("--speed", f"must be in [0.01, 1000], got {args.speed:g}")
    if args.start and not args.plan:
        raise UsageError("--start", "needs --plan FILE")
    from raptor.clock import ClockSpec
    from raptor.clock import run as run_on_clock
    from raptor.config import load_config
    from raptor.plan import load_plan
    from raptor.runtime.app import Runtime

    logging.basicConfig(stream=sys.stderr, level=args.log_level.upper(),
                        format="%(levelname)s %(name)s: %(message)s")
    cfg = load_config(args.config, check_devices=True)
    plan = None
    if args.plan:
        plan = load_plan(args.plan)
        from raptor.runtime.ceiling import Ceiling

        Ceiling(cfg).check_plan(plan)   # the robot's bed: the rectangle, or bed_file's polygons
    link = None
    if cfg.link.enabled:
        try:
            from raptor.link.robot import make_robot_link
        except ModuleNotFoundError as exc:
            log.warning("link disabled: %s", exc)
        else:
            link = make_robot_link(cfg.link)
    recorder = None
    if cfg.capture.enabled:
        from raptor.capture.recorder import open_recorder

        recorder = open_recorder(cfg)
    try:
        runtime = Runtime(cfg, plan=plan, start=args.start, recorder=recorder, link=link)
        return run_on_clock(runtime.run(), ClockSpec.from_speed(args.speed))
    finally:
        if recorder is not None:
            recorder.close()
