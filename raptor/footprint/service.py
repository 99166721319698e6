"""One planning entry point: a JSON-able request in, the plan document out.

``raptor plan`` and the Zenoh planner service both call :func:`plan_request`, so a plan made on
the command line and one made over the network are the same computation.

Request fields (all optional; defaults in brackets):

* ``bed`` {``length_m``, ``width_m``} [4 × 2], each in (0, 100] m — or ``bed_file``: a
  ``raptor.bed/1`` document (validated by :func:`raptor.bed.bed_from_json`; not with ``bed``).
  ``bed`` is the shorthand for :func:`raptor.bed.rectangle`: the ceiling planner plans it as
  exactly that bed file (same motions; the plan carries the rectangle as its bed)
* ``camera`` {``height_m`` (0, 10] [0.2251], ``fov_rad`` (0, π) [0.92412]}
* ``bounds`` {``x_m``, ``y_m``, ``alpha_rad``, ``beta_rad``: [min, max]} [eq. 18 of the paper]
* ``robot`` {``length_m``, ``width_m``} [0.39 × 0.35], each in (0, 10] m
* ``model`` ``ceiling`` | ``paper`` | ``true`` [ceiling]: ``ceiling`` is the planner of every
  bed (:func:`raptor.footprint.ceiling.plan_bed`); ``paper`` (the paper's closed form) and
  ``true`` (the older single-cell true-coverage zig-zag of :mod:`raptor.footprint.true_model`)
  are comparisons that plan an empty rectangle only; ``rows`` ``floor`` | ``round`` [floor]
  (paper model)
* ``design`` {``x_m``, ``y_m``, ``alpha_rad``, ``beta_rad``} or [x, y, α, β]: evaluate this one
  design instead of optimising; it must lie within ``bounds``
* ``algorithm`` ``nsga2`` | ``moead`` [nsga2] (ceiling and true: nsga2 only); ``pop`` ≥ 1
  [ceiling: by the bed's area, :func:`raptor.footprint.ceiling.default_budget`; else 100];
  ``gens`` ≥ 1 [ceiling: by its area; else 50]; ``seed`` ≥ 0 [1]; ``workers`` ≥ 1 processes
  evaluating each generation [min(2, CPUs)] (the closed form runs in-process); ``dask`` a
  scheduler address: evaluate on that cluster instead; ``refine`` ≥ 0 [0] evaluations of
  the ceiling planner's local search after NSGA-II (:mod:`raptor.footprint.refine`; refused
  with the other models)
* ``select`` ``quickest`` | ``knee`` | ``min-area`` | ``min-path`` | ``max-coverage`` [paper
  model: knee; ceiling and true: quickest — the quickest plan within ``coverage_margin`` (a
  share of the target [ceiling: 0.005, and never below 99.5 % when the best reaches it; true:
  0.001]) of the best coverage found]; ``max_path_m``,
  ``max_time_s``, ``max_energy_wh`` > 0 or null: only plans within every given limit are
  selectable (time and energy predicted by :mod:`raptor.energy`)
* ``robot_config`` {``limits``: {fields of :class:`raptor.energy.MotionLimits`}, ``energy``:
  {fields of :class:`raptor.energy_model.EnergyModel`}} [the defaults]: the robot the time and
  energy predictions are for (:mod:`raptor.footprint.robot_config`; ``raptor plan
  --robot-config FILE`` builds it from a ``raptor.toml`` or a ``raptor energy fit`` table)
* ``evaluate`` bool [false]: add ``true_coverage`` of the selected plan

The answer is a ``raptor.plan/1`` document (:mod:`raptor.plan`) with the fields described in
``docs/planner.md``. Bad requests raise :class:`~raptor.errors.UsageError` whose ``option`` is the
request key (``bed``, ``camera.fov_rad``, ``bounds.x_m``, ``pop`` …) so the CLI can name its
own option; requests that cannot be planned raise :class:`~raptor.errors.PlanError`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from raptor.energy import MotionLimits
from raptor.energy_model import EnergyModel
from raptor.errors import PlanError, UsageError
from raptor.footprint import paper_model
from raptor.footprint.optimise import DEFAULT_COVERAGE_MARGIN, Limits

if TYPE_CHECKING:
    import numpy as np

    from raptor.bed import Bed
    from raptor.plan import Plan

MODELS = ("ceiling", "paper", "true")
DEFAULT_MODEL = "ceiling"
ALGORITHMS = ("nsga2", "moead")
RULES = ("knee", "min-area", "min-path", "max-coverage", "quickest")
DEFAULT_RULE = {"ceiling": "quickest", "paper": "knee", "true": "quickest"}
DEFAULT_ROBOT_M = (0.39, 0.35)
MAX_POP = 100_000
#: (pop, gens) unless the request says; a ceiling's default grows smaller with its area
#: (:func:`raptor.footprint.ceiling.default_budget`)
DEFAULT_BUDGET = (100, 50)
MAX_GENS = 100_000
#: evaluations of the ceiling planner's local refinement a request may ask for
MAX_REFINE = 100_000


@dataclass(frozen=True)
class PlanRequest:
    """A validated request (see the module docstring for the fields and their ranges)."""

    length_m: float
    width_m: float
    camera: paper_model.Camera
    bounds: dict[str, tuple[float, float]]
    robot_length_m: float
    robot_width_m: float
    model: str
    rows: str
    design: tuple[float, float, float, float] | None
    algorithm: str
    pop: int
    gens: int
    seed: int
    workers: int | None
    select: str
    max_path_m: float | None
    evaluate: bool
    max_time_s: float | None = None
    max_energy_wh: float | None = None
    coverage_margin: float | None = None
    dask: str | None = None
    bed_file: Bed | None = None
    #: the robot the predictions are for (``robot_config``; :mod:`raptor.footprint.robot_config`)
    motion_limits: MotionLimits = field(default_factory=MotionLimits)
    energy_model: EnergyModel = field(default_factory=EnergyModel)
    robot_config_given: bool = False
    #: evaluations of the ceiling planner's local refinement after NSGA-II (0: none)
    refine_evals: int = 0

    @property
    def limits(self) -> Limits:
        return Limits(self.max_path_m, self.max_time_s, self.max_energy_wh)


def _number(value: Any, key: str, low: float, high: float, *, open_low: bool = True,
            open_high: bool = False, unit: str = "") -> float:
    lo_b, hi_b = "(" if open_low else "[", ")" if open_high else "]"
    allowed = f"must be a number in {lo_b}{low:g}, {high:g}{hi_b}{unit}"
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise UsageError(key, f"{allowed}, got {value!r}")
    v = float(value)
    if (v <= low if open_low else v < low) or (v >= high if open_high else v > high):
        raise UsageError(key, f"{allowed}, got {value!r}")
    return v


def _integer(value: Any, key: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise UsageError(key, f"must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def _choice(value: Any, key: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise UsageError(key, f"must be one of {', '.join(choices)}, got {value!r}")
    return str(value)


def _object(request: dict, key: str) -> dict:
    value = request.get(key) or {}
    if not isinstance(value, dict):
        raise UsageError(key, f"must be an object, got {value!r}")
    return value


def parse_request(request: Any) -> PlanRequest:
    """Validate a request dict; every error names the key and the allowed range."""
    if not isinstance(request, dict):
        raise UsageError("request", "must be a JSON object")
    known = {"bed", "camera", "bounds", "robot", "model", "rows", "design", "algorithm", "pop",
             "gens", "seed", "workers", "select", "max_path_m", "evaluate", "max_time_s",
             "max_energy_wh", "coverage_margin", "dask", "bed_file", "robot_config", "refine"}
    unknown = sorted(set(request) - known)
    if unknown:
        raise UsageError(unknown[0], f"unknown field; allowed: {', '.join(sorted(known))}")
    from raptor.footprint.robot_config import parse_robot_config
    motion_limits, energy_model = parse_robot_config(request.get("robot_config"))
    bed_file = _bed_file(request)
    bed = _object(request, "bed")
    if bed_file is not None:
        _, _, x1, y1 = bed_file.bounds
        bed = {"length_m": x1, "width_m": y1}
    length_m = _number(bed.get("length_m", 4.0), "bed", 0, 100, unit=" m (length)")
    width_m = _number(bed.get("width_m", 2.0), "bed", 0, 100, unit=" m (width)")
    cam = _object(request, "camera")
    camera = paper_model.Camera(
        _number(cam.get("height_m", paper_model.DEFAULT_CAMERA_HEIGHT_M), "camera.height_m",
                0, 10, unit=" m"),
        _number(cam.get("fov_rad", paper_model.DEFAULT_FOV_RAD), "camera.fov_rad", 0, math.pi,
                open_high=True, unit=" rad"))
    given = _object(request, "bounds")
    bad = sorted(set(given) - set(paper_model.DESIGN_KEYS))
    if bad:
        raise UsageError(f"bounds.{bad[0]}",
                         f"unknown bound; allowed: {', '.join(paper_model.DESIGN_KEYS)}")
    bounds: dict[str, tuple[float, float]] = {}
    for k in paper_model.DESIGN_KEYS:
        pair = given.get(k, paper_model.DEFAULT_BOUNDS[k])
        key = f"bounds.{k}"
        if not isinstance(pair, list | tuple) or len(pair) != 2:
            raise UsageError(key, f"must be [min, max], got {pair!r}")
        lo = _number(pair[0], key, -10, 10, open_low=False)
        hi = _number(pair[1], key, -10, 10, open_low=False)
        if lo > hi:
            raise UsageError(key, f"min must be <= max, got min {lo:g} > max {hi:g}")
        bounds[k] = (lo, hi)
    robot = _object(request, "robot")
    robot_l = _number(robot.get("length_m", DEFAULT_ROBOT_M[0]), "robot", 0, 10,
                      unit=" m (length)")
    robot_w = _number(robot.get("width_m", DEFAULT_ROBOT_M[1]), "robot", 0, 10, unit=" m (width)")
    design = request.get("design")
    if design is not None:
        if isinstance(design, dict):
            missing = [k for k in paper_model.DESIGN_KEYS if k not in design]
            if missing:
                raise UsageError("design", f"missing {', '.join(missing)}")
            design = [design[k] for k in paper_model.DESIGN_KEYS]
        if not isinstance(design, list | tuple) or len(design) != 4:
            raise UsageError("design", f"must be x,y,alpha,beta (4 numbers), got {design!r}")
        values = []
        for k, v in zip(paper_model.DESIGN_KEYS, design, strict=True):
            lo, hi = bounds[k]
            values.append(_number(v, "design", lo, hi, open_low=False,
                                  unit=f" for {k} (its bounds)"))
        design = tuple(values)
    max_path = request.get("max_path_m")
    if max_path is not None:
        max_path = _number(max_path, "max_path_m", 0, 10_000, unit=" m")
    max_time = request.get("max_time_s")
    if max_time is not None:
        max_time = _number(max_time, "max_time_s", 0, 1e6, unit=" s")
    max_energy = request.get("max_energy_wh")
    if max_energy is not None:
        max_energy = _number(max_energy, "max_energy_wh", 0, 1e5, unit=" Wh")
    margin = request.get("coverage_margin")
    if margin is not None:
        margin = _number(margin, "coverage_margin", 0, 1, open_low=False,
                         unit=" (a share of the target area)")
    dask = request.get("dask")
    if dask is not None and (not isinstance(dask, str) or not dask.strip()):
        raise UsageError("dask", f"must be a scheduler address such as "
                         f"tcp://127.0.0.1:8786, got {dask!r}")
    model = _choice(request.get("model", DEFAULT_MODEL), "model", MODELS)
    budget = DEFAULT_BUDGET
    if model == "ceiling":
        if bed_file is None:
            bed_file = _rectangle(length_m, width_m)
        from raptor.footprint.ceiling import default_budget
        budget = default_budget(bed_file)
    evaluate = request.get("evaluate", False)
    if not isinstance(evaluate, bool):
        raise UsageError("evaluate", f"must be true or false, got {evaluate!r}")
    refine_evals = _integer(request.get("refine", 0), "refine", 0, MAX_REFINE)
    if refine_evals and model != "ceiling":
        raise UsageError("refine", f"only the ceiling planner (the default model) has a local "
                         f"refinement; the {model} model has none")
    return PlanRequest(
        length_m, width_m, camera, bounds, robot_l, robot_w,
        model,
        _choice(request.get("rows", "floor"), "rows", paper_model.ROW_RULES),
        design,
        _choice(request.get("algorithm", "nsga2"), "algorithm", ALGORITHMS),
        _integer(request.get("pop", budget[0]), "pop", 1, MAX_POP),
        _integer(request.get("gens", budget[1]), "gens", 1, MAX_GENS),
        _integer(request.get("seed", 1), "seed", 0, 2**32 - 1),
        None if request.get("workers") is None else _integer(request["workers"], "workers",
                                                             1, 64),
        _choice(request.get("select") or DEFAULT_RULE[model], "select", RULES),
        max_path, evaluate, max_time, max_energy, margin, dask, bed_file, motion_limits,
        energy_model, request.get("robot_config") is not None, refine_evals)


def selection_json(req: PlanRequest, chosen: int,
                   default_margin: float = DEFAULT_COVERAGE_MARGIN) -> dict[str, Any]:
    out: dict[str, Any] = {"rule": req.select, "max_path_m": req.max_path_m,
                           "max_time_s": req.max_time_s, "max_energy_wh": req.max_energy_wh,
                           "index": chosen}
    if req.select == "quickest":
        out["coverage_margin"] = margin_of(req, default_margin)
    return out


def margin_of(req: PlanRequest, default: float = DEFAULT_COVERAGE_MARGIN) -> float:
    return default if req.coverage_margin is None else req.coverage_margin


def _bed_file(request: dict) -> Bed | None:
    """The request's ``bed_file`` (a ``raptor.bed/1`` document), validated by
    :func:`raptor.bed.bed_from_json`; its errors name the feature. Not with ``bed``."""
    doc = request.get("bed_file")
    if doc is None:
        return None
    if request.get("bed") is not None:
        raise UsageError("bed_file", "give bed (L x B) or bed_file, not both")
    from raptor.bed import BedError, bed_from_json
    try:
        return bed_from_json(doc, "bed_file")
    except BedError as exc:
        raise UsageError("bed_file", str(exc).removeprefix("bed_file: ")) from None


def _rectangle(length_m: float, width_m: float) -> Bed:
    """``bed``'s L × B as the bed file it stands for (:func:`raptor.bed.rectangle`)."""
    from raptor.bed import BedError, rectangle
    try:
        return rectangle(length_m, width_m)
    except BedError as exc:
        raise UsageError("bed", str(exc).split(": ", 1)[1]) from None


def is_plain_rectangle(bed: Bed) -> bool:
    """An empty axis-aligned rectangle with a corner at the origin: what ``--bed LxB`` means."""
    from shapely.geometry import box

    x0, y0, x1, y1 = bed.bounds
    return (not bed.features and not bed.outline.interiors and abs(x0) < 1e-9
            and abs(y0) < 1e-9 and bed.outline.symmetric_difference(box(0, 0, x1, y1)).area
            < 1e-9)


def design_json(x) -> dict[str, float]:
    return {k: float(v) for k, v in zip(paper_model.DESIGN_KEYS, x, strict=False)}


def objectives_json(f) -> dict[str, float]:
    return {"area_missed_m2": float(f[0]), "path_length_m": float(f[1])}


def hv_reference(length_m: float, width_m: float) -> tuple[float, float]:
    """The hypervolume reference point: a quarter of the bed missed, 2.5 m of path per m²."""
    return 0.25 * length_m * width_m, 2.5 * length_m * width_m


Report = Callable[[dict[str, float]], None]


class BestSoFar:
    """Observer of every evaluated objective matrix (columns: area missed m², path m, …): keeps
    the highest coverage seen, with the path of that design, and hands it to ``report``."""

    def __init__(self, target_area_m2: float, report: Report) -> None:
        self.target_area_m2, self.report = target_area_m2, report
        self.best: tuple[float, float] | None = None

    def __call__(self, F) -> None:
        import numpy as np

        F = np.asarray(F, dtype=float)
        if not len(F):
            return
        i = int(np.lexsort((F[:, 1], F[:, 0]))[0])
        cand = (float(F[i, 0]), float(F[i, 1]))
        if self.best is None or cand < self.best:
            self.best = cand
            self.report({"coverage_fraction": 1.0 - cand[0] / self.target_area_m2,
                         "path_length_m": cand[1]})


def plan_request(request: dict, progress: Callable[[float], None] | None = None,
                 report: Report | None = None) -> dict:
    """Plan from a request dict (module docstring) and return the plan document.

    ``progress(fraction)`` after every generation; ``report(best)`` whenever the best coverage
    found so far improves (``coverage_fraction``, ``path_length_m``)."""
    req = parse_request(request)
    if req.model == "ceiling":
        return _plan_ceiling(req, progress, report)
    if req.bed_file is not None and not is_plain_rectangle(req.bed_file):
        what = ("the paper model" if req.model == "paper"
                else "the single-cell true-model zig-zag")
        raise UsageError("model", f"{what} plans an empty rectangle only; bed "
                         f"{req.bed_file.name!r} has features or another outline: drop "
                         "--model (the ceiling planner, the default)")
    if req.model == "true":
        return _plan_true(req, progress, report)
    return _plan_paper(req, progress)


#: the robot's body stays this far from the walls at the start of the paper's zig-zag
START_CLEARANCE_M = 0.03


def paper_start_x_m(req: PlanRequest) -> float:
    """Row 0 of the paper's zig-zag starts with the robot's back this far from the wall."""
    return req.robot_length_m / 2.0 + START_CLEARANCE_M


def paper_turn_radius_m(req: PlanRequest) -> float:
    """How far every in-place turn of the paper's zig-zag stays from the walls."""
    return math.hypot(req.robot_length_m, req.robot_width_m) / 2.0 + START_CLEARANCE_M


def _common_meta(req: PlanRequest) -> dict[str, Any]:
    return {
        "model": req.model,
        "camera": {"height_m": req.camera.height_m, "fov_rad": req.camera.fov_rad},
        "robot": {"length_m": req.robot_length_m, "width_m": req.robot_width_m},
        "bounds": {k: list(v) for k, v in req.bounds.items()},
    }


def _plan_paper(req: PlanRequest, progress: Callable[[float], None] | None) -> dict:
    import numpy as np

    from raptor.footprint import optimise, zigzag_paper

    if req.dask is not None:
        raise UsageError("dask", "the paper model's closed form evaluates a population in one "
                         "numpy call in-process; Dask is for the ceiling planner and --model true")

    t0 = time.perf_counter()
    meta = _common_meta(req)
    meta["rows_rule"] = req.rows
    if req.design is not None:
        X = np.array([req.design])
        F = paper_model.objectives(X, length_m=req.length_m, width_m=req.width_m,
                                   camera=req.camera, rows=req.rows)
        chosen = 0
        times, energies = predictions([_paper_plan(X[0], req)], req)
        meta["algorithm"] = None
        meta["selection"] = {"rule": "given"}
        if progress is not None:
            progress(1.0)
    else:
        problem = optimise.PaperProblem(length_m=req.length_m, width_m=req.width_m,
                                        camera=req.camera, bounds=req.bounds, rows=req.rows)
        res = optimise.optimise(problem, algorithm=req.algorithm, pop=req.pop, gens=req.gens,
                                seed=req.seed, progress=progress)
        X, F = res.X, res.F
        times, energies = predictions([_paper_plan(x, req) for x in X], req)
        if req.select == "max-coverage":
            chosen = _max_true_coverage(X, F, req)
        else:
            chosen = optimise.select(F, req.select, limits=req.limits, time_s=times,
                                     energy_wh=energies,
                                     target_area_m2=req.length_m * req.width_m,
                                     coverage_margin=margin_of(req))
        ref = hv_reference(req.length_m, req.width_m)
        meta["algorithm"] = {"name": req.algorithm, "pop": req.pop, "gens": req.gens,
                             "seed": req.seed, "n_eval": res.n_eval, "wall_s": res.wall_s,
                             "hypervolume": optimise.hypervolume(F, ref),
                             "hv_reference": {"area_missed_m2": ref[0],
                                              "path_length_m": ref[1]}}
        meta["selection"] = selection_json(req, chosen)
        if req.select == "max-coverage":
            meta["selection"]["note"] = ("paper model: the front member whose zig-zag has the "
                                         "highest true coverage (1 cm raster)")
    design = _mount4(X[chosen])
    z = zigzag_paper.figures(design, length_m=req.length_m, width_m=req.width_m,
                             camera=req.camera, rows=req.rows)
    plan = paper_plan(design, req)
    meta["design"] = design_json(design)
    meta["objectives"] = objectives_json(F[chosen])
    meta["zigzag"] = {**z.to_json(), "l_m": z.l_m, "b_m": z.b_m, "reach_m": z.reach_m,
                      "driven_path_length_m": plan.path_length_m}
    meta["front"] = [{"design": design_json(x), "objectives": objectives_json(f),
                      "predicted": predicted_json(t, e)}
                     for x, f, t, e in zip(X, F, times, energies, strict=True)]
    meta["predicted"] = prediction_json(plan, req)
    if req.evaluate:
        meta["true_coverage"] = true_coverage(plan, design, req)
    meta["wall_s"] = time.perf_counter() - t0
    out = _with_bed(plan, req).to_json()
    out.update({k: v for k, v in meta.items() if k not in out})
    return _ordered(out)


def _mount4(x) -> tuple[float, float, float, float]:
    return float(x[0]), float(x[1]), float(x[2]), float(x[3])


def paper_plan(x, req: PlanRequest) -> Plan:
    """The paper's zig-zag for design ``x`` as the robot drives it (what ``raptor plan --model
    paper`` writes and evaluates): the body inside the bed, row 0 starting
    :func:`paper_start_x_m` from the wall, every turn :func:`paper_turn_radius_m` from the
    walls. PlanError when it does not fit the bed."""
    from raptor.footprint import zigzag_paper
    return zigzag_paper.build_plan(_mount4(x), length_m=req.length_m, width_m=req.width_m,
                                   camera=req.camera, rows=req.rows,
                                   start_x_m=paper_start_x_m(req),
                                   turn_radius_m=paper_turn_radius_m(req))


def _paper_plan(x, req: PlanRequest) -> Plan | None:
    """A paper-model front member's driven zig-zag, or None when it does not fit the bed."""
    try:
        return paper_plan(x, req)
    except PlanError:
        return None


def predictions(plans: Sequence[Plan | None], req: PlanRequest | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Mission time (s) and energy (Wh) of each plan (inf for None), from :mod:`raptor.energy`
    with the request's robot (``robot_config``; default: the runtime's default motion limits,
    ``systemd/raptor.toml``, and energy model)."""
    import numpy as np

    from raptor import energy

    lim, mod = (MotionLimits(), EnergyModel()) if req is None else \
        (req.motion_limits, req.energy_model)
    t, e = np.full(len(plans), np.inf), np.full(len(plans), np.inf)
    for i, plan in enumerate(plans):
        if plan is not None:
            p = energy.predict(plan, lim, mod)
            t[i], e[i] = p.time_s, p.energy_wh
    return t, e


def predicted_json(time_s: float, energy_wh: float) -> dict[str, float | None]:
    ok = math.isfinite(time_s)
    return {"time_s": float(time_s) if ok else None,
            "energy_wh": float(energy_wh) if ok else None}


def prediction_json(plan: Plan, req: PlanRequest | None = None) -> dict[str, Any]:
    """The selected plan's predicted mission: time, energy, and both per motion role, for the
    request's robot (see :func:`predictions`)."""
    from raptor import energy

    given = req is not None and req.robot_config_given
    lim, mod = (MotionLimits(), EnergyModel()) if req is None else \
        (req.motion_limits, req.energy_model)
    p = energy.predict(plan, lim, mod)
    return {"time_s": p.time_s, "energy_j": p.energy_j, "energy_wh": p.energy_wh,
            "turn_rad": p.turn_rad,
            "by_role": {role.value: {"time_s": t, "energy_j": e}
                        for role, (t, e) in p.by_role().items()},
            "basis": "raptor.energy.predict, the robot's motion limits and energy model "
                     "(robot_config)" if given else
                     "raptor.energy.predict, default motion limits (systemd/raptor.toml) and "
                     "energy model"}


def _with_bed(plan: Plan, req: PlanRequest) -> Plan:
    """The plan carrying the bed file it was made for (name, hash, document)."""
    import dataclasses

    from raptor.plan import BedRef

    if req.bed_file is None:
        return plan
    return dataclasses.replace(plan, bed_ref=BedRef.of(req.bed_file))


def _ordered(doc: dict) -> dict:
    first = ("schema", "bed", "start", "model", "design", "objectives", "predicted", "zigzag",
             "selection", "algorithm", "wall_s", "true_coverage", "camera", "robot", "bounds")
    keys = [k for k in first if k in doc] + [k for k in doc if k not in first]
    return {k: doc[k] for k in keys}



def _camera_model(req: PlanRequest):
    from raptor.footprint.camera import CameraModel
    return CameraModel(height_m=req.camera.height_m, fov_rad=req.camera.fov_rad)


def _body(req: PlanRequest):
    from raptor.footprint.sweep import RobotBody
    return RobotBody(length_m=req.robot_length_m, width_m=req.robot_width_m)


def _max_true_coverage(X, F, req: PlanRequest) -> int:
    """Paper model, ``max-coverage``: the front member (path ≤ max_path_m) whose driven zig-zag
    has the highest true coverage; members whose zig-zag does not fit the bed count as 0."""
    from raptor.footprint import true_model, zigzag_paper

    camera, best, best_cov = _camera_model(req), None, -1.0
    for i, (x, f) in enumerate(zip(X, F, strict=True)):
        if req.max_path_m is not None and f[1] > req.max_path_m:
            continue
        try:
            plan = zigzag_paper.build_plan(tuple(x), length_m=req.length_m, width_m=req.width_m,
                                           camera=req.camera, rows=req.rows,
                                           start_x_m=paper_start_x_m(req),
                                           turn_radius_m=paper_turn_radius_m(req))
        except PlanError:
            continue
        cov = true_model.evaluate_plan_coverage(plan, camera, tuple(x)).coverage_fraction
        if cov > best_cov:
            best, best_cov = i, cov
    if best is None:
        raise UsageError("max_path_m", f"no design on the front has a path <= "
                         f"{req.max_path_m} m and a zig-zag that fits the bed (the shortest "
                         f"is {F[:, 1].min():.3f} m)")
    return best


#: random row-offset draws for the tracking-error figure of ``true_coverage``
TRACKING_DRAWS = 100
TRACKING_M = 0.02


def true_coverage(plan, mount, req: PlanRequest) -> dict[str, Any]:
    """The true coverage of ``plan`` at 1 cm: continuous capture without occlusion, with the
    body's occlusion, and with every row driven a random ±2 cm off its line."""
    from raptor.footprint import true_model

    camera, body = _camera_model(req), _body(req)
    mount = tuple(mount)[:4]
    free = true_model.evaluate_plan_coverage(plan, camera, mount, body=body)
    occluded = true_model.evaluate_plan_coverage(plan, camera, mount, occlusion=True, body=body)
    robust = true_model.tracking_robustness(plan, camera, mount, tracking_m=TRACKING_M,
                                            draws=TRACKING_DRAWS, seed=req.seed, body=body)
    bed = req.length_m * req.width_m
    return {
        "coverage_fraction": free.coverage_fraction,
        "area_missed_m2": free.area_missed_m2,
        "resolution_m": free.resolution_m,
        "occlusion": False,
        "with_occlusion": {"coverage_fraction": occluded.coverage_fraction,
                           "area_missed_m2": occluded.area_missed_m2},
        "tracking_error": {**robust.to_json(),
                           "coverage_fraction": robust.mean,
                           "area_missed_m2": bed * (1.0 - robust.mean)},
    }


def _plan_true(req: PlanRequest, progress: Callable[[float], None] | None,
               report: Report | None) -> dict:
    import os

    import numpy as np

    from raptor.footprint import optimise, true_model
    from raptor.footprint.sweep import body_violations
    from raptor.footprint.workers import check_dask_address, evaluation

    if req.algorithm != "nsga2":
        raise UsageError("algorithm", "the true model is optimised with nsga2 only")
    if req.design is not None:
        raise UsageError("design", "evaluating one design is for the paper model; "
                         "use --model paper --design ... --evaluate for its true coverage")
    t0 = time.perf_counter()
    body = _body(req)
    cfg = true_model.TrueConfig(
        length_m=req.length_m, width_m=req.width_m, camera=_camera_model(req), body=body,
        mount_bounds=tuple(req.bounds[k] for k in paper_model.DESIGN_KEYS))
    turn_m = 2.0 * cfg.turn_radius_m
    if turn_m > min(req.length_m, req.width_m):
        raise UsageError("bed", f"must be at least {turn_m:.3f} m each way for the "
                         f"{req.robot_length_m:g} x {req.robot_width_m:g} m robot to turn in "
                         f"place, got {req.length_m:g} x {req.width_m:g} m")
    workers = req.workers or min(2, os.cpu_count() or 1)
    if req.dask is not None:
        check_dask_address(req.dask)
    on_gen = None if progress is None else (lambda gen, gens: progress(min(gen / gens, 1.0)))
    observer = None if report is None else BestSoFar(req.length_m * req.width_m, report)
    with evaluation(req.dask, observer):
        front = true_model.optimise_true(cfg, pop=req.pop, gens=req.gens, seed=req.seed,
                                         workers=workers, progress=on_gen)
    X, F = front.designs, front.objectives
    times, energies = predictions([front.plan(i) for i in range(len(X))], req)
    chosen = optimise.select(F, req.select, limits=req.limits, time_s=times, energy_wh=energies,
                             target_area_m2=req.length_m * req.width_m,
                             coverage_margin=margin_of(req))
    plan = front.plan(chosen)
    bad = body_violations(plan, body)
    if bad:
        raise PlanError(f"plan: the selected plan would put the robot outside the bed: {bad[0]}")
    bed = req.length_m * req.width_m
    ref = hv_reference(req.length_m, req.width_m)

    def objectives_of(f) -> dict[str, float]:
        return {**objectives_json(f), "coverage_fraction": 1.0 - float(f[0]) / bed}

    meta = _common_meta(req)
    meta["design"] = design_json(X[chosen][:4])
    meta["objectives"] = objectives_of(F[chosen])
    meta["objectives_basis"] = {
        "resolution_m": cfg.resolution_m, "robust": cfg.robust, "tracking_m": cfg.tracking_m,
        "note": "area missed: the worst of the nominal plan and the two alternating "
                "row offsets of +-tracking_m"}
    meta["zigzag"] = {**plan.meta.get("zigzag", {}), "search": front.design_json(chosen)}
    meta["front"] = [{"design": design_json(x[:4]), "zigzag": front.design_json(i),
                      "objectives": objectives_of(f),
                      "predicted": predicted_json(times[i], energies[i])}
                     for i, (x, f) in enumerate(zip(X, F, strict=True))]
    meta["predicted"] = prediction_json(plan, req)
    meta["selection"] = selection_json(req, chosen)
    meta["algorithm"] = {"name": "nsga2", "pop": req.pop, "gens": req.gens, "seed": req.seed,
                         "workers": workers, "n_eval": front.evaluations,
                         "wall_s": front.wall_s, "cpu_s": front.cpu_s,
                         "hypervolume": optimise.hypervolume(np.asarray(F), ref),
                         "hv_reference": {"area_missed_m2": ref[0], "path_length_m": ref[1]}}
    if req.evaluate:
        meta["true_coverage"] = true_coverage(plan, X[chosen][:4], req)
    meta["wall_s"] = time.perf_counter() - t0
    out = _with_bed(plan, req).to_json()
    out.update({k: v for k, v in meta.items()
                if k not in ("schema", "bed", "start", "motions", "bed_file")})
    return _ordered(out)


def _plan_ceiling(req: PlanRequest, progress: Callable[[float], None] | None,
                  report: Report | None) -> dict:
    """Any bed (a bed file, or ``bed``'s rectangle): the multi-cell ceiling planner
    (:func:`raptor.footprint.ceiling.plan_bed`), its front on (missed visible area, path, time,
    energy) selected by the request's rule and limits."""
    import os

    import shapely

    from raptor.footprint import ceiling, optimise
    from raptor.footprint.workers import check_dask_address, evaluation

    bed = req.bed_file
    assert bed is not None
    if req.algorithm != "nsga2":
        raise UsageError("algorithm", "the ceiling planner is optimised with nsga2 only")
    if req.design is not None:
        raise UsageError("design", "evaluating one design is for the paper model: add "
                                   "--model paper")
    workers = req.workers or min(2, os.cpu_count() or 1)
    if req.dask is not None:
        check_dask_address(req.dask)
    cfg = ceiling_config(req)

    def on_generation(p: ceiling.Progress) -> None:
        if report is not None:
            report({"coverage_fraction": p.best_coverage}
                   | ({"time_s": p.best_time_s} if math.isfinite(p.best_time_s) else {})
                   | ({} if p.refined is None else {"refined": p.refined,
                                                    "refine_evals": p.refine_evals}))
        if progress is not None:
            progress(run_fraction(req, p.generation, p.refined or 0))

    def choose(objs: np.ndarray, visible_m2: float) -> int:
        time_s, energy_wh = objs[:, 2], objs[:, 3] / 3600.0
        if req.select == "quickest":
            ok = optimise.feasible(objs[:, :2], req.limits, time_s, energy_wh)
            sub = ceiling.select_default(objs[ok], visible_m2,
                                         margin=margin_of(req, ceiling.COVERAGE_MARGIN))
            return int(ok[sub])
        return optimise.select(objs[:, :2], req.select, limits=req.limits, time_s=time_s,
                               energy_wh=energy_wh, target_area_m2=visible_m2,
                               coverage_margin=margin_of(req, ceiling.COVERAGE_MARGIN))

    t0 = time.perf_counter()
    with evaluation(req.dask):
        res = ceiling.plan_bed(bed, cfg, pop=req.pop, gens=req.gens, seed=req.seed,
                               workers=workers, progress=on_generation, select=choose)
    X, F, i = res.designs, res.objectives, res.selected
    visible = res.visible_m2

    def objectives_of(f) -> dict[str, float]:
        return {"area_missed_m2": float(f[0]), "path_length_m": float(f[1]),
                "time_s": float(f[2]), "energy_j": float(f[3]),
                "coverage_fraction": 1.0 - float(f[0]) / visible if visible else 1.0}

    plan = _with_bed(res.plan, req)
    fig = res.figures
    meta = _common_meta(req)
    meta["model"] = "ceiling"
    meta["design"] = design_json(X[i][:4])
    meta["objectives"] = objectives_of(F[i])
    meta["objectives_basis"] = {
        "resolution_m": fig["resolution_m"], "robust": cfg.robust, "tracking_m": cfg.tracking_m,
        "note": "area missed of the visible target (what some admissible pose can see); the "
                "unseeable area is reported apart, never in the denominator"}
    meta["ceiling"] = fig
    meta["unseeable"] = shapely.geometry.mapping(res.visible.unseeable.simplify(0.005))
    meta["cells"] = cells_json(res.decomposition)
    meta["zigzag"] = {"n_rows": plan.n_rows, "cells": fig["cells"],
                      "sweep_rad": fig["sweep_rad"], "search": res.design_json(i)}
    meta["front"] = [{"design": design_json(x[:4]), "search": res.design_json(j),
                      "objectives": objectives_of(f),
                      "predicted": predicted_json(f[2], f[3] / 3600.0)}
                     for j, (x, f) in enumerate(zip(X, F, strict=True))]
    meta["predicted"] = prediction_json(plan, req)
    meta["selection"] = selection_json(req, i, ceiling.COVERAGE_MARGIN)
    meta["algorithm"] = {"name": "nsga2", "pop": req.pop, "gens": req.gens, "seed": req.seed,
                         "workers": workers, "n_eval": res.evaluations, "wall_s": res.wall_s,
                         "cpu_s": res.cpu_s}
    if req.evaluate:
        meta["true_coverage"] = {"coverage_fraction": fig["coverage_visible"],
                                 "area_missed_m2": fig["area_missed_m2"],
                                 "unseeable_m2": fig["unseeable_m2"],
                                 "basis": "visible target, raster (the ceiling planner)"}
    meta["wall_s"] = time.perf_counter() - t0
    out = plan.to_json()
    out.update({k: v for k, v in meta.items()
                if k not in ("schema", "bed", "start", "motions", "bed_file")})
    return _ordered(out)


def nsga2_share(req: PlanRequest) -> float:
    """NSGA-II's share of a ceiling run's evaluations (pop × gens of pop × gens + refine):
    the progress fraction reaches it after the last generation, 1 after the refinement."""
    nsga2 = req.pop * req.gens
    return nsga2 / (nsga2 + req.refine_evals) if req.model == "ceiling" else 1.0


def run_fraction(req: PlanRequest, generation: int, refined: int) -> float:
    """How much of a ceiling run is done after ``generation`` generations and ``refined``
    evaluations of the refinement (what ``progress`` is given, 0..1)."""
    share = nsga2_share(req)
    done = share * min(generation / max(req.gens, 1), 1.0)
    return min(done + (1.0 - share) * refined / max(req.refine_evals, 1), 1.0)


def ceiling_config(req: PlanRequest):
    """The ceiling planner's configuration for ``req`` (camera, body, mount bounds, robot)."""
    from raptor.footprint import ceiling

    return ceiling.CeilingConfig(
        camera=_camera_model(req), body=_body(req),
        mount_bounds=tuple(req.bounds[k] for k in paper_model.DESIGN_KEYS),
        limits=req.motion_limits, energy=req.energy_model, refine_evals=req.refine_evals)


def ceiling_member(req: PlanRequest, search: dict[str, float]) -> dict[str, Any]:
    """The plan document fields of one ceiling design vector (a front member's ``search``),
    built as :func:`_plan_ceiling` builds its selected plan: ``bed_file``, ``start``,
    ``motions``, ``ceiling`` (its figures), ``cells``, ``zigzag`` and ``predicted``. A
    vector missing a variable is a UsageError naming it."""
    import numpy as np

    from raptor.footprint import ceiling

    missing = [k for k in ceiling.VARIABLES if k not in search]
    if missing:
        raise UsageError("design", f"the ceiling design has no {', '.join(missing)}")
    v = np.array([float(search[k]) for k in ceiling.VARIABLES])
    bed = req.bed_file
    assert bed is not None
    ctx = ceiling.Context(bed, ceiling_config(req))
    built = ceiling.build(v, ctx, meta={"model": "ceiling", "design": dict(search)})
    fig = ceiling.report(built, ctx, v)
    plan = _with_bed(built.plan, req)
    out = plan.to_json()
    out.update(ceiling=fig, cells=cells_json(built.decomposition),
               zigzag={"n_rows": plan.n_rows, "cells": fig["cells"],
                       "sweep_rad": fig["sweep_rad"], "search": dict(search)},
               predicted=prediction_json(plan, req))
    return out


def cells_json(dec: Any) -> list[dict[str, Any]]:
    """Each cell of a decomposition as its region's outline in the bed frame
    (:meth:`raptor.footprint.cells.Decomposition.polygons_bed`)."""
    return [{"index": int(cell.index),
             "polygon": [[float(x), float(y)] for x, y in poly.exterior.coords]}
            for cell, poly in zip(dec.cells, dec.polygons_bed(), strict=True)]
