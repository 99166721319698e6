"""``raptor planner serve``: the laptop's planner, answering ``<prefix>/planner/plan`` queries.

It also answers ``<prefix>/planner/replan``: a blocked robot's request for the rest of its plan
around the keep-outs it marked (:mod:`raptor.footprint.replan`, docs/link.md), in the same pool.

A query's payload is a planner request (the fields of ``raptor plan``: bed, camera, bounds,
model, algorithm, pop, gens, seed, select, …; see docs/link.md) plus the link's ``schema``. The
service answers with intermediate ``{"ok": true, "progress": f}`` replies while it works and a
final ``{"ok": true, "result": <plan>}`` — the same plan document ``raptor plan --out`` writes —
or an error (``bad-request`` for a request the planner rejects, ``busy``, ``internal``).

Each request runs in a worker process of a pool (spawned, never forked: the Zenoh runtime's
threads do not survive a fork), so several requests proceed at once, each limited only by the
CPU it needs; the event loop only routes queries, progress and replies. Progress travels from
the workers over one multiprocessing queue.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib
import itertools
import logging
import os
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import multiprocessing as mp

    import zenoh

    from raptor.link.config import ZenohSettings

log = logging.getLogger(__name__)

PLAN_FN = "raptor.footprint.service:plan_request"
REPLAN_FN = "raptor.footprint.replan:replan_request"
PROGRESS_MIN_STEP = 0.01
PROGRESS_MIN_PERIOD_S = 0.2

# ---- worker side (runs in the pool's processes) ----------------------------------------------

_progress_queue: mp.Queue | None = None
_planning = False


def _on_sigterm(_signum: int, _frame: object) -> None:
    """Mid-plan, unwind like a Ctrl-C (the plan's own worker pool is terminated on the way);
    idle, just go."""
    if _planning:
        raise KeyboardInterrupt
    os._exit(0)


def _init_worker(queue: mp.Queue) -> None:
    """Workers ignore SIGINT (the terminal's Ctrl-C reaches the whole group; the service
    decides), stop on SIGTERM, and die with the service even when it is killed outright."""
    import signal

    from raptor.footprint.workers import die_with_parent

    global _progress_queue
    _progress_queue = queue
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    die_with_parent()


def _load(spec: str) -> Callable[..., dict[str, Any]]:
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


def _warm(spec: str) -> int:
    _load(spec)
    return os.getpid()


def _work(spec: str, token: int, request: dict[str, Any],
          dask: str | None = None,
          robot_config: dict[str, Any] | None = None) -> tuple[str, Any, str]:
    """Run one request: ("ok", plan, "") or ("error", code, reason). Never raises; SIGTERM
    ends the process once the plan's workers are stopped. With ``dask`` (the service's
    ``--dask``) the plan's populations are evaluated on that cluster; a request may not name
    a cluster itself (a remote client must not point the planner at arbitrary addresses).
    ``robot_config`` (the service's ``--robot-config``) is the robot a request's predictions
    are for when the request does not carry its own."""
    from raptor.errors import PlanError, UsageError

    global _planning

    last = [-1.0, 0.0]

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if (fraction - last[0] >= PROGRESS_MIN_STEP and now - last[1] >= PROGRESS_MIN_PERIOD_S
                and _progress_queue is not None):
            last[:] = [fraction, now]
            _progress_queue.put((token, float(fraction)))

    if isinstance(request, dict) and "dask" in request:
        return "error", "bad-request", "dask: set by the planner service (--dask), not a request"
    if dask is not None and isinstance(request, dict):
        request = {**request, "dask": dask}
    if robot_config is not None and isinstance(request, dict) and "robot_config" not in request:
        request = {**request, "robot_config": robot_config}
    _planning = True
    try:
        return "ok", _load(spec)(request, progress), ""
    except (UsageError, PlanError) as exc:
        return "error", "bad-request", str(exc)
    except Exception as exc:
        return "error", "internal", f"{type(exc).__name__}: {exc}"
    except KeyboardInterrupt:
        os._exit(143)
    finally:
        _planning = False


# ---- service side ------------------------------------------------------------------------------

class PlannerService:
    """Serves plan queries until cancelled (``await service.run()``)."""

    def __init__(self, settings: ZenohSettings, prefix: str = "raptor", workers: int | None = None,
                 plan_fn: str = PLAN_FN, max_pending: int | None = None,
                 dask: str | None = None, replan_fn: str = REPLAN_FN,
                 robot_config: dict[str, Any] | None = None) -> None:
        self.settings = settings
        self.prefix = prefix
        self.workers = workers or max(1, os.cpu_count() or 1)
        self.plan_fn = plan_fn
        self.replan_fn = replan_fn
        self.dask = dask
        self.robot_config = robot_config
        self.max_pending = max_pending or 4 * self.workers
        self.ready = asyncio.Event()
        self.session: zenoh.Session | None = None
        self.served = 0
        self._tokens = itertools.count()
        self._queries: dict[int, zenoh.Query] = {}
        self._tg: asyncio.TaskGroup | None = None
        self.abandoned = 0

    async def run(self) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from raptor.link.config import open_session_async
        from raptor.link.keys import planner_alive, planner_plan, planner_replan

        ctx = multiprocessing.get_context("spawn")
        queue = ctx.Queue()
        pool = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_init_worker,
                                   initargs=(queue,))
        loop = asyncio.get_running_loop()
        session = None
        entities: list[Any] = []
        try:
            await asyncio.gather(*(loop.run_in_executor(pool, _warm, spec)
                                   for spec in (self.plan_fn, self.replan_fn)
                                   for _ in range(self.workers)))
            session = self.session = await open_session_async(self.settings)
            async with asyncio.TaskGroup() as tg:
                self._tg = tg
                tg.create_task(self._forward_progress(queue))
                for key, spec in ((planner_plan(self.prefix), self.plan_fn),
                                  (planner_replan(self.prefix), self.replan_fn)):
                    entities.append(session.declare_queryable(
                        key, self._on_query(loop, pool, spec)))
                entities.append(session.liveliness().declare_token(planner_alive(self.prefix)))
                self.ready.set()
                log.info("planner: serving %s with %d workers", planner_plan(self.prefix),
                         self.workers)
                await loop.create_future()
        finally:
            self._tg = None
            for e in reversed(entities):
                e.undeclare()
            if session is not None:
                session.close()
            queue.put(None)
            pool.shutdown(wait=False, cancel_futures=True)
            _stop_workers()
            # join the executor's manager thread now that its workers are gone, so that the
            # interpreter's exit hook does not wake a pipe the broken pool has closed
            pool.shutdown(wait=True)

    def _on_query(self, loop: asyncio.AbstractEventLoop, pool: Any,
                  spec: str) -> Callable[[zenoh.Query], None]:
        """The queryable's callback (a Zenoh thread): the query to the loop, for ``spec``."""
        from raptor.link.client import hand_over

        def on_query(q: zenoh.Query) -> None:
            hand_over(loop, self._accept, pool, q,
                      q.payload.to_bytes() if q.payload is not None else b"", spec)
        return on_query

    def _accept(self, pool, query: zenoh.Query, payload: bytes, spec: str) -> None:
        from raptor.link import codec

        try:
            if self._tg is None:
                raise RuntimeError("planner stopped")
            if len(self._queries) >= self.max_pending:
                query.reply(query.key_expr, codec.encode_error(
                    "busy", f"{len(self._queries)} requests pending; try again later"))
                query.drop()
                return
            self._tg.create_task(self._serve(pool, query, payload, spec))
        except RuntimeError:
            query.drop()

    async def _serve(self, pool, query: zenoh.Query, payload: bytes, spec: str) -> None:
        from raptor.link import codec
        from raptor.link.errors import CodecError

        token = next(self._tokens)
        try:
            request = codec.decode(payload, "request") if payload.strip() else {}
            self._queries[token] = query
            status, value, reason = await asyncio.get_running_loop().run_in_executor(
                pool, _work, spec, token, request,
                self.dask if spec == self.plan_fn else None,
                self.robot_config if spec == self.plan_fn else None)
            body = (codec.encode_ok(value) if status == "ok"
                    else codec.encode_error(value, reason))
        except CodecError as exc:
            body = codec.encode_error(exc.code, exc.reason)
        except asyncio.CancelledError:
            self.abandoned += 1
            raise
        except Exception as exc:
            body = codec.encode_error("internal", f"{type(exc).__name__}: {exc}")
        finally:
            self._queries.pop(token, None)
        self.served += 1
        try:
            query.reply(query.key_expr, body)
        except Exception as exc:
            log.info("planner: reply not sent: %r", exc)
        finally:
            query.drop()

    async def _forward_progress(self, queue: mp.Queue) -> None:
        """Relay (token, fraction) from the workers as progress replies to their queries."""
        from raptor.link import codec

        while (item := await asyncio.to_thread(queue.get)) is not None:
            token, fraction = item
            query = self._queries.get(token)
            if query is not None:
                try:
                    query.reply(query.key_expr, codec.encode_progress(fraction))
                except Exception as exc:
                    log.debug("planner: progress not sent: %r", exc)


#: how long stopped workers may take to finish their plan's cleanup before they are killed
STOP_GRACE_S = 1.5


def _stop_workers() -> None:
    """SIGTERM every worker process (a plan under way stops its own pool first), then wait,
    killing any that outlast the grace period: nothing is left running after the service."""
    import multiprocessing

    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    deadline = time.monotonic() + STOP_GRACE_S
    for child in children:
        child.join(max(0.0, deadline - time.monotonic()))
        if child.is_alive():
            child.kill()
            child.join(1.0)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from raptor.link.cli_common import add_link_arguments

    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    serve = sub.add_parser("serve", help="answer plan queries until interrupted")
    add_link_arguments(serve, listen=True, connect=True)
    serve.add_argument("--workers", type=int, default=None,
                       help="planning processes (default: the number of CPUs)")
    serve.add_argument("--dask", metavar="ADDRESS", default=None,
                       help="evaluate the true model's populations on the Dask scheduler at "
                       "ADDRESS (e.g. tcp://127.0.0.1:8786) instead of local processes")
    serve.add_argument("--robot-config", metavar="FILE", default=None,
                       help="predict time and energy for this robot (a raptor.toml or the "
                       "[energy] table `raptor energy fit` writes) when a request carries no "
                       "robot_config of its own")


def run(args: argparse.Namespace) -> int:
    from raptor.errors import UsageError
    from raptor.link.cli_common import DEFAULT_ENDPOINT, settings_from_args
    from raptor.link.config import Mode

    if args.workers is not None and not 1 <= args.workers <= 64:
        raise UsageError("--workers", f"must be in [1, 64], got {args.workers}")
    settings, prefix = settings_from_args(args, Mode.CLIENT,
                                          default_connect=(DEFAULT_ENDPOINT,))
    if args.dask is not None:
        from raptor.footprint.workers import check_dask_address
        try:
            check_dask_address(args.dask)
        except UsageError as exc:
            raise UsageError("--dask", str(exc).split(": ", 1)[1]) from None
    robot_config = None
    if args.robot_config is not None:
        from raptor.errors import ConfigError
        from raptor.footprint.robot_config import load_robot_config
        try:
            robot_config = load_robot_config(args.robot_config)
        except ConfigError as exc:
            raise UsageError("--robot-config", str(exc)) from None
    service = PlannerService(settings, prefix, args.workers, dask=args.dask,
                             robot_config=robot_config)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    return asyncio.run(_serve_until_signal(service))


async def _serve_until_signal(service: PlannerService) -> int:
    import signal
    import sys

    from raptor.link.errors import LinkUnreachable

    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    assert task is not None
    stopped_by: list[signal.Signals] = []

    def stop(sig: signal.Signals) -> None:
        if not stopped_by:
            stopped_by.append(sig)
            task.cancel()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop, sig)

    from raptor.link.keys import planner_plan

    serving = asyncio.ensure_future(service.run())
    ready = asyncio.ensure_future(service.ready.wait())
    try:
        await asyncio.wait({serving, ready}, return_when=asyncio.FIRST_COMPLETED)
        if ready.done():
            where = ", ".join(service.settings.listen + service.settings.connect)
            print(f"raptor planner: serving {planner_plan(service.prefix)} via {where} with "
                  f"{service.workers} workers", flush=True)
        else:
            ready.cancel()
        await serving
    except LinkUnreachable as exc:
        print(f"raptor planner: {exc}", file=sys.stderr)
        return 3
    except ImportError as exc:
        print(f"raptor planner: the planner ({service.plan_fn}) cannot be loaded: {exc}",
              file=sys.stderr)
        return 1
    except asyncio.CancelledError:
        if not stopped_by:
            raise
        sig = stopped_by[0]
        print(f"raptor planner: stopped ({sig.name}); {service.served} requests served, "
              f"{service.abandoned} abandoned unanswered; no worker left running",
              file=sys.stderr, flush=True)
        return 128 + sig.value
    return 0
