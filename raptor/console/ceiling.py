"""The ceiling a plan was made for, as the page draws it: outline, openings, rods, obstacles, cells.

A bed plan (``raptor plan --bed-file``) carries its bed (``bed_file``, the canonical
``raptor.bed/1`` document) and its cell decomposition (``cells``: each cell's outline). The page
needs only rings of points, so :func:`ceiling_view` turns them into::

    {"name": "b3-l-shape",
     "outline": [[[x, y], ...], ...],          # the boundary, then the outline's own holes
     "features": [{"kind": "hatch", "name": "hatch", "rings": [[[x, y], ...]]},
                  {"kind": "rod", "at": [x, y], "radius_m": 0.005}, ...],
     "cells": [{"index": 0, "ring": [[x, y], ...]}, ...]}

Cell outlines come from a raster (a point every centimetre along each side): they are
simplified to :data:`CELL_TOLERANCE_M`, which a page drawing a 10 m ceiling on 1000 pixels cannot
show. Anything malformed (a plan written by hand) gives ``None`` or leaves that item out: the
page then draws the bounding rectangle it always drew. The plan itself was checked where it was
loaded; this is only the picture.
"""

from __future__ import annotations

import math
from typing import Any

#: how far a drawn cell outline may stray from the planned one, m
CELL_TOLERANCE_M = 0.005


def _xy(p: Any) -> list[float] | None:
    if (isinstance(p, list | tuple) and len(p) >= 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in p[:2])):
        return [round(float(p[0]), 4), round(float(p[1]), 4)]
    return None


def _ring(points: Any) -> list[list[float]] | None:
    if not isinstance(points, list) or len(points) < 3:
        return None
    ring = [_xy(p) for p in points]
    return None if any(p is None for p in ring) else ring  # type: ignore[return-value]


def _rings(coords: Any) -> list[list[list[float]]] | None:
    if not isinstance(coords, list) or not coords:
        return None
    rings = [_ring(r) for r in coords]
    return None if any(r is None for r in rings) else rings  # type: ignore[return-value]


def _feature(f: Any) -> dict[str, Any] | None:
    if not isinstance(f, dict):
        return None
    geom, props = f.get("geometry"), f.get("properties")
    if not isinstance(geom, dict) or not isinstance(props, dict):
        return None
    kind = props.get("kind")
    if not isinstance(kind, str):
        return None
    out: dict[str, Any] = {"kind": kind}
    if isinstance(props.get("name"), str):
        out["name"] = props["name"]
    if props.get("beacon_shadow") is True:
        out["beacon_shadow"] = True
    if geom.get("type") == "Point":
        at = _xy(geom.get("coordinates"))
        radius = props.get("radius_m", 0.005)
        if at is None or not isinstance(radius, int | float) or isinstance(radius, bool):
            return None
        return {**out, "at": at, "radius_m": float(radius)}
    rings = _rings(geom.get("coordinates")) if geom.get("type") == "Polygon" else None
    return None if rings is None else {**out, "rings": rings}


def _cell(c: Any) -> dict[str, Any] | None:
    from shapely.geometry import Polygon

    if not isinstance(c, dict) or not isinstance(c.get("index"), int):
        return None
    ring = _ring(c.get("polygon"))
    if ring is None:
        return None
    simple = Polygon(ring).simplify(CELL_TOLERANCE_M, preserve_topology=True)
    if isinstance(simple, Polygon) and not simple.is_empty:
        ring = [[round(x, 4), round(y, 4)] for x, y in simple.exterior.coords]
    return {"index": c["index"], "ring": ring}


def ceiling_view(doc: dict[str, Any]) -> dict[str, Any] | None:
    """The drawing of ``doc``'s bed and cells, or None for a plan without a bed file."""
    bed = doc.get("bed_file")
    if not isinstance(bed, dict):
        return None
    outline = bed.get("outline")
    rings = _rings(outline.get("coordinates")) if isinstance(outline, dict) else None
    if rings is None:
        return None
    features = _list(bed.get("features"))
    cells = _list(doc.get("cells"))
    return {"name": bed.get("name") if isinstance(bed.get("name"), str) else None,
            "outline": rings,
            "features": [f for f in map(_feature, features) if f is not None],
            "cells": [c for c in map(_cell, cells) if c is not None]}


def _list(value: object) -> list[Any]:
    """A JSON array, or an empty one for anything else."""
    return value if isinstance(value, list) else []
