"""Options shared by ``raptor ctl``, ``raptor planner serve`` and ``raptor router``."""

from __future__ import annotations

import argparse
from dataclasses import replace

from raptor.errors import UsageError
from raptor.link.config import Mode, ZenohSettings, check_endpoint, load_tool_settings
from raptor.link.keys import check_prefix

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def add_link_arguments(p: argparse.ArgumentParser, *, listen: bool, connect: bool) -> None:
    if connect:
        p.add_argument("--connect", action="append", metavar="ENDPOINT", default=[],
                       help=f"endpoint of the robot or router (repeatable; default "
                            f"{DEFAULT_ENDPOINT})")
    if listen:
        p.add_argument("--listen", action="append", metavar="ENDPOINT", default=[],
                       help="endpoint to listen on (repeatable)")
    p.add_argument("--config", metavar="FILE",
                   help="TOML file with a [link] table: endpoints, prefix, auth, tls, "
                        "operators/viewers (see docs/link.md)")
    p.add_argument("--prefix", default=None, help="key prefix (default: the config's or raptor)")


def settings_from_args(args: argparse.Namespace, mode: Mode,
                       default_listen: tuple[str, ...] = (),
                       default_connect: tuple[str, ...] = ()) -> tuple[ZenohSettings, str]:
    """Settings from ``--config`` and the endpoint options (options win); UsageError if bad."""
    listen = tuple(getattr(args, "listen", None) or ())
    connect = tuple(getattr(args, "connect", None) or ())
    for name, eps in (("--listen", listen), ("--connect", connect)):
        for ep in eps:
            try:
                check_endpoint(ep, name)
            except ValueError as exc:
                raise UsageError(name, str(exc).split(": ", 1)[1]) from exc
    if args.config:
        settings, prefix = load_tool_settings(args.config, mode, listen, connect)
        if not (settings.listen or settings.connect):
            settings = _with(settings, default_listen, default_connect, mode)
    else:
        settings, prefix = _with(None, listen or default_listen,
                                 connect or (() if listen else default_connect), mode), "raptor"
    if args.prefix is not None:
        try:
            prefix = check_prefix(args.prefix)
        except ValueError as exc:
            raise UsageError("--prefix", str(exc).split(": ", 1)[1]) from exc
        settings = replace(settings, prefix=prefix)
    return settings, prefix


def _with(base: ZenohSettings | None, listen: tuple[str, ...], connect: tuple[str, ...],
          mode: Mode) -> ZenohSettings:
    mode = base.mode if base is not None else mode
    if mode is Mode.CLIENT and (listen or not connect):
        mode = Mode.PEER
    try:
        if base is None:
            return ZenohSettings(mode=mode, listen=listen, connect=connect)
        return replace(base, mode=mode, listen=listen, connect=connect)
    except ValueError as exc:
        raise UsageError("--connect/--listen", str(exc)) from exc
