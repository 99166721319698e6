"""Decomposition of the shipped beds into cells; small rods must not fragment them."""

import math

import numpy as np
import pytest
import shapely

from raptor.bed import bed_from_json, load_bed
from raptor.footprint.cells import decompose, line_runs
from raptor.footprint.cspace import CSpace, to_bed
from raptor.footprint.sweep import RobotBody
from raptor.footprint.verify import body_geometry
from raptor.geofence import swept_straight

BRIDGE_M = 0.57


def _cs(name: str) -> CSpace:
    return CSpace.of(load_bed(name), RobotBody(), 0.03, 0.02)


@pytest.mark.parametrize(("name", "phi", "cells"), [
    ("b0-paper-4x2", 0.0, 1), ("b1-rods-4x2", 0.0, 1), ("b2-duct-8x6", 0.0, 4),
    ("b2-duct-8x6", math.pi / 2, 4), ("b3-l-shape", 0.0, 2)])
def test_cell_counts_of_the_shipped_beds(name, phi, cells):
    dec = decompose(_cs(name), phi, bridge_m=BRIDGE_M)
    assert len(dec.cells) == cells


def test_rods_on_a_row_line_give_one_run_with_bypasses_not_new_cells():
    cs = _cs("b1-rods-4x2")
    fr = cs.frame(0.0)
    (runs,) = line_runs(cs, fr, np.array([1.0]), BRIDGE_M)
    assert len(runs) == 1
    assert len(runs[0].breaks) == 2              # one bypass round each rod
    for (leave, rejoin), rod_x in zip(runs[0].breaks, (1.4, 2.6), strict=True):
        assert leave < rod_x < rejoin
    # without bridging the same line falls apart into three runs
    (apart,) = line_runs(cs, fr, np.array([1.0]), -1.0)
    assert len(apart) == 3


def test_a_duct_longer_than_the_view_splits_the_line():
    cs = _cs("b2-duct-8x6")
    (runs,) = line_runs(cs, cs.frame(0.0), np.array([3.0]), BRIDGE_M)
    assert len(runs) == 2
    assert runs[0].b < 3.5 < 4.5 < runs[1].a


@pytest.mark.parametrize("name", ["b1-rods-4x2", "b2-duct-8x6", "b3-l-shape"])
@pytest.mark.parametrize("phi", [0.0, math.atan(0.5), 1.2])
def test_every_run_is_drivable_with_the_tracking_margin_and_ends_where_it_can_turn(name, phi):
    cs = _cs(name)
    dec = decompose(cs, phi, bridge_m=BRIDGE_M)
    bed = cs.bed
    geo = body_geometry(cs.body)
    need = cs.clearance_m + cs.tracking_m
    for j in range(0, len(dec.ys), max(1, len(dec.ys) // 25)):
        for run in dec.lines[j]:
            stops = [run.a, *[x for br in run.breaks for x in br], run.b]
            legs = list(zip(stops[0::2], stops[1::2], strict=True))
            ends = to_bed(np.array([(x, run.y) for x in stops]), phi)
            assert cs.contains_turn(ends).all()
            for xa, xb in legs:
                a, b = to_bed(np.array([(xa, run.y), (xb, run.y)]), phi)
                body = swept_straight(tuple(a), tuple(b), geo, heading_rad=phi)
                assert body.distance(bed.forbidden) >= need - 1e-6


def test_a_void_is_never_inside_a_cell():
    doc = {"schema": "raptor.bed/1", "units": "m", "name": "void",
           "outline": {"type": "Polygon",
                       "coordinates": [[[0, 0], [6, 0], [6, 4], [0, 4], [0, 0]]]},
           "features": [{"type": "Feature", "geometry": {
               "type": "Polygon", "coordinates": [[[2.5, 1.5], [3.5, 1.5], [3.5, 2.5],
                                                   [2.5, 2.5], [2.5, 1.5]]]},
               "properties": {"kind": "void"}}]}
    cs = CSpace.of(bed_from_json(doc), RobotBody(), 0.03, 0.02)
    dec = decompose(cs, 0.0, bridge_m=BRIDGE_M)
    assert len(dec.cells) == 4
    void = shapely.box(2.5, 1.5, 3.5, 2.5)
    for poly in dec.polygons_bed():
        assert poly.intersection(void).area == 0.0


def test_the_inside_corner_of_an_l_splits_and_only_a_fully_shared_side_is_open():
    dec = decompose(_cs("b3-l-shape"), 0.0, bridge_m=BRIDGE_M)
    low, high = dec.cells
    assert low.b.max() > 9.0 and high.b.max() < 6.0
    # the upper arm's lower side borders the lower cell along its whole length: tiled to the
    # boundary; the lower cell's top is a wall for x > 6: its outer band reaches beyond it
    assert high.open_lo and not low.open_hi
    assert not low.open_lo and not high.open_hi


@pytest.mark.parametrize("name", ["b2-duct-8x6", "b3-l-shape"])
@pytest.mark.parametrize("phi", [0.0, 0.4625, math.pi / 2, 2.7])
def test_the_edge_sweep_finds_the_turning_intervals_geos_finds(name, phi):
    cs = _cs(name)
    fr = cs.frame(phi)
    _, y0, _, y1 = fr.turn.bounds
    ys = np.linspace(y0 - 0.1, y1 + 0.1, 400)
    for g, w in zip(cs.turn_intervals(fr, ys), cs._turn_intervals_shapely(fr, ys), strict=True):
        assert g.shape == w.shape
        assert np.allclose(g, w, atol=1e-9)
    # a line exactly on a horizontal edge (degenerate): never more than GEOS's closed set
    on = fr.turn_edges[:40, 1]
    for g, w in zip(cs.turn_intervals(fr, on), cs._turn_intervals_shapely(fr, on), strict=True):
        union = shapely.union_all([shapely.box(lo - 1e-5, 0, hi + 1e-5, 1) for lo, hi in w])
        for a, b in g:
            assert union.covers(shapely.box(a, 0.1, b, 0.9))
