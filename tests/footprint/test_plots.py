"""--plots: the bed with every feature kind, cells and connectors by role, the coverage map's
classes (seen, missed, not a target, unseeable)."""

from __future__ import annotations

import numpy as np

from raptor.bed import load_bed
from raptor.footprint import plots

PNG = b"\x89PNG\r\n\x1a\n"


def _doc():
    bed = load_bed("b2-duct-8x6").to_json()
    motions = [
        {"kind": "straight", "from_m": [0.5, 0.5], "to_m": [3.0, 0.5], "row": 0, "cell": 0,
         "role": "row"},
        {"kind": "rotate", "at_m": [3.0, 0.5], "heading_rad": 1.57, "role": "turn"},
        {"kind": "straight", "from_m": [3.0, 0.5], "to_m": [5.0, 0.5], "row": None,
         "role": "connector"},
        {"kind": "straight", "from_m": [5.0, 0.5], "to_m": [7.5, 0.5], "row": 1, "cell": 1,
         "role": "row"},
    ]
    return {"bed": {"length_m": 8.0, "width_m": 6.0}, "bed_file": bed, "motions": motions,
            "start": {"x_m": 0.5, "y_m": 0.5, "yaw_rad": 0.0}, "model": "true",
            "zigzag": {"n_rows": 2}}


def test_roles_default_as_in_old_plans():
    assert plots.motion_role({"kind": "straight", "row": 3}) == "row"
    assert plots.motion_role({"kind": "straight", "row": None}) == "transition"
    assert plots.motion_role({"kind": "rotate"}) == "turn"
    assert plots.motion_role({"kind": "straight", "row": None, "role": "CONNECTOR"}) == \
        "connector"


def test_bed_and_path_with_cells_and_connectors(tmp_path):
    doc = _doc()
    for fn, name in ((plots.bed_plot, "bed.png"), (plots.path_plot, "path.png")):
        data = fn(doc, tmp_path / name).read_bytes()
        assert data[:8] == PNG and len(data) > 10_000
    assert plots._cells_in(doc) == [0, 1]
    assert plots.plan_bed(doc).name == "b2-duct-8x6"
    assert plots.plan_bed({"bed": {"length_m": 4.0, "width_m": 2.0}}).bounds == (0, 0, 4, 2)


def test_coverage_classes():
    seen = np.array([[1, 0, 0, 1]], bool)
    target = np.array([[1, 1, 1, 0]], bool)
    unseeable = np.array([[0, 0, 1, 0]], bool)
    got = plots.classify(seen, target, unseeable)
    assert got.tolist() == [[plots.SEEN, plots.MISSED, plots.UNSEEABLE, plots.NOT_TARGET]]


def test_target_mask_leaves_out_the_duct():
    bed = load_bed("b2-duct-8x6")
    mask = plots._target_mask(bed, (60, 80), (0.0, 8.0, 0.0, 6.0))
    cell = 0.1 * 0.1
    assert abs(mask.sum() * cell - bed.target.area) < 0.1
    assert not mask[30, 40]                 # (4.05, 3.05): under the duct, not a target
