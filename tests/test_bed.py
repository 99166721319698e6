"""The raptor.bed/1 format: validation messages name the feature, derived areas, shipped beds."""

from __future__ import annotations

import copy
import json
import math
import pickle
import subprocess
import sys

import pytest
import shapely

from raptor.bed import (
    HATCH_REACH_M,
    BedError,
    FeatureKind,
    bed_from_json,
    load_bed,
    rectangle,
    shipped_beds,
)
from raptor.cli import main

BASE = {
    "schema": "raptor.bed/1", "units": "m",
    "outline": {"type": "Polygon",
                "coordinates": [[[0, 0], [10, 0], [10, 4], [6, 4], [6, 8], [0, 8], [0, 0]]]},
    "features": [
        {"geometry": {"type": "Point", "coordinates": [1.2, 1.2]},
         "properties": {"kind": "rod", "radius_m": 0.005}},
        {"geometry": {"type": "Polygon",
                      "coordinates": [[[3.5, 1], [4.5, 1], [4.5, 5], [3.5, 5], [3.5, 1]]]},
         "properties": {"kind": "obstacle", "target_below": False}},
        {"geometry": {"type": "Polygon",
                      "coordinates": [[[0.6, 0.6], [1.2, 0.6], [1.2, 1.2], [0.6, 1.2],
                                       [0.6, 0.6]]]},
         "properties": {"kind": "hatch"}},
    ],
}


def doc(**changes):
    d = copy.deepcopy(BASE)
    d.update(changes)
    return d


def square(x0, y0, x1, y1):
    return {"type": "Polygon",
            "coordinates": [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]}


def with_feature(geometry, **props):
    d = doc()
    d["features"].append({"geometry": geometry, "properties": props})
    return d, len(d["features"]) - 1


def refused(d) -> str:
    with pytest.raises(BedError) as info:
        bed_from_json(d, "t.json")
    message = str(info.value)
    assert "\n" not in message and message.startswith("t.json: ")
    return message


def test_the_issue_example_loads_with_the_areas_it_implies():
    bed = bed_from_json(BASE, "issue")
    assert bed.name == "issue"
    assert bed.outline.area == pytest.approx(64.0)
    assert bed.floor.area == pytest.approx(64.0 - 0.36)
    assert bed.target.area == pytest.approx(64.0 - 0.36 - 4.0)
    rod_disc = bed.features[0].footprint.area
    assert rod_disc >= math.pi * 0.005 ** 2   # circumscribed: never smaller than the rod
    # the example's rod stands on the hatch's corner: a quarter of its disc is in the hatch
    assert bed.free.area == pytest.approx(64.0 - 0.36 - 4.0 - 0.75 * rod_disc, abs=1e-9)
    assert bed.openings.area == pytest.approx(0.36)
    assert [f.kind for f in bed.hatches] == [FeatureKind.HATCH]
    assert bed.shadows.is_empty


def test_unclosed_ring_names_the_ring():
    d = doc()
    d["outline"]["coordinates"][0] = d["outline"]["coordinates"][0][:-1]
    assert "outline ring 0: ring is not closed" in refused(d)


def test_self_intersecting_outline_and_feature():
    d = doc(outline={"type": "Polygon",
                     "coordinates": [[[0, 0], [4, 4], [4, 0], [0, 4], [0, 0]]]})
    assert "outline: invalid polygon (Self-intersection" in refused(d)
    d, i = with_feature({"type": "Polygon",
                         "coordinates": [[[7, 1], [8, 2], [8, 1], [7, 2], [7, 1]]]},
                        kind="keepout")
    assert f"feature {i} (keepout): invalid polygon (Self-intersection" in refused(d)


def test_feature_outside_the_outline():
    d, i = with_feature(square(8, 5, 9, 6), kind="obstacle")   # in the L's missing corner
    assert f"feature {i} (obstacle): lies outside the outline" in refused(d)
    d, i = with_feature({"type": "Point", "coordinates": [9.998, 1.0]}, kind="rod",
                        radius_m=0.005)
    assert f"feature {i} (rod): lies outside the outline" in refused(d)


def test_unknown_kind_and_property():
    d, i = with_feature(square(7, 1, 8, 2), kind="duct")
    assert f"feature {i}: unknown kind 'duct'" in refused(d)
    d, i = with_feature(square(7, 1, 8, 2), kind="obstacle", target_bellow=True)
    assert f"feature {i} (obstacle): unknown property 'target_bellow'" in refused(d)
    d, i = with_feature(square(7, 1, 8, 2), kind="keepout", target_below=True)
    assert f"feature {i} (keepout): unknown property 'target_below'" in refused(d)


def test_negative_and_zero_radius():
    d, i = with_feature({"type": "Point", "coordinates": [2, 2]}, kind="rod", radius_m=-0.01)
    assert refused(d).endswith(f"feature {i} (rod): negative radius_m -0.01")
    d, i = with_feature({"type": "Point", "coordinates": [2, 2]}, kind="rod", radius_m=0)
    assert f"feature {i} (rod): radius_m must be > 0" in refused(d)


def test_geometry_must_match_the_kind():
    d, i = with_feature(square(7, 1, 8, 2), kind="rod")
    assert f"feature {i} (rod): a rod's geometry must be a Point" in refused(d)
    d, i = with_feature({"type": "Point", "coordinates": [2, 2]}, kind="void")
    assert f"feature {i} (void): a void's geometry must be a Polygon" in refused(d)


def test_no_admissible_pose():
    d = doc(outline=square(0, 0, 0.5, 3), features=[])   # narrower than the turning disc
    assert "no admissible pose" in refused(d)
    with pytest.raises(BedError, match="no admissible pose"):
        rectangle(0.55, 0.55)
    # a bed big enough, but filled with rods too dense for the body to turn anywhere
    d = doc(outline=square(0, 0, 2, 2), features=[
        {"geometry": {"type": "Point", "coordinates": [0.2 + 0.4 * i, 0.2 + 0.4 * j]},
         "properties": {"kind": "rod"}} for i in range(5) for j in range(5)])
    assert "no admissible pose" in refused(d)


def test_unreachable_hatch_names_it():
    # a hatch in a corner ringed by rods: no pose turns within reach of it
    rods = [{"geometry": {"type": "Point", "coordinates": [x, y]}, "properties": {"kind": "rod"}}
            for x, y in ((0.35, 1.15), (0.75, 1.15), (1.15, 1.15), (1.15, 0.75), (1.15, 0.35))]
    hatch = {"geometry": square(0.1, 0.1, 0.7, 0.7), "properties": {"kind": "hatch"}}
    d = doc(outline=square(0, 0, 6, 6), features=[*rods, hatch])
    message = refused(d)
    assert "feature 5 (hatch): unreachable" in message
    assert f"at most {HATCH_REACH_M:g} m" in message


def test_schema_units_and_unknown_keys():
    assert "schema: must be 'raptor.bed/1'" in refused(doc(schema="raptor.bed/2"))
    assert "units: must be 'm'" in refused(doc(units="mm"))
    assert "unknown key 'extras'" in refused(doc(extras=1))
    assert "must lie in [0, 100]" in refused(doc(outline=square(-1, 0, 4, 2), features=[]))


def test_winding_and_number_types_do_not_change_the_hash():
    a = bed_from_json(BASE)
    d = doc(name="renamed")
    d["outline"]["coordinates"][0] = [[float(x), float(y)]
                                      for x, y in reversed(d["outline"]["coordinates"][0])]
    b = bed_from_json(d)
    assert a.hash == b.hash and a == b and b.name == "renamed"
    d["features"][0]["properties"]["radius_m"] = 0.006
    assert bed_from_json(d).hash != a.hash


def test_outline_holes_are_voids():
    d = doc(outline={"type": "Polygon", "coordinates": [
        [[0, 0], [6, 0], [6, 4], [0, 4], [0, 0]],
        [[2, 1], [2, 3], [3, 3], [3, 1], [2, 1]]]}, features=[])
    bed = bed_from_json(d)
    assert bed.floor.area == pytest.approx(22.0)
    assert bed.openings.area == pytest.approx(2.0)
    assert bed.forbidden.contains(bed.outline_holes[0].centroid)
    assert bed.canonical_json == json.dumps(bed.to_json(), sort_keys=True, separators=(",", ":"))


def test_rectangle_is_the_equivalent_file():
    bed = rectangle(4, 2)
    assert bed.name == "4x2" and bed.bounds == (0.0, 0.0, 4.0, 2.0)
    assert bed.length_m == 4.0 and bed.width_m == 2.0
    assert bed.hash == load_bed("b0-paper-4x2").hash


@pytest.mark.parametrize(("name", "target_m2", "n_rods", "n_hatches"), [
    ("b0-paper-4x2", 8.0, 0, 0), ("b1-rods-4x2", 8.0, 2, 0), ("b2-duct-8x6", 44.0, 4, 0),
    ("b3-l-shape", 64.0 - 0.36, 12, 1), ("b4-office-20x12", 240 - 12.8 - 0.72, 196, 2)])
def test_shipped_beds(name, target_m2, n_rods, n_hatches):
    bed = load_bed(name)
    assert bed.name == name
    assert bed.target.area == pytest.approx(target_m2, abs=1e-6)
    assert len(bed.of_kind(FeatureKind.ROD)) == n_rods
    assert len(bed.hatches) == n_hatches
    assert all(f.radius_m == 0.005 for f in bed.of_kind(FeatureKind.ROD))


def test_shipped_bed_areas_match_the_reference():
    assert load_bed("b3-l-shape").outline.area == pytest.approx(64.0)
    b4 = load_bed("b4-office-20x12")
    assert b4.free.area == pytest.approx(220.7, abs=0.05)       # the reference's 220.7 m²
    assert b4.turn_space().area == pytest.approx(142.5, abs=0.3)  # its 2 cm raster C_turn
    assert len(b4.of_kind(FeatureKind.KEEPOUT)) == 8
    duct = b4.of_kind(FeatureKind.OBSTACLE)[0]
    assert not duct.target_below and duct.geometry.bounds == (2.0, 5.6, 18.0, 6.4)
    assert load_bed("b2-duct-8x6").turn_space().area == pytest.approx(33.4, abs=0.6)


def test_shipped_files_are_what_the_generator_makes():
    from tools.make_beds import main as make_beds
    assert make_beds(["--check"]) == 0
    assert shipped_beds() == ["b0-paper-4x2", "b1-rods-4x2", "b2-duct-8x6", "b3-l-shape",
                              "b4-office-20x12"]


def test_load_bed_by_path_and_errors(tmp_path):
    p = tmp_path / "mine.json"
    p.write_text(json.dumps(BASE))
    assert load_bed(p).name == "mine"
    p.write_text("{")
    with pytest.raises(BedError, match=r"mine.json: not JSON"):
        load_bed(p)
    with pytest.raises(BedError, match=r"cannot read"):
        load_bed(tmp_path / "missing.json")
    with pytest.raises(BedError, match=r"no shipped bed of that name \(shipped: b0-paper-4x2"):
        load_bed("b9-nothing")


def test_bed_check_command(capsys, tmp_path):
    assert main(["bed", "check", "b3-l-shape"]) == 0
    out = capsys.readouterr().out
    assert "target 63.640 m²" in out and "12 rod" in out and "1 hatch" in out
    assert load_bed("b3-l-shape").hash in out
    d, i = with_feature({"type": "Point", "coordinates": [2, 2]}, kind="rod", radius_m=-0.01)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    assert main(["bed", "check", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"raptor bed: error: {p}: feature {i} (rod): negative radius_m -0.01"


def test_bed_check_process_exit_code(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "raptor", "bed", "check", "nope"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_target_below_shadows_and_names():
    d = doc()
    d["features"][1]["properties"]["target_below"] = True      # a high duct: look under it
    d["features"].append({"geometry": square(7, 1, 8, 3),
                          "properties": {"kind": "keepout", "beacon_shadow": True,
                                         "name": "troffer"}})
    bed = bed_from_json(d)
    assert bed.target.area == pytest.approx(64.0 - 0.36)       # duct and keep-out stay target
    assert bed.shadows.area == pytest.approx(2.0)
    assert bed.features[3].name == "troffer" and bed.features[3].label == "feature 3 (keepout)"
    assert bed.forbidden.contains(shapely.Point(7.5, 2.0))
    assert not bed.free.contains(shapely.Point(4.0, 3.0))      # still no body on the duct
    bad = doc()
    bad["features"][0]["properties"]["beacon_shadow"] = "yes"
    assert "feature 0 (rod): beacon_shadow must be true or false" in refused(bad)


def test_a_bed_pickles_with_its_cache():
    """Planner worker processes receive beds by pickle."""
    bed = load_bed("b3-l-shape")
    free = bed.free.area
    again = pickle.loads(pickle.dumps(bed))
    assert again == bed and again.free.area == free and again.hash == bed.hash
