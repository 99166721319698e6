"""Where a population is evaluated: in this process, on local worker processes, or on Dask.

:class:`WorkerPool` splits a batch of design vectors into chunks and maps a picklable chunk
function over them. Three back ends, one contract (``evaluate(designs, cfg) -> F`` in order):

* one worker — in-process, no pool;
* ``workers`` > 1 — a ``multiprocessing`` pool, forked (cheap, works from any script) unless
  the process already runs other threads (a Zenoh session in the planner service, say) whose
  locks a fork could copy mid-use; then from a fresh fork server;
* a Dask scheduler address — ``distributed.Client.map`` over the chunks on an existing cluster
  (``workers`` is then ignored: the chunks follow the cluster's worker count).

Stopping: local workers ignore SIGINT (a Ctrl-C reaches the whole foreground process group;
only the parent decides what it means), die by SIGTERM, and ask the kernel to send them SIGTERM
when their parent dies (Linux ``PR_SET_PDEATHSIG``), so a killed planner leaves no process
behind. A batch interrupted mid-way (Ctrl-C, SIGTERM turned into ``KeyboardInterrupt``) makes
:meth:`WorkerPool.close` terminate the workers instead of waiting for them; on Dask it cancels
the batch's futures.

The planner's entry points do not take a Dask address themselves: :func:`evaluation` sets the
address and a result observer for the pools created inside its ``with`` block (a context
variable), so every search that evaluates through :class:`WorkerPool` — the single-bed true
model and the multi-cell ceiling planner alike — runs on Dask without a change of signature.
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from raptor.errors import UsageError

if TYPE_CHECKING:
    from multiprocessing.pool import Pool

ChunkFn = Callable[..., np.ndarray]
Observer = Callable[[np.ndarray], None]
Init = Callable[[Any], None]

#: how long connecting to a Dask scheduler may take before the address is refused
DASK_CONNECT_TIMEOUT_S = 5.0
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class EvaluationSettings:
    """Settings of the pools created within :func:`evaluation`."""

    dask_address: str | None = None
    observer: Observer | None = None


_SETTINGS: contextvars.ContextVar[EvaluationSettings | None] = contextvars.ContextVar(
    "raptor_evaluation", default=None)


@contextlib.contextmanager
def evaluation(dask_address: str | None = None,
               observer: Observer | None = None) -> Iterator[None]:
    """Pools created in this block evaluate on ``dask_address`` (when given) and pass every
    evaluated objective matrix to ``observer`` (progress displays track the best so far)."""
    token = _SETTINGS.set(EvaluationSettings(dask_address, observer))
    try:
        yield
    finally:
        _SETTINGS.reset(token)


def die_with_parent() -> None:
    """Ask Linux to SIGTERM this process when its parent dies; elsewhere a no-op."""
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _init_local_worker(parent_pid: int | None, init: Init | None, context: Any) -> None:
    """``parent_pid``: the forking process, to catch its death before the death signal was
    armed (None for fork-server children, whose parent is the fork server)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent()
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)
    if init is not None:
        init(context)


_installed_context: list[Any] = []


def _with_context(chunk: np.ndarray, *, init: Init, context: Any, fn: ChunkFn) -> np.ndarray:
    """On a Dask worker: install the (scattered, so sent once per worker) context the first
    time this worker sees it, then evaluate the chunk."""
    if not _installed_context or _installed_context[0] is not context:
        init(context)
        _installed_context[:] = [context]
    return fn(chunk)


class WorkerPool:
    """Evaluates design batches in chunks (module docstring); use as a context manager or call
    :meth:`close`.

    Two calling conventions: without ``init``, ``fn((chunk, cfg))`` with the ``cfg`` given to
    :meth:`evaluate` (sent with every chunk; the true model's small config); with ``init``,
    ``init(context)`` runs once in every worker (a large per-bed context sent once) and then
    ``fn(chunk)`` evaluates against it."""

    def __init__(self, workers: int, fn: ChunkFn, *, init: Init | None = None,
                 context: Any = None) -> None:
        settings = _SETTINGS.get() or EvaluationSettings()
        self.workers = max(1, workers)
        self.fn = fn
        self.init, self.context = init, context
        self._context_ref: Any = None
        self.observer = settings.observer
        self.dask_address = settings.dask_address
        self._busy = False
        self._pool: Pool | None = None
        self._client: Any = None
        self._futures: list[Any] = []
        if self.dask_address is not None:
            self._client = connect_dask(self.dask_address)
            if init is not None:
                self._context_ref = self._client.scatter(context, broadcast=True, hash=False)
        elif self.workers > 1:
            method = "fork" if threading.active_count() == 1 else "forkserver"
            self._pool = multiprocessing.get_context(method).Pool(
                self.workers, initializer=_init_local_worker,
                initargs=(os.getpid() if method == "fork" else None, init, context))
        elif init is not None:
            init(context)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def backend(self) -> str:
        if self._client is not None:
            return f"dask {self.dask_address}"
        return f"{self.workers} local processes" if self._pool is not None else "in-process"

    def evaluate(self, designs: np.ndarray, cfg: Any = None) -> np.ndarray:
        fn = self.fn
        with_init = self.init is not None
        self._busy = True
        if self._client is not None:
            n = max(1, len(self._client.scheduler_info().get("workers", {})))
            chunks = [c for c in np.array_split(designs, 2 * n) if len(c)]
            if with_init:
                self._futures = self._client.map(_with_context, chunks, init=self.init,
                                                 context=self._context_ref, fn=fn, pure=False)
            else:
                self._futures = self._client.map(fn, [(c, cfg) for c in chunks], pure=False)
            F = np.concatenate(self._client.gather(self._futures))
            self._futures = []
        elif self._pool is not None:
            chunks = [c for c in np.array_split(designs, self.workers * 2) if len(c)]
            F = np.concatenate(self._pool.map(fn, chunks if with_init else
                                              [(c, cfg) for c in chunks]))
        else:
            F = fn(designs) if with_init else fn((designs, cfg))
        self._busy = False
        if self.observer is not None:
            self.observer(F)
        return F

    def close(self, abort: bool = False) -> None:
        """Release the workers: wait for idle ones, terminate them when a batch was cut short
        (or ``abort``)."""
        if self._pool is not None:
            if self._busy or abort:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None
        if self._client is not None:
            if self._futures:
                with contextlib.suppress(Exception):
                    self._client.cancel(self._futures)
            self._client.close()
            self._client = None


def connect_dask(address: str) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address``; a refused or unreachable
    address is a :class:`UsageError` naming ``dask``."""
    try:
        from distributed import Client
    except ImportError as exc:
        raise UsageError("dask", f"needs dask[distributed] installed ({exc})") from None
    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError("dask", f"cannot reach the Dask scheduler at {address}: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                         ) from None


def check_dask_address(address: str) -> None:
    """Refuse a scheduler address that cannot be reached or has no workers, before the search."""
    client = connect_dask(address)
    try:
        if not client.scheduler_info().get("workers"):
            raise UsageError("dask", f"the Dask scheduler at {address} has no workers")
    finally:
        client.close()


@contextlib.contextmanager
def loopback_cluster(n_workers: int) -> Iterator[str]:
    """A ``distributed.LocalCluster`` of ``n_workers`` single-threaded worker processes bound
    to 127.0.0.1 (scheduler, workers and their HTTP endpoints; no dashboard); yields the
    scheduler address. For trying ``--dask`` on one machine, the tests and the benchmark."""
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None,
                           scheduler_kwargs={"dashboard": False,
                                             "dashboard_address": "127.0.0.1:0"},
                           worker_dashboard_address=None)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()
