"""The closed form reproduces the paper's Table 2 (facts of paper-model-reading.md §5)."""

import math

import numpy as np
import pytest

from raptor.footprint import paper_model as pm
from raptor.footprint import zigzag_paper
from raptor.plan import Straight, check_fits_bed

X_STAR = pm.PAPER_DESIGN


def at_star(length_m, **kw):
    return pm.evaluate(*X_STAR, length_m=length_m, width_m=2.0, **kw)


def test_geometry_at_the_paper_optimum():
    t = at_star(4.0)
    assert t.l_m == pytest.approx(0.4991, abs=5e-4)
    assert t.b_m == pytest.approx(0.4971, abs=5e-4)
    assert 2.0 / t.b_m == pytest.approx(4.024, abs=2e-3)
    assert int(t.n_rows) == 4


@pytest.mark.parametrize(("length_m", "path_m"), [(2.0, 7.089), (3.0, 11.089), (4.0, 15.089)])
def test_table2_row_transition_and_path(length_m, path_m):
    t = at_star(length_m)
    assert t.row_length_m == pytest.approx(length_m - 0.5990, abs=1e-3)
    assert t.transition_length_m == pytest.approx(0.4951, abs=1e-3)
    assert t.path_length_m == pytest.approx(path_m, abs=0.01)
    assert t.path_length_m == pytest.approx(4 * t.row_length_m + 3 * t.transition_length_m)


@pytest.mark.parametrize("length_m", [2.0, 3.0, 4.0])
def test_area_missed_level(length_m):
    assert at_star(length_m).area_missed_m2 == pytest.approx(0.186, abs=0.005)


def test_area_components_on_4x2():
    t = at_star(4.0)
    assert t.s1_m2 == pytest.approx(0.0620, abs=2e-4)
    assert t.s2_m2 == pytest.approx(-0.0748, abs=2e-4)
    assert t.s4_m2 == pytest.approx(0.0016, abs=2e-4)
    assert t.triangle_m2 == pytest.approx(0.0658, abs=2e-4)


def test_round_rule_agrees_and_differs_elsewhere():
    assert int(at_star(4.0, rows="round").n_rows) == 4
    # β where B/b = 3.6: floor gives 3 rows, round gives 4
    beta = np.linspace(0.0, 0.687, 400)
    f = pm.evaluate(0.0, 0.0, 0.0, beta, length_m=4.0, width_m=2.0).n_rows
    r = pm.evaluate(0.0, 0.0, 0.0, beta, length_m=4.0, width_m=2.0, rows="round").n_rows
    assert (r >= f).all() and (r > f).any()


def test_vectorised_equals_per_design_loop():
    rng = np.random.default_rng(7)
    lo = np.array([v[0] for v in pm.DEFAULT_BOUNDS.values()])
    hi = np.array([v[1] for v in pm.DEFAULT_BOUNDS.values()])
    X = lo + (hi - lo) * rng.random((64, 4))
    F = pm.objectives(X, length_m=4.0, width_m=2.0)
    loop = np.array([pm.objectives(x, length_m=4.0, width_m=2.0) for x in X])
    np.testing.assert_allclose(F, loop)


def test_minus_y_reading_makes_y_min_shorter():
    a = pm.evaluate(-0.15, -0.10, 0.0, 0.685, length_m=4.0, width_m=2.0).path_length_m
    b = pm.evaluate(-0.15, 0.0, 0.0, 0.685, length_m=4.0, width_m=2.0).path_length_m
    assert a < b


def test_no_triangle_when_circle_misses_line_a():
    t = pm.evaluate(0.0, 0.0, 0.0, 0.0, length_m=4.0, width_m=2.0,
                    camera=pm.Camera(0.2251, 2.5))
    assert float(t.triangle_m2) == 0.0


@pytest.mark.parametrize("length_m", [2.0, 3.0, 4.0])
def test_zigzag_motions_stay_inside_with_correct_return_rows(length_m):
    z = zigzag_paper.figures(X_STAR, length_m=length_m, width_m=2.0)
    plan = zigzag_paper.build_plan(X_STAR, length_m=length_m, width_m=2.0)
    check_fits_bed(plan, length_m, 2.0)
    rows = [m for m in plan.motions if isinstance(m, Straight) and m.row is not None]
    assert len(rows) == z.n_rows == 4
    assert rows[0].length_m == pytest.approx(z.row_length_m)
    for r in rows[1:]:
        assert r.length_m == pytest.approx(length_m - 2 * z.reach_m)
    for r, heading in zip(rows, [0.0, math.pi, 0.0, math.pi], strict=True):
        assert math.cos(r.heading_rad - heading) == pytest.approx(1.0)
    transitions = [m for m in plan.motions if isinstance(m, Straight) and m.row is None]
    assert all(t.length_m == pytest.approx(z.transition_length_m) for t in transitions)
    expected = z.path_length_m - (z.n_rows - 1) * z.reach_m
    assert plan.path_length_m == pytest.approx(expected)
    assert plan.start.x_m == 0.0 and plan.start.yaw_rad == 0.0


def test_motions_are_continuous():
    plan = zigzag_paper.build_plan(X_STAR, length_m=4.0, width_m=2.0)
    here = (plan.start.x_m, plan.start.y_m)
    for m in plan.motions:
        start = m.from_m if isinstance(m, Straight) else m.at_m
        assert start == pytest.approx(here)
        here = m.to_m if isinstance(m, Straight) else m.at_m


def test_reproduce_paper_prints_table2_digits(capsys):
    from tools import reproduce_paper

    rows = reproduce_paper.table2(seed=1, gens=1)
    for row in rows:
        ours, paper = row["ours_at_paper_design"], row["paper"]
        assert ours["s_row_m"] == pytest.approx(paper["s_row_m"], abs=1e-3)
        assert ours["s_transition_m"] == pytest.approx(paper["s_transition_m"], abs=1e-4)
        assert ours["path_m"] == pytest.approx(paper["path_m"], abs=0.01)
        assert 0 < ours["true_coverage"] < 0.9
        assert row["hypervolume"] > 0


def test_reproduce_paper_measures_the_plan_raptor_plan_evaluates():
    """Its true coverage at X* on 4 x 2 is the figure of `raptor plan --model paper --design X*
    --evaluate` (75.24 %), the zig-zag as the robot drives it; the paper's own layout (the
    reference point from the wall) is reported apart (73.97 %)."""
    from raptor.footprint.service import plan_request
    from tools import reproduce_paper

    doc = plan_request({"bed": {"length_m": 4.0, "width_m": 2.0}, "model": "paper",
                        "design": list(X_STAR), "evaluate": True})
    driven = reproduce_paper._true_coverage(X_STAR, 4.0)
    assert driven == pytest.approx(doc["true_coverage"]["coverage_fraction"], abs=1e-12)
    assert round(100 * driven, 2) == 75.24
    assert round(100 * reproduce_paper._true_coverage(X_STAR, 4.0, driven=False), 2) == 73.97


@pytest.mark.parametrize("bed", ["2x2", "3x2", "4x2"])
@pytest.mark.parametrize("beta", [0.685, 0.6, 0.45])
def test_the_paper_plan_the_robot_drives_keeps_its_body_inside_the_bed(bed, beta):
    from raptor.footprint.service import plan_request
    from raptor.footprint.sweep import RobotBody, body_violations
    from raptor.plan import plan_from_json

    length_m, width_m = (float(v) for v in bed.split("x"))
    doc = plan_request({"bed": {"length_m": length_m, "width_m": width_m}, "model": "paper",
                        "design": [-0.1499, -0.0999, 0.0002, beta]})
    assert body_violations(plan_from_json(doc), RobotBody(), margin_m=0.02) == []
