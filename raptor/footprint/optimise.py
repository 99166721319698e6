"""pymoo 0.6 NSGA-II / MOEA/D on a vectorised footprint problem, and the choice of one design.

* :class:`PaperProblem` — the closed form of :mod:`raptor.footprint.paper_model` as a vectorised
  pymoo ``Problem`` (objectives: area missed m², path length m; bounds only, no constraints).
* :func:`optimise` — runs the algorithm through pymoo's ask/tell loop (so a progress callback sees
  every generation) and returns the non-dominated set in the problem's own units. The same seed
  gives the same front. MOEA/D refuses constraints, and its Tchebycheff decomposition works on raw
  objective values, so it runs on :class:`Normalised` objectives (each scaled by its range over a
  seeded uniform sample of the bounds); the front is reported in raw units either way. NSGA-II
  uses pymoo's defaults (SBX, polynomial mutation, random sampling); MOEA/D uses the paper's
  15 neighbours and 0.7 neighbour-mating probability with ``pop`` uniform reference directions.
* The closed form evaluates a whole population in one numpy call, so it runs in-process; the
  true-coverage search (:func:`raptor.footprint.true_model.optimise_true`) spreads each
  generation over a process pool instead.
* :func:`select` — the rules ``knee`` (the front point farthest from the line through the two
  extremes, in objectives normalised to [0, 1]), ``min-area``, ``min-path`` and ``max-coverage``
  (= least area missed; meaningful when the first objective is the true missed area). Every rule
  considers only designs whose path is ≤ ``max_path_m`` when that is given.
* :func:`hypervolume` — pymoo's HV for a stated reference point.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymoo.core.problem import Problem

from raptor.errors import PlanError, UsageError
from raptor.footprint import paper_model

ALGORITHMS = ("nsga2", "moead")
RULES = ("knee", "min-area", "min-path", "max-coverage", "quickest")


class PaperProblem(Problem):
    """The paper's eq. 17 over the box of eq. 18: minimise [area missed, path length]."""

    def __init__(self, *, length_m: float, width_m: float,
                 camera: paper_model.Camera = paper_model.PAPER_CAMERA,
                 bounds: dict[str, tuple[float, float]] | None = None, rows: str = "floor"):
        bounds = bounds or paper_model.DEFAULT_BOUNDS
        xl = np.array([bounds[k][0] for k in paper_model.DESIGN_KEYS], dtype=float)
        xu = np.array([bounds[k][1] for k in paper_model.DESIGN_KEYS], dtype=float)
        super().__init__(n_var=4, n_obj=2, xl=xl, xu=xu)
        self.length_m, self.width_m, self.camera, self.rows = length_m, width_m, camera, rows

    def _evaluate(self, X, out, *args, **kwargs):
        out["F"] = paper_model.objectives(X, length_m=self.length_m, width_m=self.width_m,
                                          camera=self.camera, rows=self.rows)


class Normalised(Problem):
    """``inner``'s objectives mapped to ≈ [0, 1] by fixed per-objective offsets and scales."""

    def __init__(self, inner: Problem, low: np.ndarray, scale: np.ndarray):
        super().__init__(n_var=inner.n_var, n_obj=inner.n_obj, xl=inner.xl, xu=inner.xu)
        self.inner, self.low, self.scale = inner, low, scale

    @classmethod
    def from_sample(cls, inner: Problem, seed: int, n: int = 512) -> Normalised:
        rng = np.random.default_rng(seed)
        X = inner.xl + (inner.xu - inner.xl) * rng.random((n, inner.n_var))
        F = inner.evaluate(X, return_values_of=["F"])
        low, high = F.min(axis=0), F.max(axis=0)
        return cls(inner, low, np.where(high > low, high - low, 1.0))

    def _evaluate(self, X, out, *args, **kwargs):
        out["F"] = (self.inner.evaluate(X, return_values_of=["F"]) - self.low) / self.scale


@dataclass(frozen=True)
class OptimiseResult:
    """The non-dominated designs (N, n_var) and their objectives (N, n_obj), in raw units."""

    X: np.ndarray
    F: np.ndarray
    wall_s: float
    n_eval: int
    algorithm: str
    pop: int
    gens: int
    seed: int


def make_algorithm(name: str, pop: int):
    if name == "nsga2":
        from pymoo.algorithms.moo.nsga2 import NSGA2
        return NSGA2(pop_size=pop)
    if name == "moead":
        from pymoo.algorithms.moo.moead import MOEAD
        from pymoo.util.ref_dirs import get_reference_directions
        ref_dirs = get_reference_directions("uniform", 2, n_partitions=max(pop - 1, 1))
        return MOEAD(ref_dirs, n_neighbors=min(15, len(ref_dirs)), prob_neighbor_mating=0.7)
    raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {name!r}")


def optimise(problem: Problem, *, algorithm: str = "nsga2", pop: int = 100, gens: int = 50,
             seed: int = 1,
             progress: Callable[[float], None] | None = None) -> OptimiseResult:
    """Run ``algorithm`` for ``gens`` generations of ``pop``; see the module docstring."""
    from pymoo.core.evaluator import Evaluator
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    t0 = time.perf_counter()
    if algorithm == "moead":
        if problem.n_ieq_constr:
            raise PlanError("algorithm: moead does not support constraints; use nsga2")
        run_problem = Normalised.from_sample(problem, seed)
    else:
        run_problem = problem
    algo = make_algorithm(algorithm, pop)
    algo.setup(run_problem, termination=("n_gen", gens), seed=seed, verbose=False)
    evaluator = Evaluator()
    done = 0
    while algo.has_next():
        infills = algo.ask()
        evaluator.eval(run_problem, infills)
        algo.tell(infills=infills)
        done += 1
        if progress is not None:
            progress(min(done / gens, 1.0))
    res = algo.result()
    X = np.atleast_2d(res.X)
    if algorithm == "moead":
        F = problem.evaluate(X, return_values_of=["F"])
    else:
        F = np.atleast_2d(res.F)
    front = NonDominatedSorting().do(F, only_non_dominated_front=True)
    X, F = X[front], F[front]
    order = np.lexsort((F[:, 0], F[:, 1]))
    return OptimiseResult(X[order], F[order], time.perf_counter() - t0, evaluator.n_eval,
                          algorithm, pop, gens, seed)


#: ``quickest`` keeps designs within this share of the target area of the best coverage found
DEFAULT_COVERAGE_MARGIN = 0.001


@dataclass(frozen=True)
class Limits:
    """Selection limits; a member must meet every limit that is given to be selectable."""

    max_path_m: float | None = None
    max_time_s: float | None = None
    max_energy_wh: float | None = None


def feasible(F: np.ndarray, limits: Limits, time_s: np.ndarray | None,
             energy_wh: np.ndarray | None) -> np.ndarray:
    """Indices of the members that meet every given limit; a UsageError naming the limit's
    key (with the least value the front has) when none does."""
    ok = np.ones(len(F), bool)
    checks = (("max_path_m", limits.max_path_m, F[:, 1], "a path", "m"),
              ("max_time_s", limits.max_time_s, time_s, "a mission time", "s"),
              ("max_energy_wh", limits.max_energy_wh, energy_wh, "an energy", "Wh"))
    for key, limit, column, what, unit in checks:
        if limit is None:
            continue
        if column is None:
            raise UsageError(key, "this plan has no predicted time and energy to select on")
        ok &= column <= limit + 1e-9
        if not ok.any():
            best = float(np.min(column))
            raise UsageError(key, f"no design on the front has {what} <= {limit:g} {unit} "
                             f"(the least is {best:.3f} {unit})")
    return np.nonzero(ok)[0]


def select(F: np.ndarray, rule: str = "knee", max_path_m: float | None = None, *,
           limits: Limits | None = None, time_s: np.ndarray | None = None,
           energy_wh: np.ndarray | None = None, target_area_m2: float = 1.0,
           coverage_margin: float = DEFAULT_COVERAGE_MARGIN) -> int:
    """Index into ``F`` (columns: area missed, path) of the design chosen by ``rule``.

    ``quickest``: among the selectable designs whose missed area is within ``coverage_margin``
    × ``target_area_m2`` of the least missed, the one with the least mission time (``time_s``
    per member when known, else the least path); ties go to the better coverage."""
    F = np.asarray(F, dtype=float)
    limits = limits or Limits(max_path_m=max_path_m)
    idx = feasible(F, limits, time_s, energy_wh)
    sub = F[idx]
    if rule in ("min-area", "max-coverage"):
        return int(idx[np.lexsort((sub[:, 1], sub[:, 0]))[0]])
    if rule == "min-path":
        return int(idx[np.lexsort((sub[:, 0], sub[:, 1]))[0]])
    if rule == "quickest":
        near = idx[sub[:, 0] <= sub[:, 0].min() + coverage_margin * target_area_m2 + 1e-12]
        cost = (time_s if time_s is not None else F[:, 1])[near]
        return int(near[np.lexsort((F[near, 0], cost))[0]])
    if rule != "knee":
        raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
    if len(sub) < 3:
        return int(idx[np.lexsort((sub[:, 1], sub[:, 0]))[0]])
    low, high = sub.min(axis=0), sub.max(axis=0)
    N = (sub - low) / np.where(high > low, high - low, 1.0)
    a, b = N[np.argmin(N[:, 0])], N[np.argmin(N[:, 1])]
    d = b - a
    dist = np.abs(d[0] * (N[:, 1] - a[1]) - d[1] * (N[:, 0] - a[0])) / max(np.hypot(*d), 1e-12)
    return int(idx[np.argmax(dist)])


def hypervolume(F: np.ndarray, ref_point: tuple[float, float]) -> float:
    """Hypervolume of ``F`` dominated up to ``ref_point`` (points beyond it count nothing)."""
    from pymoo.indicators.hv import HV
    return float(HV(ref_point=np.asarray(ref_point, dtype=float))(np.asarray(F, dtype=float)))
