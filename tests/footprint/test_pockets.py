"""Pocket scans: what the rows leave unseen beside a hatch is scanned from a turning pose."""

import math

import numpy as np
import shapely

from raptor.bed import bed_from_json, load_bed
from raptor.footprint.ceiling import (
    CeilingConfig,
    Context,
    build,
    coverage_mask,
    missed_m2,
    seed_designs,
)
from raptor.footprint.pockets import HEADINGS, _pass, _seen_by_heading, find_pockets
from raptor.footprint.verify import body_geometry
from raptor.geofence import check_plan

#: a lopsided footprint ahead and to the left of the rotation centre (robot frame)
FP = np.array([[0.10, 0.05], [0.50, 0.05], [0.50, 0.40], [0.10, 0.40]])
#: a design B3 planned with before pocket scans (99.14 %): rows stop short of its hatch
B3_DESIGN = [-0.149, -0.1, 0.85, 0.687, 0.161, 0.0, 0.0, 0.01, 0.029, -0.336, -0.3, 1.414,
             0.021, -0.072, 2.803, 1.0]


def test_a_pocket_is_scanned_from_the_pose_that_reaches_it_through_a_short_arc():
    cell = 0.01
    missed = np.zeros((200, 200), bool)
    missed[100:130, 100:130] = True            # [1.0, 1.3]² m, 0.09 m²
    poses = np.array([[0.6, 0.6], [0.9, 1.15], [1.9, 1.9]])
    found = find_pockets(missed, (0.0, 0.0), cell, poses, FP, min_cells=50)
    assert len(found) == 1
    pk = found[0]
    assert pk.pose == (0.9, 1.15)              # the far pose is out of reach, the corner is not
    assert 0.07 <= pk.gain_m2 <= 0.09 + 1e-9
    iy, ix = np.nonzero(missed)
    cells = np.column_stack([(ix + 0.5) * cell, (iy + 0.5) * cell])
    good = _seen_by_heading(cells, np.array(pk.pose), FP)
    h = np.unwrap(np.array(pk.headings))
    lo, hi = min(h[0], h[-1]), max(h[0], h[-1])
    steps = np.arange(HEADINGS) * 2 * math.pi / HEADINGS
    in_arc = ((steps - lo) % (2 * math.pi) <= hi - lo + 1e-9)
    assert good[:, in_arc].any(axis=1).mean() >= 0.9
    assert hi - lo < math.pi                   # not a full turn


def test_nothing_to_scan_below_the_pocket_size():
    missed = np.zeros((50, 50), bool)
    missed[10:13, 10:13] = True
    assert find_pockets(missed, (0.0, 0.0), 0.01, np.array([[0.2, 0.2]]), FP, 50) == []


def test_b3s_hatch_pocket_is_scanned_and_the_plan_stays_clear():
    bed = load_bed("b3-l-shape")
    with_, without = Context(bed, CeilingConfig()), Context(bed, CeilingConfig(pocket_min_m2=0))
    strip = shapely.box(9.6, 1.9, 10.0, 2.9)   # between the hatch and the east wall
    x0, y0 = with_.origin
    g = with_.grid
    xs = x0 + (np.arange(g.nx) + 0.5) * g.dx
    ys = y0 + (np.arange(g.ny) + 0.5) * g.dy
    gx, gy = np.meshgrid(xs, ys)
    in_strip = shapely.contains_xy(strip, gx, gy) & with_.mask

    def missed_in_strip(ctx):
        b = build(B3_DESIGN, ctx)
        seen = coverage_mask(b.plan, ctx, B3_DESIGN[:4])
        return b, float((in_strip & ~seen).sum()) * ctx.cell_m2

    b_with, m_with = missed_in_strip(with_)
    b_without, m_without = missed_in_strip(without)
    assert m_without > 0.3 and m_with < 0.1
    assert b_with.pockets and not b_without.pockets
    assert b_with.time_s < b_without.time_s + 60.0
    geo = body_geometry(CeilingConfig().body)
    cfg = CeilingConfig()
    assert check_plan(b_with.plan, bed, geo, cfg.clearance_m) == []
    assert check_plan(b_with.plan, bed, geo, cfg.clearance_m, margin_m=cfg.tracking_m) == []


def _corner_bed():
    """B4's corner: a hatch in a lattice cell, rods 0.3 m from it and 0.6 m from the walls."""
    rods = [(x, y) for x in (0.6, 1.8, 3.0) for y in (0.6, 1.8, 3.0)]
    hatch = [[0.9, 0.9], [1.5, 0.9], [1.5, 1.5], [0.9, 1.5], [0.9, 0.9]]
    return bed_from_json({
        "schema": "raptor.bed/1", "units": "m", "name": "corner",
        "outline": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]]},
        "features": [{"type": "Feature", "geometry": {"type": "Point", "coordinates": list(r)},
                      "properties": {"kind": "rod", "radius_m": 0.005}} for r in rods]
        + [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [hatch]},
            "properties": {"kind": "hatch"}}]})


def test_a_corner_cut_off_by_rods_is_scanned_from_a_pose_one_straight_reaches():
    bed = _corner_bed()
    cfg = CeilingConfig()
    ctx, plain = Context(bed, cfg), Context(bed, CeilingConfig(pocket_min_m2=0))
    assert len(shapely.get_parts(ctx.cs.turn_all)) > len(shapely.get_parts(ctx.cs.turn))
    assert ctx.cs.straight_ok((0.31, 1.97), (0.315, 0.315))       # between wall and rods
    assert not ctx.cs.straight_ok((0.31, 1.97), (0.6, 0.315))     # through the rod at (0.6, 0.6)
    geo = body_geometry(cfg.body)
    direct = 0
    for d in seed_designs(ctx, 6)[::5]:
        b = build(d, ctx)
        pk = [p for at in b.pockets.values() for lst in at.values() for p in lst]
        direct += sum(p.direct for p in pk)
        assert missed_m2(b.plan, ctx, d[:4]) < missed_m2(build(d, plain).plan, ctx, d[:4]) - 0.5
        assert check_plan(b.plan, bed, geo, cfg.clearance_m, margin_m=cfg.tracking_m) == []
    assert direct >= 1


def _fitting_bed():
    """A 4 × 3 m bay with one 0.6 × 1.2 m light fitting (a keep-out: no body, still a target)."""
    fitting = [[1.7, 0.9], [2.3, 0.9], [2.3, 2.1], [1.7, 2.1], [1.7, 0.9]]
    return bed_from_json({
        "schema": "raptor.bed/1", "units": "m", "name": "fitting",
        "outline": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 3], [0, 3], [0, 0]]]},
        "features": [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [fitting]},
                      "properties": {"kind": "keepout"}}]})


def test_a_keepouts_middle_is_scanned_from_beside_it_and_no_scan_leaves_the_c_space():
    bed = _fitting_bed()
    cfg = CeilingConfig()
    ctx = Context(bed, cfg)
    g = ctx.grid
    gx, gy = np.meshgrid(ctx.origin[0] + (np.arange(g.nx) + 0.5) * g.dx,
                         ctx.origin[1] + (np.arange(g.ny) + 0.5) * g.dy)
    fitting = shapely.contains_xy(shapely.box(1.7, 0.9, 2.3, 2.1), gx, gy) & ctx.mask
    assert fitting.sum() * ctx.cell_m2 > 0.7           # all of it is visible target
    geo = body_geometry(cfg.body)
    d = seed_designs(ctx, 10)[9]
    b = build(d, ctx)
    seen = coverage_mask(b.plan, ctx, d[:4])
    # the scans from the corners only (before) left 0.23 m² of the fitting's middle unseen
    assert float((fitting & ~seen).sum()) * ctx.cell_m2 < 0.05
    scans = [p for at in b.pockets.values() for lst in at.values() for p in lst]
    assert scans
    for p in scans:
        assert shapely.covers(ctx.cs.turn_all, shapely.Point(p.pose))
        if p.end is not None:
            assert shapely.covers(ctx.cs.turn, shapely.Point(p.end))
            assert ctx.cs.straight_ok(p.pose, p.end)
    assert check_plan(b.plan, bed, geo, cfg.clearance_m) == []
    assert check_plan(b.plan, bed, geo, cfg.clearance_m, margin_m=cfg.tracking_m) == []


def test_a_strip_along_a_wall_gets_a_pass_and_never_one_the_c_space_refuses():
    cell = 0.01
    missed = np.zeros((100, 400), bool)
    missed[:6, 50:350] = True                   # y < 0.06, x in [0.5, 3.5]: 0.18 m²
    iy, ix = np.nonzero(missed)
    cells = np.column_stack([(ix + 0.5) * cell, (iy + 0.5) * cell])
    found = _pass(cells, FP, lambda p, q: min(p[1], q[1]) >= 0.3)
    assert found is not None
    p0, p1, h, seen = found
    assert min(p0[1], p1[1]) >= 0.3 and seen.mean() > 0.9
    assert abs(abs(math.remainder(h, math.pi)) - 0.0) < 1e-6     # along the wall
    assert _pass(cells, FP, lambda p, q: False) is None
    pk = find_pockets(missed, (0.0, 0.0), cell, np.array([[2.0, 0.35]]), FP, 50,
                      pass_ok=lambda p, q: min(p[1], q[1]) >= 0.3)
    assert any(p.end is not None for p in pk)
    assert sum(p.gain_m2 for p in pk) > 0.16


def test_a_cheap_pose_beside_a_pocket_beats_a_far_one_that_sees_a_little_more():
    cell = 0.01
    missed = np.zeros((200, 200), bool)
    missed[100:140, 100:120] = True             # 0.08 m² at [1.0, 1.2] × [1.0, 1.4]
    cheap, far = (1.1, 0.7), (0.75, 1.0)        # alone, they see 0.058 and 0.078 m²
    poses = np.array([cheap, far])

    def cost_s(p, arcs):
        return np.where(np.hypot(*(p - np.array(cheap)).T) < 1e-9, 1.0, 60.0) + arcs

    by_area = find_pockets(missed, (0.0, 0.0), cell, poses, FP, 20)
    by_net = find_pockets(missed, (0.0, 0.0), cell, poses, FP, 20, cost_s=cost_s,
                          rate_m2_s=1e-3)
    assert by_area[0].pose == far
    assert [p.pose for p in by_net] == [cheap]  # the far one is not worth its minute after it
