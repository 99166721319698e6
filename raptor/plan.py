"""The plan file: what the laptop's planner writes and the robot executes.

A plan is JSON (schema ``raptor.plan/1``) in the *bed frame*: origin at a corner of the L × B
test bed, X along the rows (0..L), Y across them (0..B), headings counter-clockwise from +X.
The robot executes ``motions`` in order; everything else describes how the plan was found.

Motions are the primitives the mission state machine drives:

* ``{"kind": "straight", "from_m": [x, y], "to_m": [x, y], "row": k | null}`` — hold the line
  from one point to the other, driving forwards. ``row`` numbers the coverage rows (0, 1, …);
  transitions between rows and other connecting segments have ``row: null``.
* ``{"kind": "rotate", "at_m": [x, y], "heading_rad": h}`` — turn in place at that point to the
  absolute heading h (the shorter way round).

The first motion starts at ``start`` (``x_m``, ``y_m``, ``yaw_rad``). Other top-level fields:
``bed``, ``camera``, ``robot``, ``model``, ``design`` (``x_m``, ``y_m``, ``alpha_rad``,
``beta_rad``), ``objectives`` (``area_missed_m2``, ``path_length_m``), ``zigzag`` (``n_rows``,
``row_length_m``, ``transition_length_m``), ``front``, ``selection``, ``algorithm``, ``wall_s``,
``true_coverage`` — written by the planner and carried along unchanged by the robot.
:func:`plan_hash` covers only what the robot drives (start and motions), so a journal written
for one plan is never resumed on another.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from raptor.errors import PlanError

SCHEMA = "raptor.plan/1"


@dataclass(frozen=True)
class Pose2D:
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True)
class Straight:
    from_m: tuple[float, float]
    to_m: tuple[float, float]
    row: int | None = None

    @property
    def length_m(self) -> float:
        return math.dist(self.from_m, self.to_m)

    @property
    def heading_rad(self) -> float:
        return math.atan2(self.to_m[1] - self.from_m[1], self.to_m[0] - self.from_m[0])

    def to_json(self) -> dict[str, Any]:
        return {"kind": "straight", "from_m": list(self.from_m), "to_m": list(self.to_m),
                "row": self.row}


@dataclass(frozen=True)
class Rotate:
    at_m: tuple[float, float]
    heading_rad: float

    def to_json(self) -> dict[str, Any]:
        return {"kind": "rotate", "at_m": list(self.at_m), "heading_rad": self.heading_rad}


Motion = Straight | Rotate


@dataclass(frozen=True)
class Plan:
    bed_length_m: float
    bed_width_m: float
    start: Pose2D
    motions: tuple[Motion, ...]
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def path_length_m(self) -> float:
        return sum(m.length_m for m in self.motions if isinstance(m, Straight))

    @property
    def n_rows(self) -> int:
        rows = {m.row for m in self.motions if isinstance(m, Straight) and m.row is not None}
        return len(rows)

    def to_json(self) -> dict[str, Any]:
        doc = dict(self.meta)
        doc.update({
            "schema": SCHEMA,
            "bed": {"length_m": self.bed_length_m, "width_m": self.bed_width_m},
            "start": {"x_m": self.start.x_m, "y_m": self.start.y_m,
                      "yaw_rad": self.start.yaw_rad},
            "motions": [m.to_json() for m in self.motions],
        })
        return doc


def _num(doc: dict[str, Any], key: str, where: str) -> float:
    if key not in doc:
        raise PlanError(f"{where}.{key}: missing")
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlanError(f"{where}.{key}: must be a finite number, got {value!r}")
    return float(value)


def _point(value: Any, where: str) -> tuple[float, float]:
    if (not isinstance(value, list | tuple) or len(value) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool)
                       and math.isfinite(v) for v in value)):
        raise PlanError(f"{where}: must be [x, y] in metres, got {value!r}")
    return float(value[0]), float(value[1])


def _motion(doc: Any, where: str) -> Motion:
    if not isinstance(doc, dict):
        raise PlanError(f"{where}: must be an object")
    kind = doc.get("kind")
    if kind == "straight":
        row = doc.get("row")
        if row is not None and (isinstance(row, bool) or not isinstance(row, int) or row < 0):
            raise PlanError(f"{where}.row: must be a non-negative integer or null")
        return Straight(_point(doc.get("from_m"), f"{where}.from_m"),
                        _point(doc.get("to_m"), f"{where}.to_m"), row)
    if kind == "rotate":
        return Rotate(_point(doc.get("at_m"), f"{where}.at_m"),
                      _num(doc, "heading_rad", where))
    raise PlanError(f"{where}.kind: must be 'straight' or 'rotate', got {kind!r}")


def plan_from_json(doc: Any) -> Plan:
    """Validate a decoded plan document; every error names the offending field."""
    if not isinstance(doc, dict):
        raise PlanError("plan: must be a JSON object")
    if doc.get("schema") != SCHEMA:
        raise PlanError(f"schema: must be {SCHEMA!r}, got {doc.get('schema')!r}")
    bed = doc.get("bed")
    if not isinstance(bed, dict):
        raise PlanError("bed: missing or not an object")
    length_m, width_m = _num(bed, "length_m", "bed"), _num(bed, "width_m", "bed")
    if not (0 < length_m <= 100 and 0 < width_m <= 100):
        raise PlanError(f"bed: length_m and width_m must be in (0, 100], got {length_m}x{width_m}")
    start_doc = doc.get("start")
    if not isinstance(start_doc, dict):
        raise PlanError("start: missing or not an object")
    start = Pose2D(_num(start_doc, "x_m", "start"), _num(start_doc, "y_m", "start"),
                   _num(start_doc, "yaw_rad", "start"))
    motions_doc = doc.get("motions")
    if not isinstance(motions_doc, list) or not motions_doc:
        raise PlanError("motions: must be a non-empty list")
    motions = tuple(_motion(m, f"motions[{i}]") for i, m in enumerate(motions_doc))
    meta = {k: v for k, v in doc.items() if k not in ("schema", "bed", "start", "motions")}
    return Plan(length_m, width_m, start, motions, meta)


def check_fits_bed(plan: Plan, length_m: float, width_m: float, margin_m: float = 0.0) -> None:
    """Raise PlanError unless the plan was made for a bed no larger than the given one (± margin)
    and every point of it lies inside the given bed (± margin). A plan for a smaller bed is
    accepted: it covers part of this one."""
    if plan.bed_length_m > length_m + margin_m or plan.bed_width_m > width_m + margin_m:
        raise PlanError(
            f"made for a {plan.bed_length_m:g} x {plan.bed_width_m:g} m bed, larger than "
            f"the configured {length_m:g} x {width_m:g} m bed")

    def inside(p: tuple[float, float]) -> bool:
        return (-margin_m <= p[0] <= length_m + margin_m
                and -margin_m <= p[1] <= width_m + margin_m)

    points = [(plan.start.x_m, plan.start.y_m)]
    for m in plan.motions:
        points += [m.from_m, m.to_m] if isinstance(m, Straight) else [m.at_m]
    for p in points:
        if not inside(p):
            raise PlanError(
                f"plan: point ({p[0]:.3f}, {p[1]:.3f}) m lies outside the configured "
                f"{length_m} x {width_m} m bed")


def load_plan(path: str | Path) -> Plan:
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise PlanError(f"{path}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise PlanError(f"{path}: not UTF-8 text (byte {exc.start})") from exc
    except json.JSONDecodeError as exc:
        raise PlanError(f"{path}: not JSON: {exc}") from exc
    try:
        return plan_from_json(doc)
    except PlanError as exc:
        raise PlanError(f"{path}: {exc}") from exc


def plan_hash(plan: Plan) -> str:
    """A short hash of what the robot drives (start and motions), for the mission journal."""
    drive = {"start": plan.to_json()["start"], "motions": [m.to_json() for m in plan.motions]}
    text = json.dumps(drive, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
