"""Members of a planner answer's Pareto front as plans the operator can look at and upload.

The planner service answers with one plan (its selected design) and the whole ``front``. When
the operator clicks another member, the console rebuilds that member's plan with the planner's
own code — :func:`raptor.footprint.service.ceiling_member` with the member's design vector
for the ceiling planner (the default model), :func:`raptor.footprint.service.plan_request` with
that ``design`` for the paper model, :func:`raptor.footprint.true_model.build_plan` with the
member's zig-zag variables for the true model (whose planner does not take a given design) —
and copies the answer's other
fields (camera, robot, bounds, algorithm), so the document uploaded with ``cmd/plan`` is the one
the planner would have written for that member. :func:`predicted_coverage` is the
true-coverage raster of a plan (continuous capture along its motions), as the page paints it.
"""

from __future__ import annotations

from typing import Any

from raptor.errors import PlanError


def front_of(doc: dict[str, Any]) -> list[dict[str, Any]]:
    front = doc.get("front")
    return front if isinstance(front, list) else []


def member_plan(doc: dict[str, Any], index: int) -> dict[str, Any]:
    """The plan document of front member ``index`` of the planner answer ``doc``."""
    front = front_of(doc)
    selection = doc.get("selection") or {}
    if not front:
        if index == 0:
            return doc
        raise PlanError("design: this plan has no Pareto front")
    if not 0 <= index < len(front):
        raise PlanError(f"design: index must be in [0, {len(front) - 1}], got {index}")
    if index == selection.get("index"):
        return doc
    member = front[index]
    from raptor.plan import plan_from_json

    bed, cam = doc["bed"], doc["camera"]
    model = doc.get("model")
    if model == "ceiling":
        return _ceiling_member(doc, member, index)
    if model == "true":
        plan = _true_member(doc, member)
        zigzag = {**plan.meta.get("zigzag", {}), "search": member.get("zigzag")}
    elif model == "paper":
        from raptor.footprint.service import plan_request

        # the planner's own entry point, for exactly this design (a paper design is cheap)
        given = plan_request({"bed": bed, "camera": cam, "model": "paper",
                              "bounds": doc.get("bounds") or {}, "robot": doc.get("robot") or {},
                              "rows": doc.get("rows_rule", "floor"),
                              "design": member["design"]})
        plan = plan_from_json(given)
        zigzag = given["zigzag"]
    else:
        raise PlanError(f"design: cannot rebuild a front member of a {model!r} model plan "
                        "(ceiling, paper or true)")
    out = {k: v for k, v in doc.items() if k not in ("true_coverage", "wall_s")}
    out.update(plan.to_json())
    out.update(design=member["design"], objectives=member["objectives"], zigzag=zigzag,
               selection={"rule": "operator", "index": index})
    return out


#: a rebuilt ceiling member must give the front's path and time to this (m, s)
REBUILD_TOLERANCE = 1e-6


def _ceiling_member(doc: dict[str, Any], member: dict[str, Any], index: int) -> dict[str, Any]:
    """A ceiling front member, rebuilt from its design vector (``search``) with the bed, camera,
    robot and bounds the plan carries. The plan does not carry a ``robot_config`` it may have
    been made for: a rebuild whose path or time differs from the member's objectives is refused
    rather than shown as that member."""
    from raptor.errors import UsageError
    from raptor.footprint.service import ceiling_member, parse_request

    search = member.get("search")
    if not isinstance(search, dict):
        raise PlanError("design: this ceiling front member has no design vector (search)")
    if not isinstance(doc.get("bed_file"), dict):
        raise PlanError("design: this ceiling plan does not carry its bed (bed_file)")
    try:
        req = parse_request({"bed_file": doc["bed_file"], "camera": doc["camera"],
                             "robot": doc.get("robot") or {}, "bounds": doc.get("bounds") or {},
                             "model": "ceiling"})
        built = ceiling_member(req, search)
    except UsageError as exc:
        raise PlanError(f"design: {exc}") from None
    obj = member.get("objectives") or {}
    fig = built["ceiling"]
    for key, have in (("path_length_m", fig["path_m"]), ("time_s", fig["time_s"])):
        want = obj.get(key)
        if not isinstance(want, int | float) or abs(have - want) > REBUILD_TOLERANCE:
            raise PlanError(f"design: member {index} rebuilt gives {key} {have:.6g}, the front "
                            f"says {want!r}: the plan was made with settings it does not carry "
                            "(a robot_config?); ask the planner again for it")
    out = {k: v for k, v in doc.items() if k not in ("true_coverage", "wall_s")}
    out.update(built)
    out.update(design=member["design"], objectives=obj,
               selection={"rule": "operator", "index": index})
    return out


def _true_member(doc: dict[str, Any], member: dict[str, Any]):
    from raptor.footprint import paper_model, true_model
    from raptor.footprint.camera import CameraModel
    from raptor.footprint.sweep import RobotBody

    search = member.get("zigzag")
    if not isinstance(search, dict):
        raise PlanError("design: this true-model front member has no zig-zag variables")
    bed, cam = doc["bed"], doc["camera"]
    robot = doc.get("robot") or {}
    bounds = doc.get("bounds") or {}
    cfg = true_model.TrueConfig(
        length_m=bed["length_m"], width_m=bed["width_m"],
        camera=CameraModel(height_m=cam["height_m"], fov_rad=cam["fov_rad"]),
        body=RobotBody(length_m=robot.get("length_m", 0.39), width_m=robot.get("width_m", 0.35)),
        mount_bounds=tuple(tuple(bounds.get(k, b)) for k, b in
                           zip(paper_model.DESIGN_KEYS, true_model.PAPER_BOUNDS, strict=True)))
    return true_model.build_plan([float(search[k]) for k in true_model.VARIABLES], cfg)


def predicted_coverage(doc: dict[str, Any], resolution_m: float = 0.02) -> dict[str, Any] | None:
    """The true-coverage raster of plan ``doc`` (packed bits) and its coverage fraction, or
    None for a plan that does not say which camera it was made for."""
    from raptor.console.coverage import pack_bits
    from raptor.footprint import true_model
    from raptor.footprint.camera import CameraModel
    from raptor.plan import plan_from_json

    plan = plan_from_json(doc)
    if not (isinstance(doc.get("camera"), dict) and isinstance(doc.get("design"), dict)):
        return None
    cam = CameraModel(height_m=doc["camera"]["height_m"], fov_rad=doc["camera"]["fov_rad"])
    d = doc["design"]
    mount = (d["x_m"], d["y_m"], d["alpha_rad"], d["beta_rad"])
    result = true_model.evaluate_plan_coverage(plan, cam, mount, resolution_m=resolution_m)
    ny, nx = result.covered.shape
    return {"nx": nx, "ny": ny, "bits": pack_bits(result.covered),
            "fraction": result.coverage_fraction, "area_missed_m2": result.area_missed_m2}


def summary(doc: dict[str, Any]) -> dict[str, Any]:
    """What the page needs to draw a plan: bed, start, motions, design and objectives, and
    for a bed plan its ceiling (:func:`raptor.console.ceiling.ceiling_view`)."""
    from raptor.console.ceiling import ceiling_view

    out = {k: doc.get(k) for k in ("bed", "start", "motions", "design", "objectives", "model",
                                   "selection", "zigzag")}
    out["ceiling"] = ceiling_view(doc)
    return out
