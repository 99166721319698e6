"""True coverage on a raster of the bed (numpy): fast enough to sit inside the optimiser.

The bed L × B is cut into ``nx × ny`` cells (``nx = round(L / resolution_m)``, so the cells tile
the bed exactly). A cell counts as seen when its **centre** lies in the swept footprint. The
result's ``covered`` array is indexed ``covered[iy, ix]`` with cell (ix, iy) spanning
``[ix·dx, (ix+1)·dx] × [iy·dy, (iy+1)·dy]`` in the bed frame (origin at the bed's corner, X along
the rows, Y across): draw it with ``imshow(covered, origin="lower", extent=(0, L, 0, B))``.

How the sweep is rasterised (:mod:`raptor.footprint.sweep` gives the moves): each move covers
its footprint at both end poses plus the trace of the footprint's boundary, and every edge's
trace between two poses is the quad of its two copies — exact for translations (a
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

from raptor.footprint.sweep import Move, move_poses, place, split_at_foot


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
    """Flat difference-array indices (+1 at each span's first cell, −1 after its last)."""
    ny, nx, dx, dy = grid.ny, grid.nx, grid.dx, grid.dy
    ys = polys[:, :, 1]
    lo = np.maximum(np.ceil(ys.min(axis=1) / dy - 0.5).astype(np.int64), 0)
    hi = np.minimum(np.floor(ys.max(axis=1) / dy - 0.5).astype(np.int64), ny - 1)
    n = np.maximum(hi - lo + 1, 0)
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pidx = np.repeat(np.arange(len(polys)), n)
    first = np.cumsum(n) - n
    iy = lo[pidx] + (np.arange(total) - first[pidx])
    y = ((iy + 0.5) * dy)[:, None]
    a = polys[pidx]                                     # (T, K, 2)
    ax, ay = a[:, :, 0], a[:, :, 1]
    bx, by = np.roll(ax, -1, axis=1), np.roll(ay, -1, axis=1)
    cross = (ay > y) != (by > y)
    den = np.where(cross, by - ay, 1.0)
    xs = ax + (y - ay) * (bx - ax) / den
    xl = np.where(cross, xs, np.inf).min(axis=1)
    xr = np.where(cross, xs, -np.inf).max(axis=1)
    ok = np.isfinite(xl)
    ix0 = np.maximum(np.ceil(xl[ok] / dx - 0.5), 0).astype(np.int64)
    ix1 = np.minimum(np.floor(xr[ok] / dx - 0.5), nx - 1).astype(np.int64)
    keep = ix1 >= ix0
    row = iy[ok][keep] * (nx + 1)
    return row + ix0[keep], row + ix1[keep] + 1


def turn_step_rad(pieces: Sequence[np.ndarray], resolution_m: float) -> float:
    """The largest turn sampling step whose chord-to-arc sagitta stays below ¼ cell."""
    reach = max((float(np.hypot(p[:, 0], p[:, 1]).max()) for p in pieces if len(p)),
                default=1.0)
    return 2.0 * math.acos(max(-1.0, 1.0 - resolution_m / (4.0 * max(reach, 1e-9))))


def sweep_polygons(moves: Sequence[Move], pieces: Sequence[np.ndarray],
                   max_step_rad: float) -> list[np.ndarray]:
    """The convex polygons (batches of (P, K, 2)) whose union is the swept footprint."""
    out: list[np.ndarray] = []
    for piece in pieces:
        if len(piece) < 3:
            continue
        split = split_at_foot(piece)
        poses = [move_poses(m, max_step_rad) for m in moves]
        if not poses:
            continue
        # both end copies of every move (the union of all copies is the same set)
        ends = np.concatenate([p[[0, -1]] for p in poses])
        out.append(place(piece, ends))
        # quads of every edge between consecutive poses of each move
        allp = np.concatenate(poses)
        w = place(split, allp)                                  # (S, n, 2)
        step_ok = np.ones(len(allp), dtype=bool)
        step_ok[np.cumsum([len(p) for p in poses]) - 1] = False  # no quad across moves
        i0 = np.nonzero(step_ok)[0]
        w0, w1 = w[i0], w[i0 + 1]
        quads = np.stack([w0, np.roll(w0, -1, axis=1), np.roll(w1, -1, axis=1), w1], axis=2)
        out.append(quads.reshape(-1, 4, 2))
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
