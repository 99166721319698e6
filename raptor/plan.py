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

Real ceilings (``raptor.bed/1``, :mod:`raptor.bed`) extend this compatibly:

* every motion may carry ``"cell": k`` (the decomposition cell it belongs to) and ``"role"``
  (:class:`MotionRole`: ``row``, ``transition``, ``connector`` for straights, ``turn``, ``scan``
  for rotations). Absent, the role is what it always was: a straight with a ``row`` is a row,
  one without a transition, a rotation a turn. Both keys are written only when they say more
  than that, so an old plan's JSON — and its :func:`plan_hash` — stays byte for byte the same.
  Row numbers stay global and unique across cells.
* ``bed`` may add ``"name"`` and ``"hash"`` (sha256, :attr:`raptor.bed.Bed.hash`) of the bed
  the plan was made for, and ``"bed_file"`` carries that bed's whole canonical document; ``bed``'s
  ``length_m`` × ``width_m`` stays its bounding box for old readers. :attr:`Plan.bed_ref`.
"""

from __future__ import annotations

import enum
import functools
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from raptor.errors import PlanError

if TYPE_CHECKING:
    from raptor.bed import Bed

SCHEMA = "raptor.plan/1"


class MotionRole(enum.Enum):
    """What a motion is for (progress, time and energy are counted by role)."""

    ROW = "row"                 # a coverage row (has a row number)
    TRANSITION = "transition"   # the straight between two rows of a cell
    CONNECTOR = "connector"     # a straight between cells, or to and from a hatch
    SCAN = "scan"               # an in-place turn made to sweep the view (end/start scans)
    TURN = "turn"               # an in-place turn onto the next straight


_STRAIGHT_ROLES = frozenset({MotionRole.ROW, MotionRole.TRANSITION, MotionRole.CONNECTOR})
_ROTATE_ROLES = frozenset({MotionRole.SCAN, MotionRole.TURN})


def _check_cell(cell: int | None) -> None:
    if cell is not None and (isinstance(cell, bool) or not isinstance(cell, int) or cell < 0):
        raise ValueError(f"cell must be a non-negative integer or None, got {cell!r}")


@dataclass(frozen=True)
class Pose2D:
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True)
class Straight:
    """Drive forwards from ``from_m`` to ``to_m``. ``role`` left out (None) is derived: ROW
    when ``row`` is set, else TRANSITION; a ROW must have its row number and only a ROW may."""

    from_m: tuple[float, float]
    to_m: tuple[float, float]
    row: int | None = None
    cell: int | None = None
    role: MotionRole = None  # type: ignore[assignment]  # None → derived in __post_init__

    def __post_init__(self) -> None:
        _check_cell(self.cell)
        derived = MotionRole.ROW if self.row is not None else MotionRole.TRANSITION
        if self.role is None:
            object.__setattr__(self, "role", derived)
        elif self.role not in _STRAIGHT_ROLES:
            raise ValueError(f"a straight's role must be row, transition or connector, "
                             f"got {self.role.value}")
        elif (self.role is MotionRole.ROW) != (self.row is not None):
            raise ValueError(f"role {self.role.value} with row {self.row!r}: a row, and only "
                             f"a row, has a row number")

    @property
    def length_m(self) -> float:
        return math.dist(self.from_m, self.to_m)

    @property
    def heading_rad(self) -> float:
        return math.atan2(self.to_m[1] - self.from_m[1], self.to_m[0] - self.from_m[0])

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"kind": "straight", "from_m": list(self.from_m),
                               "to_m": list(self.to_m), "row": self.row}
        if self.cell is not None:
            doc["cell"] = self.cell
        if self.role is MotionRole.CONNECTOR:
            doc["role"] = self.role.value
        return doc


@dataclass(frozen=True)
class Rotate:
    """Turn in place at ``at_m`` to the absolute ``heading_rad``; ``role`` TURN or SCAN."""

    at_m: tuple[float, float]
    heading_rad: float
    cell: int | None = None
    role: MotionRole = MotionRole.TURN

    def __post_init__(self) -> None:
        _check_cell(self.cell)
        if self.role not in _ROTATE_ROLES:
            raise ValueError(f"a rotation's role must be turn or scan, got {self.role.value}")

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"kind": "rotate", "at_m": list(self.at_m),
                               "heading_rad": self.heading_rad}
        if self.cell is not None:
            doc["cell"] = self.cell
        if self.role is not MotionRole.TURN:
            doc["role"] = self.role.value
        return doc


Motion = Straight | Rotate


@dataclass(frozen=True)
class BedRef:
    """The bed a plan was made for: its name, its :attr:`raptor.bed.Bed.hash` and (when the
    plan carries it) its canonical document."""

    name: str
    hash: str
    doc: dict[str, Any] | None = field(default=None, compare=False, hash=False)

    @classmethod
    def of(cls, bed: Bed, with_file: bool = True) -> BedRef:
        return cls(bed.name, bed.hash, bed.to_json() if with_file else None)

    def bed(self) -> Bed:
        """The carried bed (PlanError if the plan carries only its hash)."""
        from raptor.bed import bed_from_json
        if self.doc is None:
            raise PlanError(f"bed_file: the plan carries only the hash of bed {self.name!r}")
        return bed_from_json(self.doc, "bed_file")


@dataclass(frozen=True)
class Plan:
    bed_length_m: float
    bed_width_m: float
    start: Pose2D
    motions: tuple[Motion, ...]
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    bed_ref: BedRef | None = None

    @property
    def path_length_m(self) -> float:
        return sum(m.length_m for m in self.motions if isinstance(m, Straight))

    @functools.cached_property
    def drive_hash(self) -> str:
        """:func:`plan_hash`, computed once: what it covers (start and motions) is frozen, and
        the geofence and the journal ask for it every tick."""
        drive = {"start": self.to_json()["start"], "motions": [m.to_json() for m in self.motions]}
        text = json.dumps(drive, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @functools.cached_property
    def n_rows(self) -> int:
        """Distinct row numbers (computed once: the mission's progress asks every tick)."""
        rows = {m.row for m in self.motions if isinstance(m, Straight) and m.row is not None}
        return len(rows)

    def to_json(self) -> dict[str, Any]:
        doc = dict(self.meta)
        bed: dict[str, Any] = {"length_m": self.bed_length_m, "width_m": self.bed_width_m}
        if self.bed_ref is not None:
            bed.update({"name": self.bed_ref.name, "hash": self.bed_ref.hash})
        doc.update({
            "schema": SCHEMA,
            "bed": bed,
            "start": {"x_m": self.start.x_m, "y_m": self.start.y_m,
                      "yaw_rad": self.start.yaw_rad},
            "motions": [m.to_json() for m in self.motions],
        })
        if self.bed_ref is not None and self.bed_ref.doc is not None:
            doc["bed_file"] = self.bed_ref.doc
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
    if kind not in ("straight", "rotate"):
        raise PlanError(f"{where}.kind: must be 'straight' or 'rotate', got {kind!r}")
    cell = doc.get("cell")
    if cell is not None and (isinstance(cell, bool) or not isinstance(cell, int) or cell < 0):
        raise PlanError(f"{where}.cell: must be a non-negative integer or null")
    role = _role(doc, where, _STRAIGHT_ROLES if kind == "straight" else _ROTATE_ROLES)
    if kind == "straight":
        row = doc.get("row")
        if row is not None and (isinstance(row, bool) or not isinstance(row, int) or row < 0):
            raise PlanError(f"{where}.row: must be a non-negative integer or null")
        if role is not None and (role is MotionRole.ROW) != (row is not None):
            raise PlanError(f"{where}.role: {role.value} with row {row!r} (a row, and only a "
                            f"row, has a row number)")
        return Straight(_point(doc.get("from_m"), f"{where}.from_m"),
                        _point(doc.get("to_m"), f"{where}.to_m"), row, cell,
                        role)  # type: ignore[arg-type]  # None → derived
    return Rotate(_point(doc.get("at_m"), f"{where}.at_m"), _num(doc, "heading_rad", where),
                  cell, role or MotionRole.TURN)


def _role(doc: dict[str, Any], where: str, allowed: frozenset[MotionRole]) -> MotionRole | None:
    if "role" not in doc or doc["role"] is None:
        return None
    names = sorted(r.value for r in allowed)
    try:
        role = MotionRole(doc["role"])
    except ValueError:
        role = None
    if role not in allowed:
        raise PlanError(f"{where}.role: must be one of {', '.join(names)} for a "
                        f"{doc['kind']}, got {doc['role']!r}")
    return role


def _bed_ref(bed: dict[str, Any], doc: dict[str, Any], length_m: float,
             width_m: float) -> BedRef | None:
    name, digest, bed_file = bed.get("name"), bed.get("hash"), doc.get("bed_file")
    if name is None and digest is None and bed_file is None:
        return None
    if not isinstance(name, str) or not name:
        raise PlanError(f"bed.name: must be the bed's name, got {name!r}")
    if not isinstance(digest, str) or len(digest) != 64:
        raise PlanError(f"bed.hash: must be the bed's sha256 (64 hex digits), got {digest!r}")
    if bed_file is None:
        return BedRef(name, digest)
    from raptor.bed import BedError, bed_from_json
    try:
        carried = bed_from_json(bed_file, "bed_file")
    except BedError as exc:
        raise PlanError(str(exc)) from None
    if carried.hash != digest:
        raise PlanError(f"bed_file: its hash {carried.hash[:16]}… does not match bed.hash "
                        f"{digest[:16]}…")
    if abs(carried.length_m - length_m) > 1e-9 or abs(carried.width_m - width_m) > 1e-9:
        raise PlanError(f"bed: {length_m:g} x {width_m:g} m is not bed_file's bounding box "
                        f"{carried.length_m:g} x {carried.width_m:g} m")
    return BedRef(name, digest, carried.to_json())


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
    bed_ref = _bed_ref(bed, doc, length_m, width_m)
    meta = {k: v for k, v in doc.items()
            if k not in ("schema", "bed", "start", "motions", "bed_file")}
    return Plan(length_m, width_m, start, motions, meta, bed_ref)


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
    return plan.drive_hash
