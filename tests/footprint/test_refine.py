"""The local refinement after NSGA-II, on a toy objective whose best sweep direction is not
the selected member's: it must find that direction, keep a front, and be reproducible."""

import numpy as np

from raptor.footprint.refine import SWEEP_SEED, refine

LO = np.zeros(8)
HI = np.array([1, 1, 1, 1, 3, 0.2, 1, 1], float)


def toy(rows: np.ndarray) -> np.ndarray:
    """[missed, path, time, energy]: direction 2 misses least; x0 near 0.7 helps every one."""
    out = []
    for r in np.atleast_2d(rows):
        k = int(np.floor(r[SWEEP_SEED]))
        missed = (0.5 if k != 2 else 0.0) + (r[0] - 0.7) ** 2 + 0.1 * r[6]
        time_s = 100 + 10 * r[1] + 5 * k
        out.append([missed, 0.0, time_s, 0.0])
    return np.array(out)


def pick(F: np.ndarray) -> int:
    return int(np.argmin(F[:, 0] + 1e-3 * F[:, 2]))


def test_no_budget_is_the_identity():
    X = np.array([[0.1, 0.5, 0.5, 0.5, 0.5, 0.0, 0.5, 0.5]])
    F = toy(X)
    X2, F2, n = refine(X, F, toy, pick, LO, HI, 3, 0, 4, np.random.default_rng(1), [0, 2], 0.01)
    assert n == 0 and X2 is X and F2 is F


def test_it_finds_the_better_direction_and_keeps_a_front():
    X = np.array([[0.1, 0.5, 0.5, 0.5, 0.5, 0.0, 0.9, 0.5]])   # direction 0, x0 far off
    F = toy(X)
    X2, F2, n = refine(X, F, toy, pick, LO, HI, 3, 120, 4, np.random.default_rng(1), [0, 2], 0.01)
    assert n == 120
    best = X2[pick(F2)]
    assert int(best[SWEEP_SEED]) == 2 and F2[pick(F2), 0] < 0.1 < F[0, 0]
    for i in range(len(F2)):        # non-dominated in (missed, time)
        assert not any((F2[j, [0, 2]] <= F2[i, [0, 2]]).all()
                       and (F2[j, [0, 2]] < F2[i, [0, 2]]).any() for j in range(len(F2)))
    X3, F3, _ = refine(X, F, toy, pick, LO, HI, 3, 120, 4, np.random.default_rng(1), [0, 2], 0.01)
    assert np.array_equal(X2, X3) and np.array_equal(F2, F3)


def test_the_planner_spends_the_refinement_and_still_returns_a_front():
    from dataclasses import replace

    from raptor.bed import rectangle
    from raptor.footprint.ceiling import CeilingConfig, plan_bed

    base = plan_bed(rectangle(3.0, 2.0), CeilingConfig(), pop=6, gens=1, seed=1, workers=1)
    cfg = replace(CeilingConfig(), refine_evals=24)
    res = plan_bed(rectangle(3.0, 2.0), cfg, pop=6, gens=1, seed=1, workers=1)
    assert res.evaluations >= base.evaluations + 24
    F = res.objectives[:, [0, 2]]
    assert not any((F[j] <= F[i]).all() and (F[j] < F[i]).any()
                   for i in range(len(F)) for j in range(len(F)))
    sel = res.objectives[res.selected]
    ref = base.objectives[base.selected]
    assert sel[0] <= ref[0] + 0.005 * res.visible_m2   # the rule: not worse beyond its margin


def test_a_request_asks_for_it_by_name_and_a_bad_count_names_the_key():
    import pytest

    from raptor.errors import UsageError
    from raptor.footprint.service import ceiling_config, parse_request

    req = parse_request({"bed": {"length_m": 3.0, "width_m": 2.0}, "refine": 50})
    assert req.refine_evals == 50 and ceiling_config(req).refine_evals == 50
    with pytest.raises(UsageError, match="refine"):
        parse_request({"bed": {"length_m": 3.0, "width_m": 2.0}, "refine": -1})
