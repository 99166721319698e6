"""Planner figures: closed-form and true-coverage evaluation rates, optimiser wall times.

* closed-form evaluations/s, vectorised (one numpy call over a batch) against a per-design
  Python loop over the same function (the ratio is the point);
* NSGA-II wall time on 4 × 2 at pop 250 / 500 / 2000 × 10 generations, next to the paper's
  Table 1 times (0.0666 / 0.182 / 1.424 s; a different machine, so compare the scale);
* true-coverage evaluations/s of a 4 × 2 plan at 1 cm on one core, and its area error against a
  fine (2.5 mm) raster of the same plan (targets ≥ 250 /s, ≤ 0.5 % of the bed);
* the true-model NSGA-II run (pop 100 × 50 generations on 4 × 2, both cores; target < 30 s).

On a shared machine the absolute figures are noisy: read them as "measured under load".
"""

from __future__ import annotations

import os

import numpy as np

from raptor.footprint import optimise, paper_model
from tools.bench import Result, rate_per_s

PAPER_NSGA2_S = {250: 0.0666, 500: 0.182, 2000: 1.424}


def _designs(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.array([v[0] for v in paper_model.DEFAULT_BOUNDS.values()])
    hi = np.array([v[1] for v in paper_model.DEFAULT_BOUNDS.values()])
    return lo + (hi - lo) * rng.random((n, 4))


def closed_form(quick: bool) -> list[Result]:
    X = _designs(10_000)
    small = X[: 300 if quick else 2000]

    def vectorised():
        paper_model.objectives(X, length_m=4.0, width_m=2.0)

    def loop():
        for x in small:
            paper_model.objectives(x, length_m=4.0, width_m=2.0)

    t = 0.2 if quick else 1.0
    vec = rate_per_s(vectorised, min_time_s=t) * len(X)
    per = rate_per_s(loop, min_time_s=t) * len(small)
    return [Result("footprint", "closed-form evals/s (vectorised)", vec, "1/s",
                   "per-design Python loop", per)]


def nsga2_times(quick: bool) -> list[Result]:
    problem = optimise.PaperProblem(length_m=4.0, width_m=2.0)
    optimise.optimise(problem, pop=20, gens=2, seed=0)    # pymoo's imports, not its speed
    out = []
    for pop in (250, 500) if quick else (250, 500, 2000):
        times = [optimise.optimise(problem, pop=pop, gens=10, seed=s).wall_s
                 for s in ((1,) if quick else (1, 2, 3))]
        out.append(Result("footprint", f"NSGA-II pop {pop} x 10 gens (median)",
                          float(np.median(times)), "s", "paper Table 1", PAPER_NSGA2_S[pop]))
    return out


def run(quick: bool) -> list[Result]:
    results = closed_form(quick) + nsga2_times(quick)
    results += true_coverage(quick)
    return results


def true_coverage(quick: bool) -> list[Result]:
    from raptor.footprint import service, true_model
    from raptor.footprint.camera import CameraModel
    from raptor.footprint.zigzag_paper import build_plan

    plan = build_plan(paper_model.PAPER_DESIGN, length_m=4.0, width_m=2.0)
    design, cam = paper_model.PAPER_DESIGN, CameraModel()

    def one():
        true_model.evaluate_plan_coverage(plan, cam, design, resolution_m=0.01)

    rate = rate_per_s(one, min_time_s=0.5 if quick else 2.0)
    coarse = true_model.evaluate_plan_coverage(plan, cam, design, resolution_m=0.01)
    fine = true_model.evaluate_plan_coverage(plan, cam, design, resolution_m=0.0025)
    err = abs(coarse.area_missed_m2 - fine.area_missed_m2) / 8.0
    out = [
        Result("footprint", "true-coverage evals/s (4x2, 1 cm, one core)", rate, "1/s",
               target=">= 250", ok=rate >= 250),
        Result("footprint", "true-coverage area error vs 2.5 mm raster", 100 * err,
               "% of bed", target="<= 0.5", ok=err <= 0.005),
    ]
    workers = min(2, os.cpu_count() or 1)
    request = {"bed": {"length_m": 4.0, "width_m": 2.0}, "model": "true", "pop": 100,
               "gens": 10 if quick else 50, "seed": 1, "workers": workers,
               "select": "max-coverage", "max_path_m": 15.0893, "evaluate": True}
    doc = service.plan_request(request)
    wall = doc["algorithm"]["wall_s"]
    gens = request["gens"]
    out.append(Result("footprint", f"true-model NSGA-II pop 100 x {gens} gens ({workers} "
                      f"workers)", wall, "s", target="< 30" if gens == 50 else "",
                      ok=(wall < 30) if gens == 50 else None))
    out.append(Result("footprint", "  ... its CPU time (all processes)",
                      doc["algorithm"]["cpu_s"], "s"))
    tc = doc["true_coverage"]
    cov, path = 100 * tc["coverage_fraction"], doc["objectives"]["path_length_m"]
    tracked = 100 * tc["tracking_error"]["p05_fraction"]
    out += [
        Result("footprint", "true-model max-coverage plan (path <= 15.09 m): coverage, 1 cm",
               cov, "%", target=">= 99.5", ok=cov >= 99.5),
        Result("footprint", "  ... its path", path, "m", "paper's 4x2 path", 15.0893,
               target="<= 15.09", ok=path <= 15.0893),
        Result("footprint", "  ... coverage under +-2 cm row error (5th percentile)", tracked,
               "%", target=">= 99", ok=tracked >= 99),
        Result("footprint", "  ... coverage of the paper's own plan, 1 cm",
               100 * coarse.coverage_fraction, "%"),
    ]
    return out
