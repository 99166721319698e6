"""Regenerate the benchmark beds shipped in ``raptor/beds/`` (``raptor.bed/1``).

    python -m tools.make_beds            # write every bed
    python -m tools.make_beds --check    # exit 1 if a committed file differs from what this makes

B0 the paper's empty 4 × 2 bed; B1 4 × 2 with two rods on its middle line; B2 8 × 6 with a
1 × 4 m low duct (an obstacle hiding the panels below it) on four trapeze rods 50 mm off its long
sides; B3 an L-shaped 64 m² outline with twelve sparse rods and a hatch; B4 a 20 × 12 m office:
the 1.2 m hanger lattice from (0.6, 0.6) (170 rods), a duct [2, 18] × [5.6, 6.4] on trapeze rods
every 2.4 m (14), an elevated 300 mm cable tray along x = 15 whose rod pairs stand 25 mm outside
its rails every 1.5 m (12; it crosses over the duct at y = 6, which carries it there), eight
0.6 × 1.2 m troffers centred in lattice cells (keep-outs) and two 0.6 × 0.6 m hatches centred in
lattice cells in opposite corners. Rods are 5 mm in radius. Every bed is validated by
:func:`raptor.bed.bed_from_json` before it is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from raptor.bed import SCHEMA, bed_from_json

OUT = Path(__file__).resolve().parent.parent / "raptor" / "beds"
ROD_R_M = 0.005


def _r(v: float) -> float:
    return round(v, 6)


def rect(x0: float, y0: float, x1: float, y1: float) -> dict[str, Any]:
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
    return {"type": "Polygon", "coordinates": [[[_r(x), _r(y)] for x, y in ring]]}


def rod(x: float, y: float, name: str | None = None) -> dict[str, Any]:
    props: dict[str, Any] = {"kind": "rod", "radius_m": ROD_R_M}
    if name:
        props["name"] = name
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [_r(x), _r(y)]},
            "properties": props}


def area(kind: str, geometry: dict[str, Any], name: str, **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry,
            "properties": {"kind": kind, "name": name, **props}}


def bed(name: str, outline: list[list[float]], features: list[dict[str, Any]]) -> dict[str, Any]:
    return {"schema": SCHEMA, "units": "m", "name": name,
            "outline": {"type": "Polygon", "coordinates": [outline]}, "features": features}


def b0() -> dict[str, Any]:
    return bed("b0-paper-4x2", [[0, 0], [4, 0], [4, 2], [0, 2], [0, 0]], [])


def b1() -> dict[str, Any]:
    return bed("b1-rods-4x2", [[0, 0], [4, 0], [4, 2], [0, 2], [0, 0]],
               [rod(1.4, 1.0), rod(2.6, 1.0)])


def b2() -> dict[str, Any]:
    feats = [area("obstacle", rect(3.5, 1.0, 4.5, 5.0), "duct", target_below=False)]
    feats += [rod(x, y, "duct trapeze") for y in (1.5, 4.5) for x in (3.45, 4.55)]
    return bed("b2-duct-8x6", [[0, 0], [8, 0], [8, 6], [0, 6], [0, 0]], feats)


def b3() -> dict[str, Any]:
    rods = [(x, y) for y in (1.2, 3.6) for x in (1.2, 3.6, 6.0, 8.4)]
    rods += [(1.2, 6.0), (3.6, 6.0), (4.8, 6.0), (2.4, 7.2)]
    feats = [rod(x, y) for x, y in rods]
    feats.append(area("hatch", rect(9.0, 2.1, 9.6, 2.7), "hatch"))
    outline = [[0, 0], [10, 0], [10, 4], [6, 4], [6, 8], [0, 8], [0, 0]]
    return bed("b3-l-shape", outline, feats)


def b4() -> dict[str, Any]:
    pitch = 1.2
    feats = [rod(0.6 + pitch * i, 0.6 + pitch * j, "hanger")
             for j in range(10) for i in range(17)]
    feats.append(area("obstacle", rect(2.0, 5.6, 18.0, 6.4), "duct", target_below=False))
    feats += [rod(2.8 + 2.4 * k, y, "duct trapeze") for k in range(7) for y in (5.55, 6.45)]
    feats += [rod(x, y, "tray rod") for y in (1.5, 3.0, 4.5, 7.5, 9.0, 10.5)
              for x in (14.825, 15.175)]
    troffers = [(x, y) for y in (2.4, 9.6) for x in (3.6, 7.2, 10.8, 18.0)]
    feats += [area("keepout", rect(x - 0.3, y - 0.6, x + 0.3, y + 0.6), f"troffer {k}")
              for k, (x, y) in enumerate(troffers)]
    feats += [area("hatch", rect(x - 0.3, y - 0.3, x + 0.3, y + 0.3), name)
              for name, (x, y) in (("hatch SW", (1.2, 1.2)), ("hatch NE", (19.2, 10.8)))]
    return bed("b4-office-20x12", [[0, 0], [20, 0], [20, 12], [0, 12], [0, 0]], feats)


BEDS = {"b0-paper-4x2": b0, "b1-rods-4x2": b1, "b2-duct-8x6": b2, "b3-l-shape": b3,
        "b4-office-20x12": b4}


def render(doc: dict[str, Any]) -> str:
    """One feature per line: diffable, and what is committed."""
    head = {k: v for k, v in doc.items() if k != "features"}
    lines = [json.dumps(f, separators=(", ", ": ")) for f in doc["features"]]
    text = json.dumps(head, separators=(", ", ": "))[:-1]
    body = ",\n  ".join(lines)
    return f'{text}, "features": [\n  {body}\n]}}\n' if lines else f'{text}, "features": []}}\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="compare with the committed files instead of writing them")
    args = parser.parse_args(argv)
    stale = []
    for name, make in BEDS.items():
        doc = make()
        bed_from_json(doc, name)
        text = render(doc)
        path = OUT / f"{name}.json"
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(name)
        else:
            path.write_text(text)
            print(f"wrote {path.relative_to(OUT.parent.parent)} ({len(doc['features'])} features)")
    if stale:
        print(f"stale: {', '.join(stale)} (run python -m tools.make_beds)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
