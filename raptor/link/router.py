"""``raptor router``: a Zenoh session in router mode, for networks without ``zenohd``.

There is no ``zenohd`` on PyPI or in Debian; a Python session opened with ``mode: router``
routes between clients and peers just as well (stack notes §1.7). Robots, planner services and
operators connect to it; with ``--config`` it authenticates them (``auth.dictionary_file``), can
require TLS, and enforces the access-control list (``operators`` / ``viewers``) for the whole
fleet. The first line printed is the listening locator (useful with port 0).
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    from raptor.link.cli_common import add_link_arguments

    add_link_arguments(p, listen=True, connect=False)


def run(args: argparse.Namespace) -> int:
    import asyncio
    from dataclasses import replace

    from raptor.link.cli_common import DEFAULT_ENDPOINT, settings_from_args
    from raptor.link.config import Mode

    settings, _ = settings_from_args(args, Mode.ROUTER, default_listen=(DEFAULT_ENDPOINT,))
    settings = replace(settings, mode=Mode.ROUTER, adminspace=True)
    return asyncio.run(serve(settings))


async def serve(settings) -> int:
    import asyncio
    import signal
    import sys

    from raptor.link.config import listening_locators, open_session_async
    from raptor.link.errors import LinkUnreachable

    try:
        session = await open_session_async(settings)
    except LinkUnreachable as exc:
        print(f"raptor router: {exc}", file=sys.stderr)
        return 3
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        locators = await asyncio.to_thread(listening_locators, session)
        print(f"raptor router: listening on {' '.join(locators)}", flush=True)
        await stop.wait()
    finally:
        session.close()
    return 0
