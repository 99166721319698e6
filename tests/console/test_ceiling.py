"""The console's picture of a bed plan's ceiling (raptor/console/ceiling.py): what a real bed file
and cell list become, and that a plan without a bed (or a broken one) draws the rectangle."""

from __future__ import annotations

from raptor.bed import load_bed
from raptor.console.ceiling import ceiling_view
from raptor.console.designs import summary


def _plan_of(bed_name: str) -> dict:
    bed = load_bed(bed_name)
    # a cell outline as the planner writes it: a point every centimetre along its sides
    side = [[0.3 + 0.01 * i, 0.3] for i in range(371)]
    ring = [*side, [4.0, 3.7], [0.3, 3.7], [0.3, 0.3]]
    return {"bed": {"length_m": bed.length_m, "width_m": bed.width_m, "name": bed.name,
                    "hash": bed.hash},
            "bed_file": bed.to_json(), "cells": [{"index": 0, "polygon": ring}],
            "start": {"x_m": 1, "y_m": 1, "yaw_rad": 0}, "motions": []}


def test_a_bed_plan_gives_outline_features_and_simplified_cells():
    view = summary(_plan_of("b3-l-shape"))["ceiling"]
    assert view["name"] == "b3-l-shape"
    assert len(view["outline"]) == 1 and len(view["outline"][0]) == 7  # the L, closed
    kinds = [f["kind"] for f in view["features"]]
    assert kinds.count("rod") == 12 and kinds.count("hatch") == 1
    rod = next(f for f in view["features"] if f["kind"] == "rod")
    assert rod["radius_m"] == 0.005 and len(rod["at"]) == 2
    hatch = next(f for f in view["features"] if f["kind"] == "hatch")
    assert hatch["name"] == "hatch" and len(hatch["rings"][0]) == 5
    (cell,) = view["cells"]
    assert cell["index"] == 0 and len(cell["ring"]) == 5  # 375 points -> the 4 corners, closed


def test_obstacles_keepouts_and_an_outline_hole_are_kept():
    view = ceiling_view(_plan_of("b4-office-20x12"))
    assert view is not None
    kinds = [f["kind"] for f in view["features"]]
    assert (kinds.count("rod"), kinds.count("keepout"), kinds.count("hatch"),
            kinds.count("obstacle")) == (196, 8, 2, 1)
    doc = _plan_of("b1-rods-4x2")
    hole = [[1.8, 0.2], [2.2, 0.2], [2.2, 0.4], [1.8, 0.4], [1.8, 0.2]]
    doc["bed_file"]["outline"]["coordinates"].append(hole)
    assert ceiling_view(doc)["outline"][1] == hole


def test_no_bed_file_or_a_broken_one_draws_the_rectangle():
    doc = _plan_of("b3-l-shape")
    assert ceiling_view({k: v for k, v in doc.items() if k != "bed_file"}) is None
    assert ceiling_view({**doc, "bed_file": {"outline": {"coordinates": "no"}}}) is None
    broken = {**doc, "cells": [{"index": "a"}, {"index": 1, "polygon": [[0, 0]]}]}
    assert ceiling_view(broken)["cells"] == []
