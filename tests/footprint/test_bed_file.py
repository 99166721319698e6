"""`raptor plan --bed-file FILE|NAME` and bed documents in plan requests: a shipped name or a
path; an invalid bed is one line naming the feature, exit 2, before any work."""

from __future__ import annotations

import json

import pytest

from raptor.bed import load_bed
from raptor.cli import main
from raptor.errors import UsageError
from raptor.footprint import ceiling, service
from raptor.plan import plan_from_json

ROD = {"geometry": {"type": "Point", "coordinates": [1.4, 1.0]},
       "properties": {"kind": "rod", "radius_m": -0.01}}


def _bed(features=(), length_m=4, width_m=2):
    L, B = length_m, width_m
    return {"schema": "raptor.bed/1", "units": "m", "name": "t",
            "outline": {"type": "Polygon",
                        "coordinates": [[[0, 0], [L, 0], [L, B], [0, B], [0, 0]]]},
            "features": list(features)}


def test_bed_lxb_plans_exactly_as_the_equivalent_bed_file(tmp_path, capsys):
    """``--bed 2x2`` is the bed file of that empty rectangle: the same ceiling planner, the
    same front and motions, the plan naming the same bed (only the file's name differs)."""
    path = tmp_path / "my-room.json"
    path.write_text(json.dumps({**_bed(length_m=2, width_m=2), "name": "my-room"}))
    argv = ["plan", "--pop", "8", "--gens", "2", "--workers", "1", "--quiet"]
    assert main([*argv, "--bed", "2x2", "--out", str(tmp_path / "a.json")]) == 0
    assert "model: ceiling   bed: 2x2" in capsys.readouterr().out
    assert main([*argv, "--bed-file", str(path), "--out", str(tmp_path / "b.json")]) == 0
    a, b = (json.loads((tmp_path / n).read_text()) for n in ("a.json", "b.json"))
    assert a["model"] == b["model"] == "ceiling"
    for key in ("start", "motions", "front", "design", "objectives", "selection", "cells",
                "predicted"):
        assert a[key] == b[key], key
    ra, rb = plan_from_json(a).bed_ref, plan_from_json(b).bed_ref
    assert ra is not None and rb is not None and ra.hash == rb.hash
    assert (ra.name, rb.name) == ("2x2", "my-room")
    assert {k: v for k, v in a["bed_file"].items() if k != "name"} == \
        {k: v for k, v in b["bed_file"].items() if k != "name"}


def test_request_bed_is_the_rectangle_bed_file_for_the_ceiling_planner():
    req = service.parse_request({"bed": {"length_m": 3, "width_m": 2}})
    assert req.model == "ceiling" and req.bed_file is not None
    assert req.bed_file.hash == service.parse_request({"bed_file": _bed(length_m=3)}).bed_file.hash
    assert (req.pop, req.gens) == ceiling.default_budget(req.bed_file)
    paper = service.parse_request({"bed": {"length_m": 3, "width_m": 2}, "model": "paper"})
    assert paper.bed_file is None and (paper.pop, paper.gens) == service.DEFAULT_BUDGET
    with pytest.raises(UsageError) as info:
        service.parse_request({"bed": {"length_m": 0.5, "width_m": 2}})
    assert info.value.option == "bed" and "no admissible pose" in str(info.value)


def test_shipped_empty_bed_plans_as_the_rectangle(tmp_path, capsys):
    argv = ["plan", "--model", "paper", "--pop", "20", "--gens", "3", "--quiet"]
    assert main([*argv, "--bed-file", "b0-paper-4x2", "--out", str(tmp_path / "a.json")]) == 0
    assert main([*argv, "--bed", "4x2", "--out", str(tmp_path / "b.json")]) == 0
    a, b = (json.loads((tmp_path / n).read_text()) for n in ("a.json", "b.json"))
    assert b["bed"] == {"length_m": 4.0, "width_m": 2.0}
    assert {k: a["bed"][k] for k in ("length_m", "width_m")} == b["bed"]
    assert a["front"] == b["front"] and a["motions"] == b["motions"]
    ref = plan_from_json(a).bed_ref                 # the plan names the bed it was made for
    assert ref is not None and ref.hash == load_bed("b0-paper-4x2").hash
    assert ref.bed().name == "b0-paper-4x2" and "bed_file" not in b


@pytest.mark.parametrize(("doc", "words"), [
    (_bed([ROD]), "--bed-file: " + "{path}: feature 0 (rod): negative radius_m"),
    ({**_bed(), "schema": "raptor.bed/9"}, "--bed-file: {path}: schema"),
    ("not json", "--bed-file: {path}: not JSON"),
])
def test_invalid_bed_file_is_one_line_exit_2(tmp_path, capsys, doc, words):
    path = tmp_path / "bed.json"
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    assert main(["plan", "--model", "true", "--bed-file", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("raptor plan: error: " + words.format(path=path))


def test_unknown_bed_name_and_both_bed_options_are_refused(capsys):
    assert main(["plan", "--bed-file", "b9-nowhere"]) == 2
    err = capsys.readouterr().err
    assert "--bed-file: b9-nowhere: no such file and no shipped bed" in err
    assert "b3-l-shape" in err
    assert main(["plan", "--bed", "4x2", "--bed-file", "b0-paper-4x2"]) == 2
    assert "not both" in capsys.readouterr().err


def test_request_bed_file_is_validated_naming_the_feature():
    with pytest.raises(UsageError) as info:
        service.parse_request({"bed_file": _bed([ROD])})
    assert info.value.option == "bed_file"
    assert str(info.value).startswith("bed_file: feature 0 (rod): negative radius_m")
    with pytest.raises(UsageError, match="not both"):
        service.parse_request({"bed_file": _bed(), "bed": {"length_m": 4, "width_m": 2}})
    req = service.parse_request({"bed_file": _bed()})
    assert (req.length_m, req.width_m) == (4.0, 2.0) and req.bed_file is not None


def test_a_bed_with_features_is_planned_by_the_ceiling_planner(tmp_path, capsys):
    out = tmp_path / "plan.json"
    argv = ["plan", "--bed-file", "b1-rods-4x2", "--pop", "8", "--gens", "2",
            "--workers", "1", "--quiet", "--max-time", "400", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "model: ceiling   bed: b1-rods-4x2" in text and "ceiling: " in text
    doc = json.loads(out.read_text())
    plan = plan_from_json(doc)
    assert plan.bed_ref is not None and plan.bed_ref.hash == load_bed("b1-rods-4x2").hash
    assert doc["model"] == "ceiling" and doc["cells"] and doc["selection"]["rule"] == "quickest"
    assert doc["selection"]["max_time_s"] == 400
    assert doc["objectives"]["time_s"] <= 400
    assert all(p["objectives"]["time_s"] > 0 for p in doc["front"])
    assert doc["predicted"]["time_s"] > 0
    assert any(m.get("role") for m in doc["motions"])


@pytest.mark.parametrize(("model", "words"), [
    ("paper", "the paper model"), ("true", "the single-cell true-model zig-zag")])
def test_the_comparison_models_refuse_a_bed_with_features(capsys, model, words):
    assert main(["plan", "--bed-file", "b1-rods-4x2", "--model", model]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"raptor plan: error: --model: {words} plans "
                                               "an empty rectangle only")
