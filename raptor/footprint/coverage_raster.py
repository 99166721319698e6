"""True coverage on a raster of the bed (numpy): fast enough to sit inside the optimiser.

The bed L × B is cut into ``nx × ny`` cells (``nx = round(L / resolution_m)``, so the cells tile
the bed exactly). A cell counts as seen when its **centre** lies in the swept footprint. The
result's ``covered`` array is indexed ``covered[iy, ix]`` with cell (ix, iy) spanning
``[ix·dx, (ix+1)·dx] × [iy·dy, (iy+1)·dy]`` in the bed frame (origin at the bed's corner, X along
the rows, Y across): draw it with ``imshow(covered, origin="lower", extent=(0, L, 0, B))``.

How the sweep is rasterised (:mod:`raptor.footprint.sweep` gives the moves): each move covers
its footprint at its start pose plus the trace of the footprint's *leading* boundary (the
edges whose outward normal points along their own velocity: whatever a move newly covers, its
leading boundary passes over), and every edge's trace between two poses is the quad of its two
copies — exact for translations (a
parallelogram), and within the chord-to-arc sagitta for in-place turns, sampled finely enough
that the sagitta stays below a quarter cell (edges are first split at the point nearest the
rotation centre, so no quad folds over). All the convex polygons of a plan are rasterised in one
batch by scanlines: for each polygon and each cell row its span is found from the edge
crossings, and the spans are summed into a difference array, so the cost is a few numpy calls
per plan, not per polygon.

Public API: :class:`BedGrid`, :class:`CoverageResult`, :func:`rasterise_convex`,
:func:`sweep_polygons`, :func:`coverage_of_moves`. The entry point most callers want is
:func:`raptor.footprint.true_model.evaluate_plan_coverage`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from raptor.footprint.sweep import Move, place, split_at_foot


@dataclass(frozen=True)
class BedGrid:
    length_m: float
    width_m: float
    resolution_m: float = 0.01

    def __post_init__(self) -> None:
        if not (self.length_m > 0 and self.width_m > 0 and self.resolution_m > 0):
            raise ValueError(f"bed grid needs positive sizes, got {self}")

    @property
    def nx(self) -> int:
        return max(1, round(self.length_m / self.resolution_m))

    @property
    def ny(self) -> int:
        return max(1, round(self.width_m / self.resolution_m))

    @property
    def dx(self) -> float:
        return self.length_m / self.nx

    @property
    def dy(self) -> float:
        return self.width_m / self.ny


@dataclass(frozen=True)
class CoverageResult:
    """True coverage of one plan. ``covered[iy, ix]`` — see the module docstring."""

    coverage_fraction: float
    area_missed_m2: float
    area_covered_m2: float
    bed_area_m2: float
    covered: np.ndarray
    resolution_m: float
    origin_m: tuple[float, float]
    extent_m: tuple[float, float, float, float]
    occlusion: bool

    def to_json(self) -> dict:
        return {"coverage_fraction": self.coverage_fraction,
                "area_missed_m2": self.area_missed_m2,
                "resolution_m": self.resolution_m, "occlusion": self.occlusion}


def rasterise_convex(grid: BedGrid, polys: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    """Cells whose centre lies in at least one of the convex polygons → bool (ny, nx).

    ``polys`` is an array (P, K, 2) of polygons with K vertices each or a list of such arrays
    (padded to one K by repeating their last vertex, which adds only empty edges). A
    non-convex polygon is filled as its per-row span (its hull across each cell row)."""
    ny, nx = grid.ny, grid.nx
    batch = _pad(polys)
    size = ny * (nx + 1)
    if len(batch) == 0:
        return np.zeros((ny, nx), dtype=bool)
    starts, stops = _spans(grid, batch)
    diff = (np.bincount(starts, minlength=size)[:size]
            - np.bincount(stops, minlength=size)[:size])
    return np.cumsum(diff.reshape(ny, nx + 1), axis=1)[:, :nx] > 0


def covered_cells(grid: BedGrid, polys: Sequence[np.ndarray] | np.ndarray) -> int:
    """How many cells :func:`rasterise_convex` would mark, without building the raster: the
    spans are sorted and merged (O(spans·log spans) instead of O(cells))."""
    batch = _pad(polys)
    if len(batch) == 0:
        return 0
    starts, stops = _spans(grid, batch)
    if len(starts) == 0:
        return 0
    # flat indices already separate the rows (row·(nx + 1) + column), so one global merge works
    order = np.argsort(starts, kind="stable")
    s, e = starts[order], stops[order]
    reach = np.maximum.accumulate(e)
    prev = np.concatenate([[s[0]], reach[:-1]])
    return int(np.maximum(e - np.maximum(s, prev), 0).sum())


def _pad(polys: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    if isinstance(polys, np.ndarray):
        return polys.astype(float, copy=False)
    batches = [np.asarray(b, dtype=float) for b in polys if len(b)]
    if not batches:
        return np.zeros((0, 3, 2))
    k = max(b.shape[1] for b in batches)
    padded = [b if b.shape[1] == k
              else np.concatenate([b, np.repeat(b[:, -1:], k - b.shape[1], axis=1)], axis=1)
              for b in batches]
    return np.concatenate(padded)


def _spans(grid: BedGrid, polys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat difference-array indices (+1 at each span's first cell, −1 after its last).

    A convex polygon crosses each cell row's centre line once on its left chain and once on
    its right chain (edges going down resp. up for a counter-clockwise polygon; the other way
    round for a clockwise one). Each edge covers the rows whose centre is in ``[y_min, y_max)``
    of the edge, so the chains give exactly one left and one right end per row."""
    ny, nx, dx, dy = grid.ny, grid.nx, grid.dx, grid.dy
    P, K = polys.shape[:2]
    ax, ay = polys[:, :, 0], polys[:, :, 1]
    bx, by = np.roll(ax, -1, axis=1), np.roll(ay, -1, axis=1)
    area2 = (ax * by - bx * ay).sum(axis=1)
    row_lo = np.maximum(np.ceil(ay.min(axis=1) / dy - 0.5), 0).astype(np.int64)
    row_hi = np.minimum(np.ceil(ay.max(axis=1) / dy - 0.5) - 1, ny - 1).astype(np.int64)
    n = np.where(area2 != 0.0, np.maximum(row_hi - row_lo + 1, 0), 0)
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    first = np.cumsum(n) - n
    e_lo = np.ceil(np.minimum(ay, by) / dy - 0.5).astype(np.int64)
    e_hi = np.ceil(np.maximum(ay, by) / dy - 0.5).astype(np.int64) - 1
    e_lo = np.maximum(e_lo, row_lo[:, None]).ravel()
    e_hi = np.minimum(e_hi, row_hi[:, None]).ravel()
    cnt = np.where(np.repeat(n > 0, K), np.maximum(e_hi - e_lo + 1, 0), 0)
    eidx = np.repeat(np.arange(P * K), cnt)
    iy = e_lo[eidx] + (np.arange(len(eidx)) - (np.cumsum(cnt) - cnt)[eidx])
    fax, fay, fbx, fby = ax.ravel(), ay.ravel(), bx.ravel(), by.ravel()
    slope = (fbx - fax) / np.where(fby != fay, fby - fay, 1.0)
    x = fax[eidx] + ((iy + 0.5) * dy - fay[eidx]) * slope[eidx]
    poly = eidx // K
    sid = first[poly] + (iy - row_lo[poly])
    left = (fby < fay)[eidx] == (area2 > 0)[poly]
    xl = np.full(total, np.inf)
    xr = np.full(total, -np.inf)
    xl[sid[left]] = x[left]
    xr[sid[~left]] = x[~left]
    ix0 = np.maximum(np.ceil(xl / dx - 0.5), 0)
    ix1 = np.minimum(np.floor(xr / dx - 0.5), nx - 1)
    keep = (ix1 >= ix0) & np.isfinite(xl) & np.isfinite(xr)
    row = (np.repeat(row_lo, n) + (np.arange(total) - np.repeat(first, n)))[keep] * (nx + 1)
    return row + ix0[keep].astype(np.int64), row + ix1[keep].astype(np.int64) + 1


def turn_step_rad(pieces: Sequence[np.ndarray], resolution_m: float) -> float:
    """The largest turn sampling step whose chord-to-arc sagitta stays below ¼ cell."""
    reach = max((float(np.hypot(p[:, 0], p[:, 1]).max()) for p in pieces if len(p)),
                default=1.0)
    return 2.0 * math.acos(max(-1.0, 1.0 - resolution_m / (4.0 * max(reach, 1e-9))))


def _leading(split: np.ndarray, kind: int) -> np.ndarray:
    """Which (foot-split) edges lead the motion — translate (0), turn counter-clockwise (+1)
    or clockwise (−1): their outward normal has a positive component along their own
    velocity. Only those sweep new ground."""
    d = np.roll(split, -1, axis=0) - split
    normal = np.column_stack([d[:, 1], -d[:, 0]])           # outward for a CCW polygon
    if kind == 0:
        return normal[:, 0] > 0.0                            # robot-frame velocity (1, 0)
    mid = split + 0.5 * d
    vel = kind * np.column_stack([-mid[:, 1], mid[:, 0]])
    return (normal * vel).sum(axis=1) > 0.0


def sweep_polygons(moves: Sequence[Move], pieces: Sequence[np.ndarray],
                   max_step_rad: float) -> list[np.ndarray]:
    """Convex polygons (batches of (P, K, 2)) whose union is the swept footprint: each move's
    start copy plus the quads traced by its leading edges between consecutive poses (whatever
    a move newly covers, its leading boundary passes over)."""
    if not moves:
        return []
    start = np.array([[m.start.x_m, m.start.y_m, m.start.yaw_rad] for m in moves])
    end = np.array([[m.end.x_m, m.end.y_m, m.end.yaw_rad] for m in moves])
    delta = np.array([m.delta_rad for m in moves])
    kind = np.where([m.kind == "translate" for m in moves], 0, np.sign(delta)).astype(int)
    steps = np.where(kind == 0, 1, np.maximum(1, np.ceil(np.abs(delta) / max_step_rad)))
    steps = steps.astype(np.int64)
    midx = np.repeat(np.arange(len(moves)), steps)
    j = np.arange(len(midx)) - np.repeat(np.cumsum(steps) - steps, steps)
    f0 = (j / steps[midx])[:, None]
    f1 = ((j + 1) / steps[midx])[:, None]
    span = end - start
    p0 = start[midx] + f0 * span[midx]
    p1 = start[midx] + f1 * span[midx]
    pair_kind = kind[midx]
    out: list[np.ndarray] = []
    copies = np.vstack([start, end[-1:]])
    for piece in pieces:
        if len(piece) < 3:
            continue
        out.append(place(piece, copies))
        split = split_at_foot(piece)
        nxt = np.roll(split, -1, axis=0)
        for k in (0, 1, -1):
            sel = pair_kind == k
            lead = _leading(split, k)
            if not sel.any() or not lead.any():
                continue
            e = int(lead.sum())
            m = int(sel.sum())
            w = place(np.vstack([split[lead], nxt[lead]]), np.vstack([p0[sel], p1[sel]]))
            wa0, wb0 = w[:m, :e], w[:m, e:]
            wa1, wb1 = w[m:, :e], w[m:, e:]
            out.append(np.stack([wa0, wb0, wb1, wa1], axis=2).reshape(-1, 4, 2))
    return out


def coverage_of_moves(moves: Sequence[Move], pieces: Sequence[np.ndarray], grid: BedGrid,
                      occlusion: bool = False) -> CoverageResult:
    """Rasterise the sweep of the visible pieces along the moves over the bed."""
    step = turn_step_rad(pieces, min(grid.dx, grid.dy))
    covered = rasterise_convex(grid, sweep_polygons(moves, pieces, step))
    cell = grid.dx * grid.dy
    bed = grid.length_m * grid.width_m
    seen = float(covered.sum()) * cell
    return CoverageResult(seen / bed, bed - seen, seen, bed, covered,
                          min(grid.dx, grid.dy), (0.0, 0.0),
                          (0.0, grid.length_m, 0.0, grid.width_m), occlusion)


def coverage_fraction_of_moves(moves: Sequence[Move], pieces: Sequence[np.ndarray],
                               grid: BedGrid) -> float:
    """The same coverage fraction as :func:`coverage_of_moves`, without the raster (faster)."""
    step = turn_step_rad(pieces, min(grid.dx, grid.dy))
    return covered_cells(grid, sweep_polygons(moves, pieces, step)) / (grid.nx * grid.ny)
