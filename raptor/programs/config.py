"""`raptor config check FILE`: validate a runtime config exactly as `raptor run` would,
without starting anything (devices must exist unless ``--no-devices``)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="validate a runtime config file",
                           description="validate a runtime config file")
    check.add_argument("file", metavar="FILE",
                       help="the TOML config (e.g. /etc/raptor/raptor.toml)")
    check.add_argument("--no-devices", action="store_true",
                       help="do not require the configured device paths to exist")


def run(args: argparse.Namespace) -> int:
    from raptor.config import load_config

    cfg = load_config(args.file, check_devices=not args.no_devices)
    devices = ", ".join(f"{rc.name}={rc.path}" for rc in cfg.devices.roboclaws)
    print(f"{args.file}: ok (robot {cfg.robot_name!r}; {devices}, "
          f"hedgehog={cfg.devices.hedgehog.path}; control {cfg.control.rate_hz:g} Hz)")
    return 0
