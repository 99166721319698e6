"""A stand-in planner for the console's tests: the real request fields it needs, a fast answer.

``gens`` steps of ``0.05`` s each report progress; ``pop`` below 1 is refused the way the real
planner refuses it; the answer is the link tests' one-row plan (no camera, no front).
"""

from __future__ import annotations

import time

from raptor.errors import UsageError
from tests.link.mini_runtime import small_plan


def plan_request(request, progress=None):
    pop, gens = request.get("pop", 10), request.get("gens", 10)
    if pop < 1:
        raise UsageError("pop", f"must be an integer in [1, 100000], got {pop}")
    for i in range(gens):
        time.sleep(0.05)
        if progress is not None:
            progress((i + 1) / gens)
    return small_plan()
