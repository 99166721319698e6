"""The within-cell row order (boustrophedon or snake) as a mode of the cell-order GTSP."""

import math

import numpy as np
import pytest
import shapely

from raptor.bed import HATCH_REACH_M, bed_from_json, load_bed
from raptor.footprint import ceiling
from raptor.footprint.ceiling import CeilingConfig, Context, build, seed_designs
from raptor.footprint.order import Tour
from raptor.footprint.row_order import RowOrder, distinct, drive_order
from raptor.footprint.verify import body_geometry
from raptor.geofence import check_plan
from raptor.plan import MotionRole, Straight

CFG = CeilingConfig()
SNAKE_MODES = [m for m, (_s, _f, order) in enumerate(ceiling.MODES) if order is RowOrder.SNAKE]


@pytest.mark.parametrize("n", range(4, 15))
def test_a_snake_drives_every_row_once_and_ends_beside_its_first(n):
    seq = drive_order(n, RowOrder.SNAKE)
    assert sorted(seq) == list(range(n))
    assert seq[0] == 0 and seq[-1] == 1
    # both wall rows are driven the way the boustrophedon drives them (a lopsided view sees
    # a wall's strip from one direction only)
    assert seq.index(n - 1) % 2 == (n - 1) % 2
    # row changes of at most three pitches, the same lateral travel as evens-out-odds-back
    jumps = np.abs(np.diff(seq))
    assert jumps.max() <= 3 and jumps.sum() == 2 * (n - 1) - 1
    assert distinct(n, RowOrder.SNAKE)


def test_short_snakes_are_boustrophedons_and_not_priced_twice():
    for n in range(4):
        assert drive_order(n, RowOrder.SNAKE) == list(range(n))
        assert not distinct(n, RowOrder.SNAKE)


def _rows_in_bed(plan, cell: int) -> list[Straight]:
    return [m for m in plan.motions
            if isinstance(m, Straight) and m.role is MotionRole.ROW and m.cell == cell]


@pytest.fixture(scope="module")
def b3():
    return Context(load_bed("b3-l-shape"), CFG)


def _forced(ctx: Context, design: np.ndarray, order: RowOrder) -> ceiling.Built:
    """The design's plan with every cell in its chosen entry corner but the given row order."""
    tour = build(design, ctx).tour
    shift = 4 if order is RowOrder.SNAKE else 0
    modes = tuple(m % 4 + shift for m in tour.modes)
    return build(design, ctx, tour=Tour(tour.cells, modes, 0.0, tour.cell_ids))


def test_a_snake_cell_ends_beside_the_row_it_started_on(b3):
    d = seed_designs(b3, 1)[0]
    snake = _forced(b3, d, RowOrder.SNAKE)
    boust = _forced(b3, d, RowOrder.BOUSTROPHEDON)
    for cell in snake.tour.cell_ids:
        s_rows, b_rows = _rows_in_bed(snake.plan, cell), _rows_in_bed(boust.plan, cell)
        if len({round(r.from_m[1], 3) for r in b_rows}) < 4:
            continue
        ys = [r.from_m[1] for r in s_rows]           # sweep 0: rows along x, y across
        span = max(ys) - min(ys)
        # the boustrophedon ends on the far wall's row, the snake on the entry wall's second
        assert abs(b_rows[-1].from_m[1] - b_rows[0].from_m[1]) > 0.8 * span
        assert abs(s_rows[-1].from_m[1] - s_rows[0].from_m[1]) < 0.25 * span
        assert len(set(np.round(ys, 3))) == len({round(r.from_m[1], 3) for r in b_rows})


@pytest.mark.parametrize("name", ["b2-duct-8x6", "b3-l-shape"])
def test_a_snakes_row_changes_stay_in_the_turning_space_and_clear_of_the_bed(name):
    ctx = Context(load_bed(name), CFG)
    turn = ctx.cs.turn.buffer(1e-6)
    shapely.prepare(turn)
    geo = body_geometry(CFG.body)
    for d in seed_designs(ctx, 6)[::2]:
        plan = _forced(ctx, d, RowOrder.SNAKE).plan
        changes = [m for m in plan.motions if isinstance(m, Straight)
                   and m.role in (MotionRole.TRANSITION, MotionRole.CONNECTOR)]
        assert changes
        # every row change (up to three row pitches wide) is a path in the turning C-space:
        # never across a rod's octagon, the duct or the hatch
        assert all(turn.covers(shapely.LineString([m.from_m, m.to_m])) for m in changes)
        assert check_plan(plan, ctx.bed, geo, CFG.clearance_m) == []
        assert check_plan(plan, ctx.bed, geo, CFG.clearance_m, margin_m=CFG.tracking_m) == []


def _hatch_in_a_long_wall() -> Context:
    """8 × 3 m with its only hatch in the middle of the south wall: every boustrophedon of
    the cells beside it ends at the north wall, a long way from the hatch."""
    hatch = [[3.7, 0.2], [4.3, 0.2], [4.3, 0.8], [3.7, 0.8], [3.7, 0.2]]
    doc = {"schema": "raptor.bed/1", "units": "m", "name": "hatch-south",
           "outline": {"type": "Polygon",
                       "coordinates": [[[0, 0], [8, 0], [8, 3], [0, 3], [0, 0]]]},
           "features": [{"type": "Feature", "properties": {"kind": "hatch"},
                         "geometry": {"type": "Polygon", "coordinates": [hatch]}}]}
    return Context(bed_from_json(doc), CeilingConfig(pocket_min_m2=0.0))


def test_a_single_hatch_plan_takes_a_snake_when_the_return_is_long(monkeypatch):
    ctx = _hatch_in_a_long_wall()
    (hatch,) = ctx.bed.hatches
    d = seed_designs(ctx, 3)[2]
    got = build(d, ctx)
    assert set(got.tour.modes) & set(SNAKE_MODES)
    last = got.plan.motions[-1]
    end = last.to_m if isinstance(last, Straight) else last.at_m
    assert shapely.Point(end).distance(hatch.footprint) <= HATCH_REACH_M
    monkeypatch.setattr(ceiling, "MODES", ceiling.MODES[:4])      # boustrophedons only
    ctx.paths.clear()
    without = build(d, ctx)
    assert not set(without.tour.modes) & set(SNAKE_MODES)
    assert got.time_s < without.time_s - 2.0
    assert got.plan.path_length_m < without.plan.path_length_m - 0.5
    assert math.isfinite(got.energy_j) and got.energy_j < without.energy_j
