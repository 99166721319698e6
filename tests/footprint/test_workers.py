"""WorkerPool: both calling conventions give the in-order results on every back end (local
processes, in-process, Dask), the observer sees every batch."""

from __future__ import annotations

import os

import numpy as np
import pytest

from raptor.footprint.workers import WorkerPool, evaluation

_CONTEXT: list[float] = []


def _install(scale: float) -> None:
    _CONTEXT[:] = [scale]


def _scaled(chunk: np.ndarray) -> np.ndarray:
    return np.c_[chunk[:, 0] * _CONTEXT[0], np.full(len(chunk), os.getpid())]


def _with_cfg(args) -> np.ndarray:
    chunk, cfg = args
    return np.c_[chunk[:, 0] + cfg, np.full(len(chunk), os.getpid())]


X = np.arange(24, dtype=float).reshape(12, 2)


@pytest.mark.parametrize("workers", [1, 2])
def test_local_pools_keep_order_and_spread_the_work(workers):
    seen = []
    with evaluation(observer=seen.append):
        with WorkerPool(workers, _scaled, init=_install, context=3.0) as pool:
            a = pool.evaluate(X)
        with WorkerPool(workers, _with_cfg) as pool:
            b = pool.evaluate(X, 0.5)
    assert a[:, 0].tolist() == (X[:, 0] * 3).tolist()
    assert b[:, 0].tolist() == (X[:, 0] + 0.5).tolist()
    assert len(set(a[:, 1])) <= workers and (os.getpid() in a[:, 1]) is (workers == 1)
    assert len(seen) == 2 and seen[0] is not None


def test_dask_with_a_context_sent_once():
    pytest.importorskip("distributed")
    from raptor.footprint.workers import loopback_cluster

    with (loopback_cluster(2) as address, evaluation(address),
          WorkerPool(1, _scaled, init=_install, context=2.0) as pool):
        assert pool.backend == f"dask {address}"
        a = pool.evaluate(X)
        b = pool.evaluate(X)
    assert a[:, 0].tolist() == b[:, 0].tolist() == (X[:, 0] * 2).tolist()
    assert os.getpid() not in a[:, 1]


def test_pool_works_when_other_threads_run():
    """With another thread alive the workers come from a fork server (their parent is the
    server, not this process): they must still start and evaluate."""
    import threading

    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        with WorkerPool(2, _scaled, init=_install, context=1.0) as pool:
            got = pool.evaluate(X)
    finally:
        stop.set()
        other.join()
    assert got[:, 0].tolist() == X[:, 0].tolist() and os.getpid() not in got[:, 1]
