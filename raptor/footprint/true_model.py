"""``--model true``: optimise the TRUE missed area and the path length, zig-zag included.

The closed form of the paper fixes the zig-zag from the mount alone (rows of width b, length
L − R). Here the plan itself is searched together with the mount, and every candidate is scored
by sweeping the camera's real footprint (:mod:`raptor.footprint.camera`) along the real motions
(:mod:`raptor.footprint.sweep`) over the bed (:mod:`raptor.footprint.coverage_raster`).

Design vector (:data:`VARIABLES`, bounds from :func:`bounds`):

====  ==================  ==========================================================================
 0-3  x_m y_m α β         the mount, in the paper's coordinates and bounds (eq. 18)
 4    n_rows              number of rows (real, rounded)
 5    side_lo_m           how far the outer band reaches beyond the wall Y = 0 (− = short of it)
 6    side_hi_m           the same beyond the wall Y = B
 7    end_far_m           how far the view's forward reach goes beyond the wall X = L at row end
 8    end_near_m          the same beyond X = 0 (where return rows end and the first row starts)
 9    scan_far_rad        end-of-row scan at X = L: before turning towards the next row, first
                          turn this far the other way (the view sweeps the corner behind)
10    scan_near_rad       the same at X = 0
11    start_scan_rad      the plan starts turned this far from row 0's heading and turns onto it
                          (the view sweeps the start wall); > 0 turned towards the bed's inside,
                          < 0 towards the outer wall
12    end_scan_rad        the last row ends with a turn this far (same sign rule)
13    first_dir           row 0 drives +X (< 0.5) or −X (≥ 0.5); it lies at the wall Y = 0 (a
                          plan starting at Y = B is the 180° rotation of one of these two)
====  ==================  ==========================================================================

How a plan is built from it (:func:`build_plan`):

* the footprint band of a straight row is the footprint's lateral extent ``[w_lo, w_hi]`` in the
  robot frame (to the left of the heading); a row at ``Y_k`` heading +X covers
  ``Y_k + [w_lo, w_hi]``, heading −X ``Y_k − [w_hi, w_lo]`` — a yawed or offset camera makes the
  band asymmetric and it flips side with the heading;
* row 0 is placed so its band reaches ``side_*`` beyond its wall, the last row likewise at the
  other wall, and the rows between are evenly spaced; headings alternate;
* rows run between ``X_near = reach + end_near`` and ``X_far = L − reach − end_far`` (``reach``:
  the footprint's forward extent from the rotation centre), so return rows have the right length;
* between rows: the end-of-row scan, a 90° turn, the transition straight across, a 90° turn;
* the body (:class:`raptor.footprint.sweep.RobotBody`, 390 × 350 mm) stays inside the bed at
  every pose: every point where the robot turns keeps the circle of the body's half-diagonal
  (plus ``clearance_m``) inside the bed — positions are clipped to that, so coverage, not
  safety, pays for a design that wants to go further.

Objectives (both minimised): true missed area [m²] at ``resolution_m`` (with ``robust`` the
worst of the nominal plan and the two alternating ±``tracking_m`` row offsets, which together
open every gap between neighbouring rows and both walls once — for designs whose nominal
coverage reaches ``robust_from_fraction``), and path length [m] (the straights; in-place turns
have no length).

Public API: :func:`evaluate_plan_coverage` (any Plan, e.g. the paper's), :func:`build_plan`,
:func:`objectives`, :func:`tracking_robustness`, :func:`true_problem` (the pymoo problem),
:func:`optimise_true` → :class:`TrueFront` (``front.plan(i)`` turns a member into a Plan,
``front.select_max_coverage(max_path_m)`` picks one, ``front.design_json(i)`` names the
variables).
"""

from __future__ import annotations

import itertools
import math
import resource
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from raptor.errors import PlanError
from raptor.footprint.camera import CameraModel, Mount
from raptor.footprint.camera import footprint_robot as _footprint_robot
from raptor.footprint.coverage_raster import (
    BedGrid,
    CoverageResult,
    coverage_fraction_of_moves,
    coverage_of_moves,
)
from raptor.footprint.sweep import RobotBody, offset_rows, plan_moves, visible_pieces
from raptor.footprint.workers import WorkerPool
from raptor.plan import Plan, Pose2D, Rotate, Straight

VARIABLES = ("x_m", "y_m", "alpha_rad", "beta_rad", "n_rows", "side_lo_m", "side_hi_m",
             "end_far_m", "end_near_m", "scan_far_rad", "scan_near_rad", "start_scan_rad",
             "end_scan_rad", "first_dir")
PAPER_BOUNDS = ((-0.15, 0.15), (-0.10, 0.0), (0.0, 0.9547), (0.0, 0.687))


def evaluate_plan_coverage(plan: Plan, camera: CameraModel, design: Mount | Sequence[float],
                           resolution_m: float = 0.01, occlusion: bool = False,
                           body: RobotBody | None = None) -> CoverageResult:
    """True coverage of ``plan`` with the camera mounted as ``design`` (the paper's x, y, α, β).

    Continuous capture along every motion, seen through the body unless ``occlusion``."""
    grid = BedGrid(plan.bed_length_m, plan.bed_width_m, resolution_m)
    pieces = visible_pieces(camera, design, body or RobotBody(), occlusion)
    return coverage_of_moves(plan_moves(plan), pieces, grid, occlusion)


@dataclass(frozen=True)
class TrueConfig:
    """Everything a true-model evaluation depends on besides the design vector."""

    length_m: float = 4.0
    width_m: float = 2.0
    camera: CameraModel = field(default_factory=CameraModel)
    body: RobotBody = field(default_factory=RobotBody)
    clearance_m: float = 0.03
    resolution_m: float = 0.01
    occlusion: bool = False
    robust: bool = True
    tracking_m: float = 0.02
    robust_from_fraction: float = 0.9
    mount_bounds: tuple[tuple[float, float], ...] = PAPER_BOUNDS
    max_rows: int = 0

    def __post_init__(self) -> None:
        checks = {
            "length_m": self.length_m > 0, "width_m": self.width_m > 0,
            "clearance_m": self.clearance_m >= 0, "resolution_m": self.resolution_m > 0,
            "tracking_m": self.tracking_m >= 0, "max_rows": self.max_rows >= 0,
            "robust_from_fraction": 0.0 <= self.robust_from_fraction <= 1.0,
            "mount_bounds": len(self.mount_bounds) == 4
            and all(lo <= hi for lo, hi in self.mount_bounds),
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"TrueConfig.{name}: out of range, got {getattr(self, name)!r}")

    @property
    def turn_radius_m(self) -> float:
        return self.body.half_diagonal_m + self.clearance_m


def bounds(cfg: TrueConfig) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the design vector (see :data:`VARIABLES`)."""
    max_rows = cfg.max_rows or max(2, math.ceil(cfg.width_m / 0.2))
    lo = [b[0] for b in cfg.mount_bounds] + [0.51, -0.05, -0.05, -0.40, -0.40,
                                             0.0, 0.0, -3.0, -3.0, 0.0]
    hi = [b[1] for b in cfg.mount_bounds] + [max_rows + 0.49, 0.10, 0.10, 0.10, 0.10,
                                             1.5, 1.5, 3.0, 3.0, 1.0]
    return np.array(lo, dtype=float), np.array(hi, dtype=float)


def _band(fp: np.ndarray) -> tuple[float, float, float]:
    """(w_lo, w_hi, reach): lateral extent of the footprint and its forward extent."""
    return float(fp[:, 1].min()), float(fp[:, 1].max()), float(fp[:, 0].max())


def _limit(angle: float) -> float:
    """A scan angle kept short of ±π, so that 'the shorter way round' is unambiguous."""
    return max(-math.pi + 0.05, min(math.pi - 0.05, angle))


def build_plan(design: Sequence[float], cfg: TrueConfig, meta: dict | None = None,
               row_offsets_m: Sequence[float] | None = None) -> Plan:
    """The zig-zag of a true-model design vector as plan motions (see the module docstring).

    ``row_offsets_m[k]`` drives row k that far to the left of its line (the tracking-error
    model of :func:`raptor.footprint.sweep.offset_rows`, built in directly for speed); such
    a plan is for measuring coverage only — its body clearance is not guaranteed."""
    v = np.asarray(design, dtype=float)
    mount = Mount.of([float(t) for t in v[:4]])
    n = max(1, round(float(v[4])))
    side_lo, side_hi, end_far, end_near = (float(t) for t in v[5:9])
    scan_far, scan_near, start_scan, end_scan = (float(t) for t in v[9:13])
    dir0 = -1.0 if v[13] >= 0.5 else 1.0
    L, B, r = cfg.length_m, cfg.width_m, cfg.turn_radius_m
    if min(L, B) < 2 * r:
        raise PlanError(
            f"bed: {L} x {B} m is too small for the robot to turn in place inside it "
            f"(needs at least {2 * r:.3f} m each way for a {cfg.body.length_m} x "
            f"{cfg.body.width_m} m body)")
    fp = _footprint_robot(cfg.camera, mount)
    if len(fp) == 0:
        w_lo, w_hi, reach = 0.0, 0.0, 0.0
    else:
        w_lo, w_hi, reach = _band(fp)

    def clip(val: float, lo: float, hi: float) -> float:
        return min(max(val, lo), hi) if lo <= hi else 0.5 * (lo + hi)

    dirs = [dir0 * (1 if k % 2 == 0 else -1) for k in range(n)]

    def band_low(d: float) -> float:     # bed-Y offset of the band's low edge from the row
        return w_lo if d > 0 else -w_hi

    # the bands tile [−side_lo, B + side_hi] with equal overlaps from Y = 0 upwards; each
    # row's line follows from its band (asymmetric bands make the spacing alternate)
    width = w_hi - w_lo
    span = B + side_lo + side_hi
    step = (span - width) / (n - 1) if n > 1 else 0.0
    ys = []
    for k, d in enumerate(dirs):
        low = -side_lo + k * step if n > 1 else 0.5 * (B - width)
        ys.append(clip(low - band_low(d), r, B - r))
    if row_offsets_m is not None:
        ys = [y + d * float(o) for y, d, o in zip(ys, dirs, row_offsets_m, strict=False)]
    x_near = clip(reach + end_near, r, L - r)
    x_far = clip(L - reach - end_far, r, L - r)
    x_far = max(x_far, x_near)

    motions: list[Straight | Rotate] = []
    h0 = 0.0 if dir0 > 0 else math.pi
    x = x_start = x_near if dir0 > 0 else x_far
    start_yaw = h0 + dir0 * _limit(start_scan)  # > 0: turned towards +Y, the bed's inside
    if abs(start_scan) > 1e-6:
        motions.append(Rotate((x, ys[0]), h0))
    for k in range(n):
        d = dirs[k]
        h = 0.0 if d > 0 else math.pi
        x_end = x_far if d > 0 else x_near
        if abs(x_end - x) > 1e-9:
            motions.append(Straight((x, ys[k]), (x_end, ys[k]), k))
        x = x_end
        if k + 1 < n:
            up = 1.0 if ys[k + 1] > ys[k] else -1.0
            h_t = up * math.pi / 2
            turn = 1.0 if math.sin(h_t - h) > 0 else -1.0   # +1: counter-clockwise
            scan = scan_far if d > 0 else scan_near
            if scan > 1e-6:
                motions.append(Rotate((x, ys[k]), h - turn * scan))
            motions.append(Rotate((x, ys[k]), h_t))
            if abs(ys[k + 1] - ys[k]) > 1e-9:
                motions.append(Straight((x, ys[k]), (x, ys[k + 1]), None))
            h_next = 0.0 if dirs[k + 1] > 0 else math.pi
            motions.append(Rotate((x, ys[k + 1]), h_next))
        elif abs(end_scan) > 1e-6:
            inside = -1.0 if n > 1 else 1.0         # the last row's inside is −Y
            motions.append(Rotate((x, ys[k]), h + inside * d * _limit(end_scan)))
    if not motions:
        motions.append(Rotate((x, ys[0]), h0))
    plan = Plan(L, B, Pose2D(x_start, ys[0], start_yaw), tuple(motions), dict(meta or {}))
    plan.meta.setdefault("zigzag", {
        "n_rows": n, "row_length_m": x_far - x_near,
        "transition_length_m": abs(ys[1] - ys[0]) if n > 1 else 0.0,
        "transition_lengths_m": [abs(b - a) for a, b in itertools.pairwise(ys)],
        # in-place turns cost no path length but take time: say how much turning the plan has
        "rotation_total_rad": sum(abs(m.delta_rad) for m in plan_moves(plan))})
    return plan


def _coverage(plan: Plan, pieces: Sequence[np.ndarray], cfg: TrueConfig) -> float:
    grid = BedGrid(cfg.length_m, cfg.width_m, cfg.resolution_m)
    return coverage_fraction_of_moves(plan_moves(plan), pieces, grid)


def objectives(design: Sequence[float], cfg: TrueConfig) -> tuple[float, float]:
    """(true missed area m², path length m) of one design vector.

    With ``cfg.robust`` the area is the worst of the nominal plan and the two alternating
    ±tracking offsets — for designs whose nominal coverage reaches ``robust_from_fraction``;
    below that (most of a population, far from any useful plan) the nominal area is kept, which
    saves ~40 % of the work and never makes such a design look better than it is nominally."""
    plan = build_plan(design, cfg)
    bed = cfg.length_m * cfg.width_m
    pieces = visible_pieces(cfg.camera, design[:4], cfg.body, cfg.occlusion)
    cov = _coverage(plan, pieces, cfg)
    if cfg.robust and plan.n_rows > 0 and cov >= cfg.robust_from_fraction:
        n = plan.n_rows
        for s in (0, 1):
            off = [cfg.tracking_m * (1 if (k + s) % 2 else -1) for k in range(n)]
            cov = min(cov, _coverage(build_plan(design, cfg, row_offsets_m=off), pieces, cfg))
    return bed * (1.0 - cov), plan.path_length_m


@dataclass(frozen=True)
class Robustness:
    """Coverage of a plan when each row is driven off its line (uniform in ±tracking_m)."""

    nominal: float
    mean: float
    min: float
    p05: float
    draws: int
    tracking_m: float
    share_above_99: float

    def to_json(self) -> dict:
        return {"nominal_fraction": self.nominal, "mean_fraction": self.mean,
                "min_fraction": self.min, "p05_fraction": self.p05, "draws": self.draws,
                "tracking_m": self.tracking_m, "share_at_least_99pct": self.share_above_99}


def tracking_robustness(plan: Plan, camera: CameraModel, design: Sequence[float], *,
                        tracking_m: float = 0.02, draws: int = 200, seed: int = 0,
                        resolution_m: float = 0.01, occlusion: bool = False,
                        body: RobotBody | None = None) -> Robustness:
    """Coverage when every row is driven a random offset, uniform in ±``tracking_m``, off its
    line (each draw offsets all rows independently; transitions stretch to meet them)."""
    rng = np.random.default_rng(seed)
    body = body or RobotBody()
    grid = BedGrid(plan.bed_length_m, plan.bed_width_m, resolution_m)
    pieces = visible_pieces(camera, design[:4], body, occlusion)
    rows = sorted({m.row for m in plan.motions if isinstance(m, Straight) and m.row is not None})
    nominal = coverage_fraction_of_moves(plan_moves(plan), pieces, grid)
    covs = []
    for _ in range(draws):
        off = dict(zip(rows, rng.uniform(-tracking_m, tracking_m, len(rows)), strict=True))
        p = offset_rows(plan, off)
        covs.append(coverage_fraction_of_moves(plan_moves(p), pieces, grid))
    c = np.asarray(covs)
    return Robustness(nominal, float(c.mean()), float(c.min()), float(np.quantile(c, 0.05)),
                      draws, tracking_m, float((c >= 0.99).mean()))


def _eval_chunk(args: tuple[np.ndarray, TrueConfig]) -> np.ndarray:
    designs, cfg = args
    return np.array([objectives(d, cfg) for d in designs])


def _pool(workers: int) -> WorkerPool:
    """The pool that evaluates design batches with :func:`_eval_chunk` (local processes, or
    Dask inside :func:`raptor.footprint.workers.evaluation`)."""
    return WorkerPool(workers, _eval_chunk)


def true_problem(cfg: TrueConfig, workers: int = 1):
    """The pymoo problem of ``cfg`` evaluating on ``workers`` processes; call ``.close()``
    on its ``pool`` when done."""
    return _problem_class()(cfg, _pool(workers))


def _problem_class():
    from pymoo.core.problem import Problem

    class TrueProblem(Problem):
        """pymoo problem: minimise (true missed area m², path length m) over the design
        vector of :data:`VARIABLES`, the population evaluated on ``workers`` processes."""

        def __init__(self, cfg: TrueConfig, pool: WorkerPool) -> None:
            lo, hi = bounds(cfg)
            super().__init__(n_var=len(VARIABLES), n_obj=2, xl=lo, xu=hi)
            self.cfg, self.pool = cfg, pool

        def _evaluate(self, x, out, *args, **kwargs):
            out["F"] = self.pool.evaluate(np.asarray(x), self.cfg)

    return TrueProblem


def seed_designs(cfg: TrueConfig) -> np.ndarray:
    """Hand-made starting designs mixed into the random initial population: the widest view
    (β at its bound, yawed so the trapezoid's diagonal spans the band, or straight), the camera
    at either side, 4–5 rows, both directions, row ends short of the walls by 0–0.25 m with
    end-of-row scans, start and end scans either way."""
    lo, hi = bounds(cfg)
    rows = []
    beta = cfg.mount_bounds[3][1]
    rng = np.random.default_rng(12345)
    for x in (cfg.mount_bounds[0][0], cfg.mount_bounds[0][1]):
        for alpha in (0.0, 0.85):
            for d in (0.0, 1.0):
                for end in (0.0, -0.25):
                    n = 5 if alpha == 0.0 else 4
                    scan = rng.uniform(0.3, 1.3, 2)
                    start, stop = rng.choice([-2.7, 2.7], 2)
                    rows.append([x, cfg.mount_bounds[1][0], alpha, beta, n, 0.02, 0.02,
                                 end, end, scan[0], scan[1], start, stop, d])
    return np.clip(np.array(rows), lo, hi)


@dataclass
class TrueFront:
    """The non-dominated designs of a true-model run and what they score."""

    designs: np.ndarray            # (N, len(VARIABLES))
    objectives: np.ndarray         # (N, 2): area missed m², path m
    cfg: TrueConfig
    wall_s: float
    evaluations: int
    cpu_s: float = float("nan")

    def plan(self, i: int, meta: dict | None = None) -> Plan:
        return build_plan(self.designs[i], self.cfg, meta)

    def coverage_fraction(self) -> np.ndarray:
        bed = self.cfg.length_m * self.cfg.width_m
        return 1.0 - self.objectives[:, 0] / bed

    def select_max_coverage(self, max_path_m: float | None = None) -> int:
        """Index of the highest (worst-case when robust) coverage with path ≤ max_path_m."""
        path = self.objectives[:, 1]
        ok = np.ones(len(path), bool) if max_path_m is None else path <= max_path_m + 1e-9
        if not ok.any():
            raise ValueError(f"no front member has a path <= {max_path_m} m "
                             f"(shortest {path.min():.3f} m)")
        idx = np.nonzero(ok)[0]
        return int(idx[np.argmin(self.objectives[idx, 0])])

    def design_json(self, i: int) -> dict:
        return {k: float(v) for k, v in zip(VARIABLES, self.designs[i], strict=True)}


def optimise_true(cfg: TrueConfig | None = None, *, pop: int = 100, gens: int = 50,
                  seed: int = 1, workers: int = 2,
                  progress: Callable[[int, int], None] | None = None) -> TrueFront:
    """NSGA-II on the true model. Same seed → same front. ``progress(gen, gens)`` after each
    generation. The front's objectives are those of ``cfg`` (resolution, robust)."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.callback import Callback
    from pymoo.optimize import minimize

    cfg = cfg or TrueConfig()
    build_plan(seed_designs(cfg)[0], cfg)          # a bed the robot cannot use fails here
    t0 = time.perf_counter()
    cpu0 = _cpu_s()
    pool = _pool(workers)
    try:
        problem = _problem_class()(cfg, pool)
        rng = np.random.default_rng(seed)
        lo, hi = bounds(cfg)
        seeds = seed_designs(cfg)[:max(0, pop // 4)]
        init = np.vstack([seeds, lo + rng.random((pop - len(seeds), len(lo))) * (hi - lo)])

        class _Progress(Callback):
            def notify(self, algorithm):
                if progress is not None:
                    progress(algorithm.n_gen, gens)

        res = minimize(problem, NSGA2(pop_size=pop, sampling=init, eliminate_duplicates=True),
                       ("n_gen", gens), seed=seed, callback=_Progress(), verbose=False)
        n_eval = int(res.algorithm.evaluator.n_eval)
    finally:
        pool.close()
    X = np.atleast_2d(res.X)
    F = np.atleast_2d(res.F)
    order = np.argsort(F[:, 1])
    return TrueFront(X[order], F[order], cfg, time.perf_counter() - t0, n_eval,
                     _cpu_s() - cpu0)


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (the pool's workers): on a
    shared machine this, not the wall time, is what a run costs."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime
