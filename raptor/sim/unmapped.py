"""What the world holds and the bed file does not: ``raptor sim --unmapped FILE``.

``FILE`` is a ``raptor.bed/1`` feature collection — ``{"schema": "raptor.bed/1", "features":
[...]}``, an outline optional (ignored: the world's outline is the mapped bed's) — of things a
survey missed: boxes (``obstacle``), rods, any kind of :class:`raptor.bed.FeatureKind`, plus one
kind only the world knows, ``step``: a Polygon the wheels cannot climb onto (a T-bar web higher
than the wheels, a raised tile edge). The body may hang over a step; a wheel's contact point may
not enter it: the wheels spin, nothing moves, and the motors draw the current of a wheel
pushing against a stop (:mod:`raptor.sim.ceiling`).

:func:`world_bed` returns the bed the *world* is (the mapped bed with the unmapped features
appended, validated as one bed, so an unmapped feature outside the outline is refused with its
index) and the steps. The robot and planner keep the mapped bed: nothing here reaches them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shapely.geometry import Polygon

from raptor.bed import SCHEMA, Bed, BedError, bed_from_json

STEP = "step"


@dataclass(frozen=True)
class Unmapped:
    """The world's bed (mapped plus unmapped bodies) and the steps (Polygons), with the
    indices in the world bed where the unmapped features start."""

    bed: Bed
    steps: tuple[Polygon, ...]
    first_unmapped: int


def read_unmapped(path: str | Path) -> list[dict[str, Any]]:
    """The feature documents of an unmapped file (checked: schema, a list of features)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise BedError(f"{p}: cannot read: {exc.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BedError(f"{p}: not a JSON document: {exc}") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise BedError(f"{p}: schema: must be {SCHEMA!r}")
    extra = sorted(set(doc) - {"schema", "units", "name", "outline", "features"})
    if extra:
        raise BedError(f"{p}: unknown key {extra[0]!r}")
    feats = doc.get("features")
    if not isinstance(feats, list) or not all(isinstance(f, dict) for f in feats):
        raise BedError(f"{p}: features: must be a list of feature objects")
    return feats


def world_bed(mapped: Bed, features: list[dict[str, Any]], source: str = "unmapped") -> Unmapped:
    """See the module docstring. Errors name ``source`` and the unmapped feature's index."""
    bodies: list[dict[str, Any]] = []
    steps: list[Polygon] = []
    for i, f in enumerate(features):
        props = f.get("properties")
        if isinstance(props, dict) and props.get("kind") == STEP:
            steps.append(_step(f, i, mapped, source))
        else:
            bodies.append(f)
    doc = dict(mapped.doc)
    n = len(mapped.features)
    doc["features"] = list(mapped.doc["features"]) + bodies
    try:
        bed = bed_from_json(doc, source)
    except BedError as exc:
        text = str(exc)
        for k in range(len(bodies)):
            text = text.replace(f"feature {n + k} ", f"unmapped feature {k} ")
        raise BedError(text) from None
    return Unmapped(bed, tuple(steps), n)


def _step(doc: dict[str, Any], index: int, mapped: Bed, source: str) -> Polygon:
    where = f"{source}: unmapped feature {index} (step)"
    geom = doc.get("geometry")
    extra = sorted(set(doc.get("properties", {})) - {"kind", "name"})
    if extra:
        raise BedError(f"{where}: unknown property {extra[0]!r} (allowed for a step: kind, "
                       f"name)")
    if not isinstance(geom, dict) or geom.get("type") != "Polygon":
        raise BedError(f"{where}: geometry must be a Polygon")
    try:
        rings = geom["coordinates"]
        poly = Polygon(rings[0], rings[1:])
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise BedError(f"{where}: bad coordinates ({exc})") from None
    if not poly.is_valid or poly.area <= 0:
        raise BedError(f"{where}: not a valid polygon")
    if not mapped.outline.buffer(1e-9).covers(poly):
        raise BedError(f"{where}: lies outside the outline")
    return poly
