"""Dask evaluation: the same search on a loopback Dask cluster of 2 workers against 1 worker
(``python -m tools.bench --only dask``): the ceiling planner on B3 (``b3-l-shape``, pop 8 × 2
generations; ``--quick`` 8 × 1) and the 4 × 2 true model (pop 48 × 4; ``--quick`` 24 × 2) —
small budgets, to stay near a minute on the shared 2-core machine. Each cluster is started,
and a one-generation search warms it, before the timer; the figure is the search's wall time
only, which on B3 includes the serial parts of ``plan_bed`` (the bed's C-space and visible
target, the seeds, the final plan's report) and each worker's own warm-up of the per-angle
decomposition cache — at this budget they dominate. The ratio is 1-worker time / 2-worker time
(the speed-up; ideal 2). On the shared machine the other sessions' load caps it: read it as
"measured under load".
"""

from __future__ import annotations

import time

from raptor.bed import load_bed
from raptor.footprint import service
from raptor.footprint.workers import loopback_cluster
from tools.bench import Result


def _search_s(n_workers: int, pop: int, gens: int, bed: dict) -> float:
    request = {**bed, "pop": pop, "gens": gens, "seed": 1}
    with loopback_cluster(n_workers) as address:
        service.plan_request({**request, "pop": 4, "gens": 1, "dask": address})   # warm up
        t0 = time.perf_counter()
        service.plan_request({**request, "dask": address})
        return time.perf_counter() - t0


def run(quick: bool) -> list[Result]:
    cases = [("B3 ceiling planner", {"model": "ceiling",
                                     "bed_file": load_bed("b3-l-shape").to_json()},
              (8, 1) if quick else (8, 2)),
             ("4x2 true model", {"model": "true", "bed": {"length_m": 4.0, "width_m": 2.0}},
              (24, 2) if quick else (48, 4))]
    out = []
    for name, bed, (pop, gens) in cases:
        one = _search_s(1, pop, gens, bed)
        two = _search_s(2, pop, gens, bed)
        label = f"{name}, pop {pop} x {gens} gens"
        out += [Result("dask", f"{label}: 1 worker", one, "s"),
                Result("dask", f"{label}: 2 workers", two, "s"),
                Result("dask", f"{label}: speed-up 2 workers / 1", one / two, "x",
                       target=">= 1.5 on an idle 2-core machine", ok=one / two >= 1.5)]
    return out
