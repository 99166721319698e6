"""pymoo NSGA-II / MOEA/D on the closed form: determinism, raw-unit fronts, selection rules."""

import numpy as np
import pytest

from raptor.errors import UsageError
from raptor.footprint import optimise
from raptor.footprint.paper_model import DEFAULT_BOUNDS


@pytest.fixture(scope="module")
def problem():
    return optimise.PaperProblem(length_m=4.0, width_m=2.0)


@pytest.mark.parametrize("algorithm", ["nsga2", "moead"])
def test_same_seed_same_front_other_seed_differs(problem, algorithm):
    a = optimise.optimise(problem, algorithm=algorithm, pop=40, gens=12, seed=5)
    b = optimise.optimise(problem, algorithm=algorithm, pop=40, gens=12, seed=5)
    c = optimise.optimise(problem, algorithm=algorithm, pop=40, gens=12, seed=6)
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.F, b.F)
    assert a.F.shape != c.F.shape or not np.array_equal(a.F, c.F)


@pytest.mark.parametrize("algorithm", ["nsga2", "moead"])
def test_front_is_raw_units_non_dominated_and_in_bounds(problem, algorithm):
    res = optimise.optimise(problem, algorithm=algorithm, pop=60, gens=30, seed=1)
    np.testing.assert_allclose(res.F, problem.evaluate(res.X, return_values_of=["F"]))
    lo = np.array([v[0] for v in DEFAULT_BOUNDS.values()])
    hi = np.array([v[1] for v in DEFAULT_BOUNDS.values()])
    assert np.all((res.X - lo >= -1e-12) & (hi - res.X >= -1e-12))
    for f in res.F:
        dominated_by = np.all(f - res.F >= 0, axis=1) & np.any(f - res.F > 0, axis=1)
        assert not dominated_by.any()
    # it reaches the paper's four-row plateau: ~15 m of path for well under 1 m² missed
    near = res.F[(res.F[:, 0] < 0.5)]
    assert len(near) and near[:, 1].min() < 15.3
    assert res.n_eval >= 60 * 30 * 0.9


def test_progress_reports_every_generation(problem):
    seen = []
    optimise.optimise(problem, pop=20, gens=7, seed=1, progress=seen.append)
    assert len(seen) == 7 and seen[-1] == 1.0 and seen == sorted(seen)


F = np.array([[0.0, 10.0], [0.1, 5.0], [0.5, 4.0], [2.0, 3.9]])


def test_selection_rules():
    assert optimise.select(F, "min-area") == 0
    assert optimise.select(F, "max-coverage") == 0
    assert optimise.select(F, "min-path") == 3
    assert optimise.select(F, "knee") == 1
    assert optimise.select(F, "min-area", max_path_m=6.0) == 1
    assert optimise.select(F, "knee", max_path_m=4.5) in (2, 3)
    with pytest.raises(UsageError, match="max_path_m"):
        optimise.select(F, "knee", max_path_m=1.0)


def test_hypervolume_against_a_hand_computed_value():
    hv = optimise.hypervolume(np.array([[1.0, 3.0], [2.0, 1.0]]), (4.0, 4.0))
    assert hv == pytest.approx(3 * 1 + 2 * 2)


def test_true_model_same_seed_same_front_on_one_or_two_workers():
    from raptor.footprint.service import plan_request

    request = {"bed": {"length_m": 3.0, "width_m": 2.0}, "model": "true", "pop": 12,
               "gens": 2, "seed": 9}
    one = plan_request({**request, "workers": 1})
    two = plan_request({**request, "workers": 2})
    assert one["front"] == two["front"]
    assert one["motions"] == two["motions"]
