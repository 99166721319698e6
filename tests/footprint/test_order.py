"""Connectors (shortest paths in the turning C-space) and the cell-order GTSP."""

import itertools
import math

import numpy as np
import pytest
from shapely.geometry import LineString

from raptor.bed import load_bed
from raptor.footprint.cspace import CSpace
from raptor.footprint.order import (
    Roadmap,
    _held_karp,
    _local_search,
    _moves,
    _viterbi,
    _viterbi_batch,
    solve_order,
)
from raptor.footprint.sweep import RobotBody


def _space(name: str) -> CSpace:
    return CSpace.of(load_bed(name), RobotBody(), 0.03, 0.02)


def _points_in(cs: CSpace, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = cs.turn.bounds
    out = []
    while len(out) < n:
        p = rng.uniform((x0, y0), (x1, y1), (64, 2))
        out.extend(p[cs.contains_turn(p)])
    return np.array(out[:n])


def _roadmap(cs: CSpace, rods: bool) -> Roadmap:
    return Roadmap(cs.turn, cs.turn_base, cs.rod_octagons) if rods else Roadmap(cs.turn)


@pytest.mark.parametrize("rods", [False, True], ids=["geos", "rod-octagons"])
@pytest.mark.parametrize("name", ["b2-duct-8x6", "b3-l-shape",
                                  pytest.param("b4-office-20x12", marks=pytest.mark.slow)])
def test_connectors_never_cross_a_hole_a_void_or_an_obstacle(name, rods):
    cs = _space(name)
    rm = _roadmap(cs, rods)
    pts = _points_in(cs, 12 if name.startswith("b4") else 16, seed=3)
    need = cs.turn_radius_m - 1e-6
    forbidden = cs.bed.forbidden
    checked = 0
    for i, j in itertools.combinations(range(len(pts)), 2):
        if (i + j) % 3:
            continue
        path = rm.path(tuple(pts[i]), tuple(pts[j]))
        line = LineString(path)
        # the body's circle along the whole polyline stays clear of everything forbidden
        assert line.distance(forbidden) >= need
        assert rm.distances(pts[i:i + 1], pts[j:j + 1])[0, 0] == pytest.approx(line.length)
        assert line.length >= math.dist(pts[i], pts[j]) - 1e-9
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("name", ["b1-rods-4x2", "b3-l-shape"])
def test_the_analytic_rod_test_sees_exactly_what_geos_sees(name):
    cs = _space(name)
    fast, slow = _roadmap(cs, True), _roadmap(cs, False)
    rng = np.random.default_rng(5)
    p = np.repeat(_points_in(cs, 20, seed=4), len(fast.vertices), axis=0)
    q = np.tile(fast.vertices, (20, 1))
    near = np.repeat(fast.vertices, 4, axis=0)             # short segments grazing the rods
    p = np.vstack([p, near])
    q = np.vstack([q, near + rng.normal(0.0, 0.25, near.shape)])
    assert len(p) >= 256                                     # the analytic branch runs
    got, want = fast.visible(p, q), slow.visible(p, q)
    assert want.any() and (~want).any()
    assert np.array_equal(got, want)


def test_a_short_bypass_round_a_rod_tests_only_the_vertices_near_it(monkeypatch):
    cs = _space("b3-l-shape")
    rm = _roadmap(cs, True)
    seen: list[int] = []
    real = Roadmap.visible

    def counting(self, p, q):
        seen.append(len(np.atleast_2d(p)))
        return real(self, p, q)

    monkeypatch.setattr(Roadmap, "visible", counting)
    path = rm.path((3.0, 1.2), (4.2, 1.2))                  # either side of the rod (3.6, 1.2)
    assert len(path) > 2
    line = LineString(path)
    assert line.distance(cs.bed.forbidden) >= cs.turn_radius_m - 1e-6
    assert sum(seen) < 0.1 * len(rm.vertices)
    assert line.length == pytest.approx(
        _roadmap(cs, False).distances(np.array([[3.0, 1.2]]), np.array([[4.2, 1.2]]))[0, 0])


def test_a_connector_goes_round_the_duct_not_through_it():
    cs = _space("b2-duct-8x6")
    rm = Roadmap(cs.turn)
    path = rm.path((3.0, 3.0), (5.0, 3.0))
    assert len(path) > 2
    assert LineString(path).length > 2.0 * 2.0     # round an end of the 4 m long duct


def _instance(n: int, seed: int):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 10, (n, 2, 2, 2))       # entry/exit point per cell and mode
    inner = rng.uniform(1, 3, (n, 2))
    trans = np.zeros((n, 2, n, 2))
    for i, m, j, k in itertools.product(range(n), range(2), range(n), range(2)):
        trans[i, m, j, k] = np.hypot(*(pts[i, m, 1] - pts[j, k, 0]))
    start = rng.uniform(0, 5, (n, 2))
    end = rng.uniform(0, 5, (n, 2))
    return inner, trans, start, end


def _brute(inner, trans, start, end) -> float:
    n = inner.shape[0]
    best = math.inf
    for perm in itertools.permutations(range(n)):
        for modes in itertools.product(range(2), repeat=n):
            c = start[perm[0], modes[0]] + end[perm[-1], modes[-1]]
            c += sum(inner[p, m] for p, m in zip(perm, modes, strict=True))
            c += sum(trans[a, ma, b, mb] for a, ma, b, mb in
                     zip(perm, modes, perm[1:], modes[1:], strict=False))
            best = min(best, c)
    return best


@pytest.mark.parametrize("seed", range(4))
def test_the_exact_order_is_the_brute_force_optimum(seed):
    inst = _instance(5, seed)
    tour = _held_karp(*inst)
    assert tour.cost == pytest.approx(_brute(*inst))
    assert sorted(tour.cells) == list(range(5))


def test_the_local_search_is_close_to_exact_and_visits_every_cell():
    for seed in range(4):
        inst = _instance(8, seed)
        exact = _held_karp(*inst).cost
        tour = _local_search(*inst)
        assert sorted(tour.cells) == list(range(8))
        assert exact - 1e-9 <= tour.cost <= 1.2 * exact
    big = solve_order(*_instance(14, 1))
    assert sorted(big.cells) == list(range(14))


def test_the_batched_viterbi_prices_every_move_as_the_scalar_one():
    inst = _instance(9, 2)
    seqs = np.random.default_rng(0).permutation(9)[_moves(9)]
    got = _viterbi_batch(seqs, *inst)
    want = [_viterbi(list(s), *inst)[0] for s in seqs]
    assert got == pytest.approx(want)


def test_thirty_cells_are_ordered_by_the_batched_local_search():
    # its speed is measured in `python -m tools.bench --only beds` (B4), not here
    inst = _instance(30, 3)
    tour = _local_search(*inst)
    assert sorted(tour.cells) == list(range(30))


def _instance_modes(n: int, modes: int, seed: int):
    rng = np.random.default_rng(seed)
    inner = rng.uniform(1, 3, (n, modes))
    trans = rng.uniform(0, 5, (n, modes, n, modes))
    return inner, trans, rng.uniform(0, 5, (n, modes)), rng.uniform(0, 5, (n, modes))


def _brute_modes(inner, trans, start, end) -> float:
    n, m = inner.shape
    best = math.inf
    for perm in itertools.permutations(range(n)):
        for ms in itertools.product(range(m), repeat=n):
            c = start[perm[0], ms[0]] + end[perm[-1], ms[-1]]
            c += sum(inner[p, k] for p, k in zip(perm, ms, strict=True))
            c += sum(trans[a, ma, b, mb] for a, ma, b, mb in
                     zip(perm, ms, perm[1:], ms[1:], strict=False))
            best = min(best, c)
    return best


@pytest.mark.parametrize("seed", range(3))
def test_four_modes_entry_corners_are_solved_exactly_and_priced_alike(seed):
    inst = _instance_modes(4, 4, seed)
    tour = _held_karp(*inst)
    assert tour.cost == pytest.approx(_brute_modes(*inst))
    assert max(tour.modes) < 4
    seqs = np.random.default_rng(seed).permutation(4)[_moves(4)]
    assert _viterbi_batch(seqs, *inst) == pytest.approx(
        [_viterbi(list(s), *inst)[0] for s in seqs])
    assert solve_order(*_instance_modes(12, 4, seed)).cells.__len__() == 12
