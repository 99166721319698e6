"""A stand-in for ``raptor.footprint.service.plan_request`` to test the service's plumbing.

It has the real function's contract (request dict and progress callback in, plan document out,
UsageError for a bad request) and records in the plan which process served it and when, so a
test can see that requests ran side by side. The real planner is tested too when it is present.
"""

from __future__ import annotations

import os
import time

from raptor.errors import UsageError
from tests.link.mini_runtime import small_plan


def plan_request(request, progress=None):
    unknown = set(request) - {"work_s", "length_m"}
    if unknown:
        raise UsageError(sorted(unknown)[0], "unknown request field")
    work_s = float(request.get("work_s", 0.0))
    t0 = time.time()
    steps = 10
    for i in range(steps):
        time.sleep(work_s / steps)
        if progress is not None:
            progress((i + 1) / steps)
    plan = small_plan(float(request.get("length_m", 3.0)))
    plan["served"] = {"pid": os.getpid(), "t0": t0, "t1": time.time()}
    return plan
