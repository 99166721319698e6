"""Dask evaluation: the same true-model search on a loopback Dask cluster of 2 workers against
1 worker (``python -m tools.bench --only dask``).

The bed is the 4 × 2 true model (the multi-cell ceiling planner's B3 takes its place once it is
wired into ``raptor plan``); pop 48 × 4 generations (``--quick``: pop 24 × 2). Each cluster is
started before its timer and stopped after it, so the figure is the search's wall time only.
The ratio is 1-worker time / 2-worker time (the speed-up; ideal 2). On the shared 2-core
machine the other sessions' load caps it: read it as "measured under load".
"""

from __future__ import annotations

import time

from raptor.footprint import service
from raptor.footprint.workers import loopback_cluster
from tools.bench import Result


def _search_s(n_workers: int, pop: int, gens: int) -> float:
    request = {"model": "true", "bed": {"length_m": 4.0, "width_m": 2.0}, "pop": pop,
               "gens": gens, "seed": 1}
    with loopback_cluster(n_workers) as address:
        service.plan_request({**request, "pop": 8, "gens": 1, "dask": address})   # warm up
        t0 = time.perf_counter()
        service.plan_request({**request, "dask": address})
        return time.perf_counter() - t0


def run(quick: bool) -> list[Result]:
    pop, gens = (24, 2) if quick else (48, 4)
    one = _search_s(1, pop, gens)
    two = _search_s(2, pop, gens)
    label = f"4x2 true model, pop {pop} x {gens} gens"
    return [
        Result("dask", f"{label}: 1 worker", one, "s"),
        Result("dask", f"{label}: 2 workers", two, "s"),
        Result("dask", f"{label}: speed-up 2 workers / 1", one / two, "x",
               target=">= 1.5 on an idle 2-core machine", ok=one / two >= 1.5),
    ]
