"""The bed file ``raptor.bed/1``: a real false ceiling as the planner, runtime and simulator see it.

A bed is a JSON document in metres in the *bed frame* (the plan's frame: X along the rows,
headings counter-clockwise from +X, every coordinate in [0, 100] so that the plan's bounding
``bed`` stays valid), GeoJSON-like::

    {"schema": "raptor.bed/1", "units": "m", "name": "b1-rods-4x2",
     "outline": {"type": "Polygon", "coordinates": [[[0,0],[4,0],[4,2],[0,2],[0,0]]]},
     "features": [{"geometry": {"type": "Point", "coordinates": [1.4, 1.0]},
                   "properties": {"kind": "rod", "radius_m": 0.005}}]}

Rings are as in RFC 7946: closed (first position = last), the outline's first ring is its
boundary and further rings are voids of the outline; winding is not required (RFC 7946 asks
parsers not to reject it) and the canonical document rewrites it to RFC 7946's (boundary
counter-clockwise, holes clockwise). Feature kinds (:class:`FeatureKind`): ``void`` (no body, no
target), ``hatch`` (a void where the robot is put in and taken out), ``obstacle`` (no body;
``target_below`` says whether the panel under it must be seen, default false), ``rod`` (a Point
with ``radius_m``, default 5 mm; the panel around it stays a target), ``keepout`` (no body, still
a target: a light fitting). Any feature may carry ``beacon_shadow: true`` (the ceiling above it
shadows the beacon's ultrasound) and a ``name``.

Loading refuses, with a one-line :class:`BedError` naming the feature (``feature 3 (rod):
radius_m must be > 0, got -0.01``) or the outline: unclosed, too short or self-intersecting
rings, a feature outside the outline, an unknown kind or key, a bad radius, a bed where the
body's turning disc plus clearance fits nowhere in :attr:`Bed.free` (no admissible pose), and a
hatch with no admissible pose within :data:`HATCH_REACH_M` of it (the robot could not be put in
there). The body and clearance are :data:`raptor.body.DEFAULT_BODY` and
:data:`raptor.body.DEFAULT_CLEARANCE_M`.

:attr:`Bed.hash` is the sha256 of the canonical JSON of everything but the top-level ``name``,
so a renamed copy of a bed is the same bed, while any change of geometry or kind is another.
"""

from __future__ import annotations

import enum
import hashlib
import json
import math
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import shapely
from shapely.geometry import Point, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient
from shapely.validation import explain_validity

from raptor.body import DEFAULT_BODY, DEFAULT_CLEARANCE_M, BodyGeometry
from raptor.errors import RaptorError

SCHEMA = "raptor.bed/1"
#: a rod without ``radius_m`` (a 12-gauge hanger wire is ~2.7 mm thick; 5 mm allows for lean)
DEFAULT_ROD_RADIUS_M = 0.005
#: how far from a hatch's edge the robot's rotation centre may be put down (an arm through it)
HATCH_REACH_M = 0.6
#: every coordinate lies in [0, MAX_COORD_M] (the plan's bounding bed is (0, 100] each way)
MAX_COORD_M = 100.0
#: polygon sides per quarter circle when a rod is drawn as a disc (circumscribed, see Feature)
ROD_QUAD_SEGS = 8
#: sides per quarter circle of the arcs of :meth:`Bed.turn_space`
TURN_QUAD_SEGS = 32
_AREA_TOL_M2 = 1e-9


class BedError(RaptorError):
    """A bed file or bed document is wrong; one line naming the file and the feature."""


class FeatureKind(enum.Enum):
    VOID = "void"
    HATCH = "hatch"
    OBSTACLE = "obstacle"
    ROD = "rod"
    KEEPOUT = "keepout"


_KEYS: dict[FeatureKind, frozenset[str]] = {
    kind: frozenset({"kind", "name", "beacon_shadow"}
                    | ({"radius_m"} if kind is FeatureKind.ROD else set())
                    | ({"target_below"} if kind is FeatureKind.OBSTACLE else set()))
    for kind in FeatureKind
}


@dataclass(frozen=True)
class Feature:
    """One thing in the ceiling. ``geometry`` is a Point for rods, a Polygon otherwise."""

    index: int
    kind: FeatureKind
    geometry: Polygon | Point
    radius_m: float = 0.0
    target_below: bool = False
    beacon_shadow: bool = False
    name: str | None = None

    @property
    def label(self) -> str:
        """How messages name it: ``feature 3 (rod)``."""
        return f"feature {self.index} ({self.kind.value})"

    @cached_property
    def footprint(self) -> Polygon:
        """The area it takes: a rod's disc (a polygon circumscribing the true circle, so that
        nothing inside the disc is ever taken for free), else the polygon itself."""
        if isinstance(self.geometry, Point):
            grow = 1.0 / math.cos(math.pi / (4 * ROD_QUAD_SEGS))
            return self.geometry.buffer(self.radius_m * grow, quad_segs=ROD_QUAD_SEGS)
        return self.geometry


def _union(geoms: list[BaseGeometry]) -> BaseGeometry:
    return shapely.union_all(geoms) if geoms else Polygon()


@dataclass(frozen=True, eq=False)
class Bed:
    """A validated bed. Equal beds have equal :attr:`hash`; derived geometry is cached."""

    name: str
    outline: Polygon
    features: tuple[Feature, ...]
    doc: dict[str, Any]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Bed) and other.hash == self.hash

    def __hash__(self) -> int:
        return hash(self.hash)

    @cached_property
    def canonical_json(self) -> str:
        """The canonical JSON text of :attr:`doc` (sorted keys, no spaces)."""
        return json.dumps(self.doc, sort_keys=True, separators=(",", ":"))

    @cached_property
    def hash(self) -> str:
        """sha256 hex of the canonical JSON without the top-level ``name``."""
        body = {k: v for k, v in self.doc.items() if k != "name"}
        text = json.dumps(body, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(min_x, min_y, max_x, max_y) of the outline, m."""
        b = self.outline.bounds
        return (b[0], b[1], b[2], b[3])

    @property
    def length_m(self) -> float:
        """The bounding bed's length for a plan's ``bed`` field (the frame starts at 0)."""
        return self.bounds[2]

    @property
    def width_m(self) -> float:
        return self.bounds[3]

    def of_kind(self, *kinds: FeatureKind) -> tuple[Feature, ...]:
        return tuple(f for f in self.features if f.kind in kinds)

    @cached_property
    def hatches(self) -> tuple[Feature, ...]:
        return self.of_kind(FeatureKind.HATCH)

    @cached_property
    def outline_holes(self) -> tuple[Polygon, ...]:
        """The outline's own voids (its interior rings) as polygons."""
        return tuple(Polygon(r) for r in self.outline.interiors)

    @cached_property
    def openings(self) -> BaseGeometry:
        """Where there is no panel: the outline's holes, ``void`` features and hatches."""
        feats = [f.footprint for f in self.of_kind(FeatureKind.VOID, FeatureKind.HATCH)]
        return _union([*self.outline_holes, *feats])

    @cached_property
    def floor(self) -> BaseGeometry:
        """The panels the wheels stand on: the outline minus every opening (leaving it = a fall)."""
        return self.outline.difference(self.openings)

    @cached_property
    def outside(self) -> BaseGeometry:
        """A frame well beyond the bounds minus the outline's boundary ring (no holes)."""
        x0, y0, x1, y1 = self.bounds
        pad = 10.0 + max(x1 - x0, y1 - y0)
        return box(x0 - pad, y0 - pad, x1 + pad, y1 + pad).difference(
            Polygon(self.outline.exterior))

    @cached_property
    def forbidden(self) -> BaseGeometry:
        """What the body may never overlap: outside the outline, openings, obstacles, rods
        (discs) and keep-outs."""
        bodies = [f.footprint for f in self.of_kind(FeatureKind.OBSTACLE, FeatureKind.ROD,
                                                     FeatureKind.KEEPOUT)]
        return _union([self.outside, self.openings, *bodies])

    @cached_property
    def free(self) -> BaseGeometry:
        """Where the body may be: the outline minus :attr:`forbidden`."""
        return self.outline.difference(self.forbidden)

    @cached_property
    def target(self) -> BaseGeometry:
        """What must be seen: the floor minus obstacles whose ``target_below`` is false (rods
        and keep-outs stay target)."""
        hidden = [f.footprint for f in self.of_kind(FeatureKind.OBSTACLE) if not f.target_below]
        return self.floor.difference(_union(hidden))

    @cached_property
    def shadows(self) -> BaseGeometry:
        """Where the beacon's ultrasound is shadowed: features with ``beacon_shadow: true``."""
        return _union([f.footprint for f in self.features if f.beacon_shadow])

    def turn_space(self, body: BodyGeometry = DEFAULT_BODY,
                   clearance_m: float = DEFAULT_CLEARANCE_M) -> BaseGeometry:
        """Where the rotation centre may turn in place: :attr:`free` eroded by the turning
        radius plus clearance (every heading admissible there). The erosion's arcs are drawn
        with :data:`TURN_QUAD_SEGS` sides per quarter, which admits points up to
        r·(1 − cos(π/4n)) ≈ 0.4 mm too close; the geofence's exact check decides."""
        return self.free.buffer(-(body.turn_radius_m + clearance_m), quad_segs=TURN_QUAD_SEGS)

    def to_json(self) -> dict[str, Any]:
        """The canonical document (a copy)."""
        return json.loads(self.canonical_json)


# --- reading -------------------------------------------------------------------------------


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise BedError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def _position(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise BedError(f"{where}: a position must be [x, y] in metres, got {value!r}")
    x, y = _number(value[0], where), _number(value[1], where)
    if not (0.0 <= x <= MAX_COORD_M and 0.0 <= y <= MAX_COORD_M):
        raise BedError(f"{where}: position ({x:g}, {y:g}) must lie in [0, {MAX_COORD_M:g}] m "
                       f"each way (the bed frame)")
    return x, y


def _ring(value: Any, where: str) -> list[tuple[float, float]]:
    if not isinstance(value, list):
        raise BedError(f"{where}: a ring must be a list of positions, got {value!r}")
    pts = [_position(p, f"{where}[{i}]") for i, p in enumerate(value)]
    if len(pts) < 4:
        raise BedError(f"{where}: a ring needs at least 4 positions (closed), got {len(pts)}")
    if pts[0] != pts[-1]:
        raise BedError(f"{where}: ring is not closed (first {list(pts[0])} != last "
                       f"{list(pts[-1])})")
    return pts


def _polygon(geom: dict[str, Any], where: str) -> Polygon:
    coords = geom.get("coordinates")
    if not isinstance(coords, list) or not coords:
        raise BedError(f"{where}: Polygon coordinates must be a non-empty list of rings")
    rings = [_ring(r, f"{where} ring {i}") for i, r in enumerate(coords)]
    poly = Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        raise BedError(f"{where}: invalid polygon ({explain_validity(poly)})")
    if poly.area <= _AREA_TOL_M2:
        raise BedError(f"{where}: polygon has no area")
    return orient(poly, sign=1.0)


def _geometry(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise BedError(f"{where}: geometry must be an object, got {value!r}")
    if value.get("type") not in ("Polygon", "Point"):
        raise BedError(f"{where}: geometry type must be 'Polygon' or 'Point', "
                       f"got {value.get('type')!r}")
    extra = sorted(set(value) - {"type", "coordinates"})
    if extra:
        raise BedError(f"{where}: unknown geometry key {extra[0]!r}")
    return value


def _poly_doc(poly: Polygon) -> dict[str, Any]:
    rings = [poly.exterior, *poly.interiors]
    return {"type": "Polygon",
            "coordinates": [[[float(x), float(y)] for x, y in r.coords] for r in rings]}


def _feature(doc: Any, index: int, outline: Polygon) -> tuple[Feature, dict[str, Any]]:
    where = f"feature {index}"
    if not isinstance(doc, dict):
        raise BedError(f"{where}: must be an object with geometry and properties")
    props = doc.get("properties")
    if not isinstance(props, dict):
        raise BedError(f"{where}: properties must be an object with a kind")
    kind_text = props.get("kind")
    try:
        kind = FeatureKind(kind_text)
    except ValueError:
        allowed = ", ".join(k.value for k in FeatureKind)
        raise BedError(f"{where}: unknown kind {kind_text!r} (allowed: {allowed})") from None
    where = f"feature {index} ({kind.value})"
    extra = sorted(set(doc) - {"type", "geometry", "properties"})
    if extra or doc.get("type", "Feature") != "Feature":
        raise BedError(f"{where}: unknown key {extra[0]!r}" if extra
                       else f"{where}: type must be 'Feature'")
    unknown = sorted(set(props) - _KEYS[kind])
    if unknown:
        raise BedError(f"{where}: unknown property {unknown[0]!r} (allowed for a "
                       f"{kind.value}: {', '.join(sorted(_KEYS[kind]))})")
    geom = _geometry(doc.get("geometry"), where)
    beacon_shadow = props.get("beacon_shadow", False)
    target_below = props.get("target_below", False)
    for key, value in (("beacon_shadow", beacon_shadow), ("target_below", target_below)):
        if not isinstance(value, bool):
            raise BedError(f"{where}: {key} must be true or false, got {value!r}")
    name = props.get("name")
    if name is not None and not isinstance(name, str):
        raise BedError(f"{where}: name must be a string, got {name!r}")
    radius_m = 0.0
    out_props: dict[str, Any] = {"kind": kind.value, "beacon_shadow": beacon_shadow}
    if name is not None:
        out_props["name"] = name
    if kind is FeatureKind.ROD:
        if geom["type"] != "Point":
            raise BedError(f"{where}: a rod's geometry must be a Point, got {geom['type']!r}")
        radius_m = _number(props.get("radius_m", DEFAULT_ROD_RADIUS_M), f"{where}: radius_m")
        if radius_m < 0:
            raise BedError(f"{where}: negative radius_m {radius_m:g}")
        if radius_m == 0:
            raise BedError(f"{where}: radius_m must be > 0, got 0")
        x, y = _position(geom.get("coordinates"), where)
        geometry: Polygon | Point = Point(x, y)
        geom_doc: dict[str, Any] = {"type": "Point", "coordinates": [x, y]}
        out_props["radius_m"] = radius_m
    else:
        if geom["type"] != "Polygon":
            raise BedError(f"{where}: a {kind.value}'s geometry must be a Polygon, "
                           f"got {geom['type']!r}")
        geometry = _polygon(geom, where)
        geom_doc = _poly_doc(geometry)
    if kind is FeatureKind.OBSTACLE:
        out_props["target_below"] = target_below
    feature = Feature(index, kind, geometry, radius_m, target_below, beacon_shadow, name)
    if not outline.covers(feature.footprint):
        outside = feature.footprint.difference(outline).area
        if outside > _AREA_TOL_M2:
            raise BedError(f"{where}: lies outside the outline ({outside:.4g} m² of it)")
    return feature, {"type": "Feature", "geometry": geom_doc, "properties": out_props}


def bed_from_json(doc: Any, source: str = "bed", *, body: BodyGeometry = DEFAULT_BODY,
                  clearance_m: float = DEFAULT_CLEARANCE_M) -> Bed:
    """Validate a decoded ``raptor.bed/1`` document (see the module docstring for the rules).

    ``source`` prefixes every message (the file name); ``body`` and ``clearance_m`` decide
    which poses are admissible."""
    try:
        return _bed_from_json(doc, source, body, clearance_m)
    except BedError as exc:
        raise BedError(f"{source}: {exc}") from None


def _bed_from_json(doc: Any, source: str, body: BodyGeometry, clearance_m: float) -> Bed:
    if not isinstance(doc, dict):
        raise BedError("must be a JSON object")
    if doc.get("schema") != SCHEMA:
        raise BedError(f"schema: must be {SCHEMA!r}, got {doc.get('schema')!r}")
    if doc.get("units", "m") != "m":
        raise BedError(f"units: must be 'm', got {doc.get('units')!r}")
    extra = sorted(set(doc) - {"schema", "units", "name", "outline", "features"})
    if extra:
        raise BedError(f"unknown key {extra[0]!r} (allowed: features, name, outline, schema, "
                       f"units)")
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise BedError(f"name: must be a non-empty string, got {name!r}")
    outline_doc = _geometry(doc.get("outline"), "outline")
    if outline_doc["type"] != "Polygon":
        raise BedError(f"outline: must be a Polygon, got {outline_doc['type']!r}")
    outline = _polygon(outline_doc, "outline")
    feats_doc = doc.get("features", [])
    if not isinstance(feats_doc, list):
        raise BedError("features: must be a list")
    shapely.prepare(outline)   # many covers() tests follow
    pairs = [_feature(f, i, outline) for i, f in enumerate(feats_doc)]
    canonical = {"schema": SCHEMA, "units": "m", "name": name, "outline": _poly_doc(outline),
                 "features": [d for _, d in pairs]}
    bed = Bed(name, outline, tuple(f for f, _ in pairs), canonical)
    _check_admissible(bed, body, clearance_m)
    return bed


def _check_admissible(bed: Bed, body: BodyGeometry, clearance_m: float) -> None:
    r = body.turn_radius_m + clearance_m
    space = bed.turn_space(body, clearance_m)
    if space.is_empty:
        raise BedError(f"no admissible pose: the body's turning disc ({r:.3f} m radius with "
                       f"{clearance_m:g} m clearance) fits nowhere in the free space "
                       f"({bed.free.area:.3f} m²)")
    for hatch in bed.hatches:
        gap = space.distance(hatch.footprint)
        if gap > HATCH_REACH_M:
            raise BedError(f"{hatch.label}: unreachable: the nearest admissible pose is "
                           f"{gap:.3f} m from it (at most {HATCH_REACH_M:g} m)")


def rectangle(length_m: float, width_m: float) -> Bed:
    """An empty L × B bed with a corner at the origin: exactly what ``--bed LxB`` means."""
    if not (0 < length_m <= MAX_COORD_M and 0 < width_m <= MAX_COORD_M):
        raise BedError(f"bed: length and width must be in (0, {MAX_COORD_M:g}] m, "
                       f"got {length_m:g} x {width_m:g}")
    L, B = float(length_m), float(width_m)
    doc = {"schema": SCHEMA, "units": "m", "name": f"{L:g}x{B:g}",
           "outline": {"type": "Polygon",
                       "coordinates": [[[0.0, 0.0], [L, 0.0], [L, B], [0.0, B], [0.0, 0.0]]]},
           "features": []}
    return bed_from_json(doc, f"{L:g}x{B:g}")


def shipped_beds() -> list[str]:
    """Names of the beds shipped with the package (``raptor/beds/*.json``)."""
    folder = resources.files("raptor") / "beds"
    return sorted(p.name.removesuffix(".json") for p in folder.iterdir()
                  if p.name.endswith(".json"))


def load_bed(name_or_path: str | Path) -> Bed:
    """A bed from a file path, or a shipped bed by name (``b3-l-shape``)."""
    text_name = str(name_or_path)
    path = Path(name_or_path)
    if not path.exists() and "/" not in text_name and not text_name.endswith(".json"):
        shipped = resources.files("raptor") / "beds" / f"{text_name}.json"
        if not shipped.is_file():
            raise BedError(f"{text_name}: no such file and no shipped bed of that name "
                           f"(shipped: {', '.join(shipped_beds())})")
        return _parse(shipped.read_text(encoding="utf-8"), text_name)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise BedError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BedError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    return _parse(text, str(path))


def _parse(text: str, source: str) -> Bed:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BedError(f"{source}: not JSON: {exc}") from None
    return bed_from_json(doc, source)
