"""Planning a real ceiling: one mount, a sweep direction, cells, rows, order and connectors.

A design vector (:data:`VARIABLES`) holds the camera mount (one for the whole mission: the
functional footprint is a property of the robot), the sweep direction φ and the row parameters
every cell uses; everything else is solved inside each evaluation (:func:`build`):

1. the C-space (:mod:`raptor.footprint.cspace`, once per bed) and the decomposition for φ
   (:mod:`raptor.footprint.cells`, cached per φ; φ is taken on a 0.5° grid so the cache hits);
2. per cell and per *mode* (:data:`MODES`: entered at its bottom or its top row, its first row
   driven either way — the entry corner — and its rows in boustrophedon or snake order,
   :mod:`raptor.footprint.row_order`), rows built the way the true
   model builds them (:mod:`raptor.footprint.true_model`): the footprint's real band on each
   side of the row for each heading, tiling the cell's span from ``side_lo`` beyond its lower
   wall to ``side_hi`` beyond its upper one with equal overlaps (``overlap_m`` fixes the number
   of rows), row ends ``end_near``/``end_far`` short of or beyond the reach of the view, the
   end-of-row scans and the start/end scans — every turning point lies in the turning C-space,
   so every scan fits; each row's real extent is computed on its own line, and a small obstacle
   in it gets a bypass (a connector) instead of a new cell; then pocket scans
   (:mod:`raptor.footprint.pockets`) for the visible target the nominal plan still misses;
3. transitions between rows: a straight when it stays in the turning C-space, else a connector;
4. the cell order (:func:`raptor.footprint.order.solve_order`) from the start pose beside a
   hatch (or, without hatches, the first row) to the end pose beside the nearest hatch, with
   connectors that are shortest paths in the turning C-space, the first and the last cut
   where they come within reach of the hatch; a mode costs its time, a snake also its wall
   gap (the wall strip its row directions cannot see) at ``pocket_rate_m2_s``;
5. objectives (:func:`objectives`): missed **visible** target area (raster over the visible
   target mask of :mod:`raptor.footprint.bounds`; with ``robust`` the worst of the nominal plan
   and the two alternating ±tracking row offsets), path length, mission time and energy.

:func:`plan_bed` runs NSGA-II (pymoo) on these four objectives and returns a
:class:`CeilingResult` (front, selected plan with its figures).

Design vector:

====  ===============  =====================================================================
 0-3  x y α β          the mount, in the paper's coordinates and bounds (eq. 18)
 4    sweep_seed       which seed direction (:meth:`Context.seed_angles`: the outline's edges,
                       their normals, the hanger-lattice diagonals atan(1/2), atan(2))
 5    sweep_offset     ± up to 10° off it (φ on a 0.5° grid; rows run along φ and φ + π)
 6    overlap_m        wanted overlap of neighbouring bands; fixes each cell's row count
 7-8  side_lo/hi_m     how far the outer bands reach beyond a cell's lower / upper wall
 9-10 end_far/near_m   how far the view's reach goes beyond a row's far / near end wall
11-12 scan_far/near    end-of-row scans before the turn towards the next row
13-14 start/end_scan   scans at a cell's first row start and last row end
15    first_dir        which way a cell's first row drives in modes 0–1 (+φ if < 0.5); the
                       order chooses among all eight modes, so it only breaks ties
====  ===============  =====================================================================
"""

from __future__ import annotations

import itertools
import math
import resource
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import shapely
from scipy.spatial import cKDTree

from raptor import energy
from raptor.bed import HATCH_REACH_M, Bed
from raptor.errors import PlanError, UsageError
from raptor.footprint.bounds import (
    Bounds,
    FootprintSize,
    VisibleTarget,
    lower_bounds,
    visible_target,
)
from raptor.footprint.camera import CameraModel
from raptor.footprint.camera import footprint_robot as _footprint_robot
from raptor.footprint.cells import Cell, Decomposition, Run, decompose
from raptor.footprint.coverage_raster import (
    BedGrid,
    rasterise_convex,
    sweep_polygons,
    turn_step_rad,
)
from raptor.footprint.cspace import CSpace
from raptor.footprint.order import Roadmap, Tour, solve_order
from raptor.footprint.pockets import Pocket, find_pockets
from raptor.footprint.refine import refine
from raptor.footprint.row_order import RowOrder, distinct, drive_order
from raptor.footprint.sweep import RobotBody, plan_moves
from raptor.footprint.true_model import PAPER_BOUNDS
from raptor.footprint.workers import WorkerPool
from raptor.plan import BedRef, MotionRole, Plan, Pose2D, Rotate, Straight

#: a design vector (a pymoo row or a list)
Vector = Sequence[float] | np.ndarray

VARIABLES = ("x_m", "y_m", "alpha_rad", "beta_rad", "sweep_seed", "sweep_offset_rad",
             "overlap_m", "side_lo_m",
             "side_hi_m", "end_far_m", "end_near_m", "scan_far_rad", "scan_near_rad",
             "start_scan_rad", "end_scan_rad", "first_dir")
OBJECTIVES = ("area_missed_m2", "path_m", "time_s", "energy_j")
ANGLE_STEP_RAD = math.radians(0.5)
#: the default selection: the quickest plan whose coverage is within this of the best found
COVERAGE_MARGIN = 0.005
COVERAGE_FLOOR = 0.995


@dataclass(frozen=True)
class CeilingConfig:
    """Everything a ceiling evaluation depends on besides the bed and the design vector."""

    camera: CameraModel = field(default_factory=CameraModel)
    body: RobotBody = field(default_factory=RobotBody)
    clearance_m: float = 0.03
    tracking_m: float = 0.02
    resolution_m: float = 0.0          # 0: 1 cm up to 20 m² of bed, else 2 cm
    robust: bool = True
    robust_from_fraction: float = 0.9
    mount_bounds: tuple[tuple[float, float], ...] = PAPER_BOUNDS
    pitch_m: float = 0.0              # row lattice; 0: the raster's resolution
    #: what NSGA-II minimises (indices into OBJECTIVES); all four are reported either way
    search: tuple[int, ...] = (0, 2)
    limits: energy.MotionLimits = field(default_factory=energy.MotionLimits)
    energy: energy.EnergyModel = field(default_factory=energy.EnergyModel)
    #: pocket scans (:mod:`raptor.footprint.pockets`) for missed pockets of at least this
    #: area; 0 turns them off
    pocket_min_m2: float = 0.01
    #: a pocket scan is driven only when it sees at least this much per second it costs
    #: (the rows see ~0.1 m²/s: coverage is worth more than time, but not at any price)
    pocket_rate_m2_s: float = 0.005
    #: evaluations of the local refinement after NSGA-II (:mod:`raptor.footprint.refine`),
    #: shared by the seed directions; 0 turns it off
    refine_evals: int = 0

    def __post_init__(self) -> None:
        checks = {"clearance_m": self.clearance_m >= 0, "tracking_m": self.tracking_m >= 0,
                  "resolution_m": self.resolution_m >= 0, "pitch_m": self.pitch_m >= 0,
                  "pocket_min_m2": self.pocket_min_m2 >= 0,
                  "pocket_rate_m2_s": self.pocket_rate_m2_s >= 0,
                  "refine_evals": self.refine_evals >= 0,
                  "robust_from_fraction": 0.0 <= self.robust_from_fraction <= 1.0,
                  "mount_bounds": len(self.mount_bounds) == 4
                  and all(lo <= hi for lo, hi in self.mount_bounds)}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"CeilingConfig.{name}: out of range")

    def resolution_for(self, bed: Bed) -> float:
        if self.resolution_m > 0:
            return self.resolution_m
        x0, y0, x1, y1 = bed.bounds
        return 0.01 if (x1 - x0) * (y1 - y0) <= 20.0 else 0.02


SWEEP_OFFSET_RAD = math.radians(10.0)


def bounds(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the design vector (the sweep seed indexes :meth:`Context.seed_angles`)."""
    cfg = ctx.cfg
    n_seeds = len(ctx.seed_angles())
    lo = [b[0] for b in cfg.mount_bounds] + [0.0, -SWEEP_OFFSET_RAD, -0.30, -0.05, -0.05,
                                             -0.40, -0.40, 0.0, 0.0, -3.0, -3.0, 0.0]
    hi = [b[1] for b in cfg.mount_bounds] + [n_seeds - 1e-6, SWEEP_OFFSET_RAD, 0.30, 0.10,
                                             0.10, 0.10, 0.10, 1.5, 1.5, 3.0, 3.0, 1.0]
    return np.array(lo, float), np.array(hi, float)


def sweep_angle(design: Vector, ctx: Context) -> float:
    """φ of a design: its seed direction plus its offset, on the 0.5° grid."""
    seeds = ctx.seed_angles()
    k = int(np.clip(math.floor(float(design[4])), 0, len(seeds) - 1))
    return _quantise(seeds[k] + float(design[5]))


class Context:
    """What every evaluation of one bed shares: C-space, roadmap, visible-target raster, the
    start and end positions, decompositions per sweep angle (filled lazily, per process)."""

    def __init__(self, bed: Bed, cfg: CeilingConfig) -> None:
        self.bed, self.cfg = bed, cfg
        self.cs = CSpace.of(bed, cfg.body, cfg.clearance_m, cfg.tracking_m)
        self.roadmap = Roadmap(self.cs.turn, self.cs.turn_base, self.cs.rod_octagons)
        self.vt: VisibleTarget = visible_target(self.cs, cfg.camera, cfg.mount_bounds)
        x0, y0, x1, y1 = bed.bounds
        self.origin = (x0, y0)
        self.grid = BedGrid(x1 - x0, y1 - y0, cfg.resolution_for(bed))
        xs = x0 + (np.arange(self.grid.nx) + 0.5) * self.grid.dx
        ys = y0 + (np.arange(self.grid.ny) + 0.5) * self.grid.dy
        gx, gy = np.meshgrid(xs, ys)
        self.mask = shapely.contains_xy(self.vt.visible, gx, gy)
        self.cell_m2 = self.grid.dx * self.grid.dy
        self.pitch_m = cfg.pitch_m or self.grid.resolution_m
        self.visible_m2 = float(self.mask.sum()) * self.cell_m2
        hatches = bed.hatches
        self.hatch_points = [self.cs.nearest_turn_point(h.footprint) for h in hatches]
        #: where a mission may start or end: within reach of a hatch (HATCH_REACH_M, a few mm
        #: less), and how much of every connector to a hatch point that reach saves at least
        self.hatch_reach = shapely.unary_union(
            [h.footprint.buffer(HATCH_REACH_M - REACH_TOL_M, quad_segs=16) for h in hatches])
        shapely.prepare(self.hatch_reach)
        self.reach_saving = np.array(
            [max(0.0, HATCH_REACH_M - REACH_TOL_M - h.footprint.distance(shapely.Point(p)))
             for h, p in zip(hatches, self.hatch_points, strict=True)])
        self.pocket_poses = self.cs.pocket_poses()
        self._decomp: dict[float, Decomposition] = {}
        self.paths: dict[tuple, list] = {}
        self.bed_ref = BedRef.of(bed)
        self._seeds: list[float] = []

    def bridge_m(self) -> float:
        return 0.57

    def decomposition(self, phi: float) -> Decomposition:
        hit = self._decomp.get(phi)
        if hit is None:
            if len(self._decomp) > 256:
                self._decomp.clear()
            hit = decompose(self.cs, phi, pitch_m=self.pitch_m, bridge_m=self.bridge_m())
            self._decomp[phi] = hit
        return hit

    def seed_angles(self) -> list[float]:
        """Sweep-angle seeds: the outline's edge directions (longest first) and, for each,
        the perpendicular and the hanger-lattice diagonals ±atan(1/2), ±atan(2) off it."""
        if self._seeds:
            return self._seeds
        ring = np.asarray(self.bed.outline.exterior.coords)
        out: list[float] = []
        d = np.diff(ring, axis=0)
        length = np.hypot(d[:, 0], d[:, 1])
        for (dx, dy), _ln in sorted(zip(d, length, strict=True), key=lambda t: -t[1]):
            a = math.atan2(dy, dx) % math.pi
            for off in (0.0, math.pi / 2, math.atan(0.5), -math.atan(0.5), math.atan(2.0),
                        -math.atan(2.0)):
                v = _quantise((a + off) % math.pi)
                if all(abs(v - o) > 1e-6 for o in out):
                    out.append(v)
        self._seeds = out
        return out


def _mount(v: Vector) -> tuple[float, float, float, float]:
    return float(v[0]), float(v[1]), float(v[2]), float(v[3])


def _quantise(phi: float) -> float:
    q = round((phi % math.pi) / ANGLE_STEP_RAD) * ANGLE_STEP_RAD
    return 0.0 if q >= math.pi - 1e-9 else q


def _limit(angle: float) -> float:
    return max(-math.pi + 0.05, min(math.pi - 0.05, angle))


@dataclass
class _Mot:
    """A motion in the bed frame before it becomes a ``raptor.plan`` motion."""

    kind: str                      # "straight" | "rotate"
    a: tuple[float, float]
    b: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0
    role: MotionRole = MotionRole.TURN
    cell: int | None = None
    row: int | None = None


@dataclass
class _CellPlan:
    cell: int
    mode: int
    motions: list[_Mot]            # in the bed frame, row numbers local (0, 1, …)
    entry: tuple[float, float]
    entry_heading: float
    exit: tuple[float, float]
    exit_heading: float
    time_s: float
    #: where a pocket scan may start: (row k, the point after its end; k = −1: the cell's
    #: first point, before its first row)
    anchors: list[tuple[int, tuple[float, float]]] = field(default_factory=list)
    #: the wall strip this mode's rows cannot see (:func:`_cell_rows`), m²
    wall_gap_m2: float = 0.0


class _Frame:
    """Mode frame → bed frame: x̃, ũ rotated by π for a top entry, then by φ."""

    def __init__(self, phi: float, s: float) -> None:
        self.phi, self.s = phi, s

    def point(self, x: float, u: float) -> tuple[float, float]:
        c, s = math.cos(self.phi), math.sin(self.phi)
        xs, ys = self.s * x, self.s * u
        return c * xs - s * ys, s * xs + c * ys

    def heading(self, h: float) -> float:
        return h + self.phi + (math.pi if self.s < 0 else 0.0)


#: a row in a mode frame: (u, direction, pieces [(x̃0, x̃1)], whether it is the far wall's row)
CellRow = tuple[float, float, list[tuple[float, float]], bool]


def _cell_rows(ctx: Context, dec: Decomposition, v: np.ndarray, band: tuple[float, float, float],
               offsets: float, want: set[tuple[int, int]] | None = None
               ) -> tuple[list[list[CellRow]], list[float]]:
    """Rows of every (cell, mode) in driving order (only those in ``want`` when given, the
    others empty, and so is a snake that drives like the boustrophedon unless wanted): per
    mode a list of :data:`CellRow` in the mode frame; ``offsets`` ±tracking alternating by
    row (0: nominal). Also per (cell, mode) the *wall gap*, m²: the strip between a wall and
    the band of its row when that row, driven the way this mode drives it, cannot be placed
    where its band would reach the wall (a lopsided view sees a wall's strip from one
    direction only) — what the cell order must weigh against a quicker mode."""
    w_lo, w_hi, reach = band
    overlap, side_lo, side_hi, end_far, end_near = (float(t) for t in v[6:11])
    dir0 = -1.0 if v[15] >= 0.5 else 1.0
    r = ctx.cs.turn_radius_m
    width = max(w_hi - w_lo, 1e-3)
    plans: list[tuple[int, int, float, list[float], list[float], list[int], bool]] = []
    gaps: list[float] = []
    for c in dec.cells:
        for mode, (s, flip, order) in enumerate(MODES):
            us = s * c.ys
            u_lo, u_hi = float(us.min()), float(us.max())
            # a side bordering another cell is tiled to the boundary, a wall beyond it
            open_lo, open_hi = (c.open_lo, c.open_hi) if s > 0 else (c.open_hi, c.open_lo)
            edge_lo = u_lo - 0.5 * dec.pitch_m if open_lo else u_lo - r - side_lo
            edge_hi = u_hi + 0.5 * dec.pitch_m if open_hi else u_hi + r + side_hi
            span = edge_hi - edge_lo
            n = 1 if span <= width else math.ceil((span - width) / max(width - overlap, 0.05)) + 1
            n = min(n, int(span / 0.1) + 1)
            step = (span - width) / (n - 1) if n > 1 else 0.0
            # tile k's band is driven at position p of the row order; directions alternate
            # in driving order, and each row is placed for the direction it is driven in
            seq = drive_order(n, order)
            dirs = [flip * dir0 * (1 if p % 2 == 0 else -1) for p in range(n)]
            u_rows = []
            gap = 0.0
            for k, d in zip(seq, dirs, strict=True):
                low = edge_lo + k * step if n > 1 else 0.5 * (u_lo + u_hi) - 0.5 * (
                    w_lo + w_hi) * d
                band_low = w_lo if d > 0 else -w_hi
                u = min(max(low - band_low, u_lo), u_hi)
                u_rows.append(u)
                if n > 1 and k == 0 and not open_lo:
                    gap += max(0.0, u + band_low - (u_lo - r))
                if n > 1 and k == n - 1 and not open_hi:
                    gap += max(0.0, u_hi + r - (u + band_low + width))
            plans.append((c.index, mode, s, u_rows, dirs, seq, distinct(n, order)))
            gaps.append(gap * float(np.mean(c.b - c.a)))
    out: list[list[CellRow]] = []
    for ci, mode, s, u_rows, dirs, seq, own in plans:
        cell = dec.cells[ci]
        rows: list[CellRow] = []
        if (want is None and not own) or (want is not None and (ci, mode) not in want):
            out.append(rows)
            continue
        tiles: list[int] = []
        for k, (u_want, d) in enumerate(zip(u_rows, dirs, strict=True)):
            best = _row_run(dec, cell, s * u_want)
            if best is None:
                continue
            tiles.append(seq[k])
            u = s * best.y
            pts = sorted([s * best.a, s * best.b])
            a, b = pts
            brk = sorted(tuple(sorted((s * p, s * q))) for p, q in best.breaks)
            x_far = min(max(b + r - reach - end_far, a), b)
            x_near = min(max(a - r + reach + end_near, a), b)
            x_far = max(x_far, x_near)
            # back into the turning space (sweep-frame x = s·x̃)
            x_far = s * best.turn_point(s * x_far, s * x_near)
            x_near = s * best.turn_point(s * x_near, s * x_far)
            if x_far < x_near:
                x_far = x_near
            for lo_, hi_ in brk:
                if lo_ < x_near < hi_:
                    x_near = hi_
                if lo_ < x_far < hi_:
                    x_far = lo_
            pieces = []
            x = x_near
            for lo_, hi_ in brk:
                if lo_ >= x and hi_ <= x_far:
                    pieces.append((x, lo_))
                    x = hi_
            pieces.append((x, max(x, x_far)))
            off = offsets * (1 if k % 2 else -1) * d
            rows.append((u + off, d, pieces, False))
        if rows:                # the far wall's row (the highest tile driven) gets the end scan
            j = tiles.index(max(tiles))
            rows[j] = (*rows[j][:3], True)
        out.append(rows)
    return out, gaps


#: a cell's modes: (s, flip, order) — entered at its bottom (s = 1) or top (s = −1) row, its
#: first row driven along the design's ``first_dir`` (flip = 1) or against it (the entry
#: corner), its rows driven in boustrophedon or snake order (:mod:`raptor.footprint.row_order`:
#: the snake ends beside its entry). The cell order chooses; the design's ``first_dir`` then
#: only breaks ties, and so does the boustrophedon (listed first) against an equal snake
MODES = tuple((s, flip, order) for order in RowOrder
              for s, flip in ((1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)))

#: how far a row may move off its band's line to pass between small obstacles (no bypass)
ROW_SHIFT_M = 0.08
#: a mission starts and ends this much inside the hatch's reach
REACH_TOL_M = 0.005


def _row_run(dec: Decomposition, cell: Cell, y_want: float) -> Run | None:
    """The run a row wanted at ``y_want`` drives: the cell's run on the nearest lattice line,
    or — when that run needs bypasses round small obstacles — the nearest line within
    :data:`ROW_SHIFT_M` whose run passes between them as long (rows placed between rods)."""

    def pick(y: float) -> Run | None:
        _, cand = dec.line_at(y)
        ea, eb = cell.extent_at(y)
        best = max(cand, key=lambda rn: min(rn.b, eb) - max(rn.a, ea), default=None)
        if best is None or min(best.b, eb) - max(best.a, ea) <= 0:
            return None
        return best

    first = pick(y_want)
    if first is None or not first.breaks:
        return first
    step = dec.pitch_m
    for k in range(1, int(ROW_SHIFT_M / step) + 1):
        for y in (y_want - k * step, y_want + k * step):
            if not cell.y_lo <= y <= cell.y_hi:
                continue
            r = pick(y)
            if r is not None and not r.breaks and r.a <= first.a + step and r.b >= first.b - step:
                return r
    return first


def _build_cell(ctx: Context, cell: int, mode: int, phi: float, rows, v: np.ndarray,
                bypass: Callable[[tuple[float, float], tuple[float, float]], list],
                pockets: dict[int, list[Pocket]] | None = None) -> _CellPlan:
    s = MODES[mode][0]
    pockets = pockets or {}
    anchors: list[tuple[int, tuple[float, float]]] = []
    F = _Frame(phi, s)
    scan_far, scan_near, start_scan, end_scan = (float(t) for t in v[11:15])
    mot: list[_Mot] = []
    r0u, r0d, r0p, _ = rows[0]
    h0 = 0.0 if r0d > 0 else math.pi
    first = F.point(r0p[0][0] if r0d > 0 else r0p[-1][1], r0u)
    entry_heading = F.heading(h0 + r0d * _limit(start_scan)) if abs(start_scan) > 1e-6 \
        else F.heading(h0)
    if abs(start_scan) > 1e-6:
        mot.append(_Mot("rotate", first, heading=F.heading(h0), role=MotionRole.SCAN,
                        cell=cell))
    anchors.append((-1, first))
    _pocket_detours(mot, first, pockets.get(-1, ()), bypass, cell)
    for k, (u, d, pieces, far) in enumerate(rows):
        h = 0.0 if d > 0 else math.pi
        seq = pieces if d > 0 else [(b, a) for a, b in reversed(pieces)]
        for j, (xa, xb) in enumerate(seq):
            pa, pb = F.point(xa, u), F.point(xb, u)
            if j > 0:
                prev = mot[-1].b
                _connect(mot, bypass(prev, pa), F.heading(h), MotionRole.CONNECTOR, cell)
            if math.dist(pa, pb) > 1e-9:
                mot.append(_Mot("straight", pa, pb, role=MotionRole.ROW, cell=cell, row=k))
            elif not mot or mot[-1].kind != "straight":
                mot.append(_Mot("rotate", pa, heading=F.heading(h), role=MotionRole.TURN,
                                cell=cell))
        end_x = seq[-1][1]
        here = F.point(end_x, u)
        if far and abs(end_scan) > 1e-6:
            # the far wall's last corner: the boustrophedon's last row, a snake's turnaround
            inside = -1.0 if len(rows) > 1 else 1.0
            mot.append(_Mot("rotate", here, heading=F.heading(h + inside * d * _limit(end_scan)),
                            role=MotionRole.SCAN, cell=cell))
        if k + 1 < len(rows):
            nu, nd, npieces, _ = rows[k + 1]
            nh = 0.0 if nd > 0 else math.pi
            nx = npieces[0][0] if nd > 0 else npieces[-1][1]
            there = F.point(nx, nu)
            up = 1.0 if nu > u else -1.0
            h_t = up * math.pi / 2
            turn = 1.0 if math.sin(h_t - h) > 0 else -1.0
            scan = 0.0 if far else scan_far if d > 0 else scan_near
            if scan > 1e-6:
                mot.append(_Mot("rotate", here, heading=F.heading(h - turn * scan),
                                role=MotionRole.SCAN, cell=cell))
            anchors.append((k, here))
            _pocket_detours(mot, here, pockets.get(k, ()), bypass, cell)
            _connect(mot, bypass(here, there), F.heading(nh), MotionRole.TRANSITION, cell)
        if k + 1 == len(rows):
            anchors.append((k, here))
            _pocket_detours(mot, here, pockets.get(k, ()), bypass, cell)
    last = mot[-1]
    exit_pt = last.b if last.kind == "straight" else last.a
    exit_heading = _heading_after(mot)
    t, _ = _cost(mot, ctx, entry_heading)
    return _CellPlan(cell, mode, mot, first, entry_heading, exit_pt, exit_heading, t, anchors)


def _pocket_detours(mot: list[_Mot], here: tuple[float, float], pockets: Sequence[Pocket],
                    bypass: Callable[[tuple[float, float], tuple[float, float]], list],
                    cell: int) -> None:
    """Drive from ``here`` to each pocket's pose, rotate through its arc (or drive its pass),
    and come back."""
    for pk in pockets:
        there = [here, pk.pose] if pk.direct else bypass(here, pk.pose)
        _connect(mot, there, None, MotionRole.CONNECTOR, cell)
        last = pk.pose
        if pk.end is not None:
            _connect(mot, [pk.pose, pk.end], None, MotionRole.TRANSITION, cell)
            last = pk.end
        else:
            for h in pk.headings:
                mot.append(_Mot("rotate", pk.pose, heading=h, role=MotionRole.SCAN, cell=cell))
        back = [last, here] if pk.direct else bypass(last, here)
        _connect(mot, back, None, MotionRole.CONNECTOR, cell)


def _heading_after(mot: list[_Mot]) -> float:
    m = mot[-1]
    if m.kind == "rotate":
        return m.heading
    return math.atan2(m.b[1] - m.a[1], m.b[0] - m.a[0])


def _connect(mot: list[_Mot], path: list[tuple[float, float]], final_heading: float | None,
             role: MotionRole, cell: int | None) -> None:
    """Append a polyline (turn onto each leg, drive it) and the turn onto ``final_heading``."""
    for a, b in itertools.pairwise(path):
        if math.dist(a, b) < 1e-9:
            continue
        mot.append(_Mot("rotate", a, heading=math.atan2(b[1] - a[1], b[0] - a[0]),
                        role=MotionRole.TURN, cell=cell))
        mot.append(_Mot("straight", a, b, role=role, cell=cell))
    if final_heading is not None:
        mot.append(_Mot("rotate", path[-1], heading=final_heading, role=MotionRole.TURN,
                        cell=cell))


def _cost(mot: Sequence[_Mot], ctx: Context, heading: float) -> tuple[float, float]:
    """(time s, energy J) of a motion list starting at ``heading``."""
    lim, mod = ctx.cfg.limits, ctx.cfg.energy
    d_row: list[float] = []
    d_tr: list[float] = []
    th: list[float] = []
    h = heading
    for m in mot:
        if m.kind == "rotate":
            delta = (m.heading - h + math.pi) % (2 * math.pi) - math.pi
            if abs(delta) > 1e-6:
                th.append(delta)
            h = m.heading
        else:
            (d_row if m.role == MotionRole.ROW else d_tr).append(math.dist(m.a, m.b))
            hb = math.atan2(m.b[1] - m.a[1], m.b[0] - m.a[0])
            delta = (hb - h + math.pi) % (2 * math.pi) - math.pi
            if abs(delta) > 1e-6:
                th.append(delta)
            h = hb
    t1, e1 = energy.straight_cost(np.array(d_row), lim, mod, lim.row_speed_m_s)
    t2, e2 = energy.straight_cost(np.array(d_tr), lim, mod, lim.transition_speed_m_s)
    t3, e3 = energy.turn_cost(np.array(th), lim, mod)
    return (float(t1.sum() + t2.sum() + t3.sum()), float(e1.sum() + e2.sum() + e3.sum()))


def _leg_cost(ctx: Context, dist: np.ndarray, turns_rad: np.ndarray) -> np.ndarray:
    lim, mod = ctx.cfg.limits, ctx.cfg.energy
    t, _ = energy.straight_cost(dist, lim, mod, lim.transition_speed_m_s)
    tt, _ = energy.turn_cost(turns_rad, lim, mod)
    return np.where(dist > 1e-9, t + tt, 0.0)


#: a pose cut off from the mission's turning space is reached by one straight from one of the
#: nearest row ends, no longer than this
DIRECT_TRIES = 6
DIRECT_MAX_M = 3.0

#: pocket scans per (cell, mode): row k (−1: before the first row) → the scans after it
PocketPlan = dict[tuple[int, int], dict[int, list[Pocket]]]


@dataclass
class Built:
    """One evaluated design: its plan and what the evaluation found."""

    plan: Plan
    roles: list[MotionRole]
    cells: list[int | None]
    tour: Tour
    decomposition: Decomposition
    time_s: float
    energy_j: float
    pockets: PocketPlan = field(default_factory=dict)


def build(design: Vector, ctx: Context, *, offsets_m: float = 0.0,
          tour: Tour | None = None, meta: dict | None = None,
          band: tuple[float, float, float] | None = None,
          pockets: PocketPlan | None = None) -> Built:
    """The plan of one design vector (see the module docstring). ``band`` (w_lo, w_hi,
    reach) replaces the mount's footprint band (the baseline's centred swath, which gets no
    pocket scans). The nominal plan is built, its missed target measured and pocket scans
    added (:mod:`raptor.footprint.pockets`; the tour is kept); the ±tracking copies reuse the
    nominal ``tour`` and ``pockets``."""
    v = np.asarray(design, float)
    phi = sweep_angle(v, ctx)
    dec = ctx.decomposition(phi)
    if not dec.cells:
        raise PlanError(f"bed {ctx.bed.name}: no row fits at sweep angle {phi:.3f} rad")
    baseline = band is not None
    fp = _footprint_robot(ctx.cfg.camera, _mount(v))
    if band is None:
        band = (float(fp[:, 1].min()), float(fp[:, 1].max()), float(fp[:, 0].max())) \
            if len(fp) else (0.0, 0.0, 0.0)
    want = None if tour is None else {(tour.cell_ids[ci], m)
                                      for ci, m in zip(tour.cells, tour.modes, strict=True)}
    rows, gaps = _cell_rows(ctx, dec, v, band, offsets_m, want)
    cache = ctx.paths

    def bypass(p: tuple[float, float], q: tuple[float, float]) -> list:
        if offsets_m:                  # a coverage-only copy: legs as the robot would stretch
            return [p, q]
        key = (round(p[0], 6), round(p[1], 6), round(q[0], 6), round(q[1], 6))
        hit = cache.get(key)
        if hit is None:
            try:
                hit = ctx.roadmap.path(p, q)
            except ValueError:
                hit = _unreachable(ctx, p, q)
            if len(cache) > 20000:
                cache.clear()
            cache[key] = hit
        return hit

    pk = pockets or {}
    cps: dict[tuple[int, int], _CellPlan] = {}
    for idx, c in enumerate(dec.cells):
        for mode in range(len(MODES)):
            r = rows[len(MODES) * idx + mode]
            if r:
                cps[(c.index, mode)] = _build_cell(ctx, c.index, mode, phi, r, v, bypass,
                                                   pk.get((c.index, mode)))
                cps[(c.index, mode)].wall_gap_m2 = gaps[len(MODES) * idx + mode]
    cell_ids = sorted({c for c, _ in cps}) if tour is None else list(tour.cell_ids)
    if not cell_ids:
        raise PlanError(f"bed {ctx.bed.name}: no row fits at sweep angle {phi:.3f} rad")
    if tour is None:
        tour = _order(ctx, cps, cell_ids)
    start, mot = _assemble(ctx, cps, cell_ids, tour, bypass, offsets_m)
    plan, roles, cells = _to_plan(ctx, start, mot, meta)
    if pockets is None and not baseline and not offsets_m and ctx.cfg.pocket_min_m2 > 0:
        pk = _find_pockets(ctx, plan, fp, cps, cell_ids, tour)
        if pk:
            for (ci, mode), at in pk.items():      # a cell's index is its position
                cps[(ci, mode)] = _build_cell(ctx, ci, mode, phi,
                                              rows[len(MODES) * ci + mode], v, bypass, at)
                cps[(ci, mode)].wall_gap_m2 = gaps[len(MODES) * ci + mode]
            start, mot = _assemble(ctx, cps, cell_ids, tour, bypass, offsets_m)
            plan, roles, cells = _to_plan(ctx, start, mot, meta)
    t, e = _cost(mot, ctx, start.yaw_rad)
    return Built(plan, roles, cells, tour, dec, t, e, pk)


def _find_pockets(ctx: Context, plan: Plan, fp: np.ndarray,
                  cps: dict[tuple[int, int], _CellPlan], cell_ids: list[int], tour: Tour
                  ) -> PocketPlan:
    """Pocket scans for what ``plan`` misses, each after the row end of the tour nearest
    its pose, kept when it sees ``pocket_rate_m2_s`` per second of its detour (there and back
    at the transition speed, a quarter turn onto each leg, and its arc)."""
    keys, ks, pts = [], [], []
    for ci, mode in zip(tour.cells, tour.modes, strict=True):
        for k, p in cps[(cell_ids[ci], mode)].anchors:
            keys.append((cell_ids[ci], mode))
            ks.append(k)
            pts.append(p)
    pa = np.array(pts)

    def anchor(pose: tuple[float, float]) -> tuple[int, np.ndarray]:
        """(the row end a scan at ``pose`` starts from or −1, distances to every row end):
        the nearest, or for a pose cut off from the mission's turning space the nearest
        of those one straight reaches."""
        dist = np.hypot(*(pa - np.array(pose)).T)
        if shapely.contains_xy(ctx.cs.turn, *pose):
            return int(np.argmin(dist)), dist
        return next((int(i) for i in np.argsort(dist)[:DIRECT_TRIES]
                     if dist[i] <= DIRECT_MAX_M and ctx.cs.straight_ok(pts[i], pose)), -1), dist

    tree = cKDTree(pa)

    def cost_s(poses: np.ndarray, arcs_rad: np.ndarray) -> np.ndarray:
        """Seconds a scan costs: there and back from the nearest row end (a quarter turn
        onto each leg) and its arc plus the turn back onto the plan's heading."""
        d, _ = tree.query(poses)
        lim, mod = ctx.cfg.limits, ctx.cfg.energy
        legs = _leg_cost(ctx, np.asarray(d, float), np.full(len(poses), math.pi / 2))
        return 2 * legs + energy.turn_cost(arcs_rad + math.pi / 2, lim, mod)[0]

    seen = _seen_mask(plan, ctx, fp)
    found = find_pockets(ctx.mask & ~seen, ctx.origin, ctx.grid.dx,
                         np.vstack([ctx.pocket_poses, pa]), fp,
                         max(1, math.ceil(ctx.cfg.pocket_min_m2 / ctx.cell_m2)),
                         usable=lambda pose: anchor(pose)[0] >= 0, cost_s=cost_s,
                         rate_m2_s=ctx.cfg.pocket_rate_m2_s,
                         pass_ok=lambda p, q: bool(shapely.contains_xy(ctx.cs.turn, *p)
                                                   and shapely.contains_xy(ctx.cs.turn, *q))
                         and ctx.cs.straight_ok(p, q))
    out: PocketPlan = {}
    for pocket in found:
        j, dist = anchor(pocket.pose)
        if j < 0:
            continue
        if not shapely.contains_xy(ctx.cs.turn, *pocket.pose):
            pocket = replace(pocket, direct=True)
        h = np.array(pocket.headings)
        arc = float(np.abs(np.diff(np.unwrap(h))).sum()) + math.pi / 2
        legs = np.full(2, dist[j])
        if pocket.end is not None:          # a pass: there, along it, and back from its end
            legs = np.array([dist[j], math.dist(pts[j], pocket.end),
                             math.dist(pocket.pose, pocket.end)])
        cost = float(_leg_cost(ctx, legs, np.full(len(legs), math.pi / 2)).sum()
                     + energy.turn_cost(np.array([arc]), ctx.cfg.limits, ctx.cfg.energy)[0][0])
        if pocket.gain_m2 >= ctx.cfg.pocket_rate_m2_s * cost:
            out.setdefault(keys[j], {}).setdefault(ks[j], []).append(pocket)
    return out


def _assemble(ctx: Context, cps: dict[tuple[int, int], _CellPlan], cell_ids: list[int],
              tour: Tour, bypass: Callable[[tuple[float, float], tuple[float, float]], list],
              offsets_m: float) -> tuple[Pose2D, list[_Mot]]:
    """The mission's start pose and motions: from the hatch, the cells in ``tour`` order
    joined by connectors, back to a hatch."""
    mot: list[_Mot] = []
    first = cps[(cell_ids[tour.cells[0]], tour.modes[0])]
    if ctx.hatch_points:
        start_pt = _best_hatch(ctx, first.entry, to_entry=True, euclid=offsets_m != 0)
        path = _within_reach(ctx, bypass(start_pt, first.entry)[::-1])[::-1]
        start_pt = path[0]
        yaw = (math.atan2(path[1][1] - path[0][1], path[1][0] - path[0][0])
               if len(path) > 1 and math.dist(path[0], path[1]) > 1e-9 else first.entry_heading)
        start = Pose2D(start_pt[0], start_pt[1], yaw)
        _connect(mot, path, first.entry_heading, MotionRole.CONNECTOR, None)
    else:
        start = Pose2D(first.entry[0], first.entry[1], first.entry_heading)
    prev: _CellPlan | None = None
    for ci, mode in zip(tour.cells, tour.modes, strict=True):
        cp = cps[(cell_ids[ci], mode)]
        if prev is not None:
            _connect(mot, bypass(prev.exit, cp.entry), cp.entry_heading, MotionRole.CONNECTOR,
                     None)
        mot.extend(cp.motions)
        prev = cp
    if ctx.hatch_points and prev is not None:
        end_pt = _best_hatch(ctx, prev.exit, to_entry=False, euclid=offsets_m != 0)
        _connect(mot, _within_reach(ctx, bypass(prev.exit, end_pt)), None,
                 MotionRole.CONNECTOR, None)
    return start, mot


def _within_reach(ctx: Context, path: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """``path`` (towards a hatch point) cut where it first comes within reach of a hatch: the
    robot may be put in or taken out anywhere within :data:`raptor.bed.HATCH_REACH_M` of the
    opening, not only at the turning pose nearest to it. The rest of the path lies in the
    turning space, so its end is a pose the robot can turn on."""
    for i, a in enumerate(path):
        if ctx.hatch_reach.covers(shapely.Point(a)):
            return path[:i + 1]
        if i + 1 == len(path):
            break
        inside = shapely.LineString([a, path[i + 1]]).intersection(ctx.hatch_reach)
        if not inside.is_empty:
            pts = shapely.get_coordinates(inside)
            k = int(np.argmin(np.hypot(*(pts - np.asarray(a)).T)))
            return [*path[:i + 1], (float(pts[k][0]), float(pts[k][1]))]
    return path


def _unreachable(ctx: Context, p, q) -> list:
    raise PlanError(f"bed {ctx.bed.name}: no connector from ({p[0]:.2f}, {p[1]:.2f}) to "
                    f"({q[0]:.2f}, {q[1]:.2f}) inside the turning space")


def _best_hatch(ctx: Context, p: tuple[float, float], *, to_entry: bool,
                euclid: bool) -> tuple[float, float]:
    """The hatch pose nearest (by connector) to ``p``; ``euclid`` for the offset copies of a
    plan, whose row ends may lie a tracking error outside the turning space."""
    pts = np.array(ctx.hatch_points)
    if euclid:
        d = np.hypot(*(pts - np.array(p)).T)[:, None]
    elif to_entry:
        d = ctx.roadmap.distances(pts, np.array([p]))
    else:
        d = ctx.roadmap.distances(np.array([p]), pts).T
    i = int(np.argmin(d[:, 0]))
    if not np.isfinite(d[i, 0]):
        raise PlanError(f"bed {ctx.bed.name}: no hatch reachable from the rows")
    return tuple(map(float, pts[i]))   # type: ignore[return-value]


def _order(ctx: Context, cps: dict[tuple[int, int], _CellPlan], cell_ids: list[int]) -> Tour:
    n, nm = len(cell_ids), len(MODES)
    big = 1e6
    rate = max(ctx.cfg.pocket_rate_m2_s, 1e-6)
    inner = np.full((n, nm), big)
    for i, c in enumerate(cell_ids):
        here = [cps[(c, m)] for m in range(nm) if (c, m) in cps]
        least = min((cp.wall_gap_m2 for cp in here if MODES[cp.mode][2] is
                     RowOrder.BOUSTROPHEDON), default=0.0)
        for cp in here:
            # a snake pays for the wall strip it leaves beyond the boustrophedons' least, at
            # the rate pocket scans buy coverage: it is taken for its exit, not for a blind
            # wall; the boustrophedons are priced by their time (as the search tuned them)
            gap = cp.wall_gap_m2 - least if MODES[cp.mode][2] is RowOrder.SNAKE else 0.0
            inner[i, cp.mode] = cp.time_s + max(0.0, gap) / rate
    nodes = [(i, m) for i in range(n) for m in range(nm)]
    entry = np.array([cps[(cell_ids[i], m)].entry if (cell_ids[i], m) in cps else (0.0, 0.0)
                      for i, m in nodes])
    exit_ = np.array([cps[(cell_ids[i], m)].exit if (cell_ids[i], m) in cps else (0.0, 0.0)
                      for i, m in nodes])
    start = np.zeros((n, nm))
    end = np.zeros((n, nm))
    trans = np.zeros((n, nm, n, nm))
    if n > 1:
        d = ctx.roadmap.distances(exit_, entry)
        d = np.where(np.isfinite(d), d, big)
        trans = _leg_cost(ctx, d, np.full_like(d, math.pi / 2)).reshape(n, nm, n, nm)
    if ctx.hatch_points:
        hp = np.array(ctx.hatch_points)
        # a connector to a hatch point ends where it comes within reach of the hatch, at
        # least ``reach_saving`` before it (distance to the hatch grows ≤ 1 m per metre)
        save = ctx.reach_saving
        ds = np.maximum(ctx.roadmap.distances(hp, entry) - save[:, None], 0.0).min(axis=0)
        de = np.maximum(ctx.roadmap.distances(exit_, hp) - save[None, :], 0.0).min(axis=1)
        start = _leg_cost(ctx, np.where(np.isfinite(ds), ds, big), np.full(nm * n, math.pi / 2)
                          ).reshape(n, nm)
        end = _leg_cost(ctx, np.where(np.isfinite(de), de, big), np.full(nm * n, math.pi / 2)
                        ).reshape(n, nm)
    return replace(solve_order(inner, trans, start, end), cell_ids=tuple(cell_ids))


def _to_plan(ctx: Context, start: Pose2D, mot: list[_Mot], meta: dict | None
             ) -> tuple[Plan, list[MotionRole], list[int | None]]:
    """Plan motions (redundant turns dropped, rows numbered globally in driving order)."""
    out: list[Straight | Rotate] = []
    roles: list[MotionRole] = []
    cells: list[int | None] = []
    h = start.yaw_rad
    pos = (start.x_m, start.y_m)
    row_ids: dict[tuple[int | None, int], int] = {}
    for m in mot:
        if m.kind == "rotate":
            delta = (m.heading - h + math.pi) % (2 * math.pi) - math.pi
            if abs(delta) <= 1e-6:
                continue
            out.append(Rotate(m.a, m.heading, cell=m.cell, role=m.role))
            h = m.heading
        else:
            if math.dist(m.a, m.b) <= 1e-9:
                continue
            row = None
            if m.role == MotionRole.ROW and m.row is not None:
                row = len(row_ids)
                row_ids[(m.cell, len(row_ids))] = row
            out.append(Straight(m.a, m.b, row, cell=m.cell, role=m.role))
            h = math.atan2(m.b[1] - m.a[1], m.b[0] - m.a[0])
            pos = m.b
        roles.append(m.role)
        cells.append(m.cell)
    if not out:
        out.append(Rotate(pos, h, role=MotionRole.TURN))
        roles.append(MotionRole.TURN)
        cells.append(None)
    _x0, _y0, x1, y1 = ctx.bed.bounds
    return Plan(x1, y1, start, tuple(out), dict(meta or {})), roles, cells


def coverage_mask(plan: Plan, ctx: Context, mount: Vector) -> np.ndarray:
    """The raster of what ``plan`` sees (bool, ``[iy, ix]`` over the bed's bounding box)."""
    return _seen_mask(plan, ctx, _footprint_robot(ctx.cfg.camera, _mount(mount)))


def _seen_mask(plan: Plan, ctx: Context, fp: np.ndarray, grid: BedGrid | None = None
               ) -> np.ndarray:
    grid = grid or ctx.grid
    if len(fp) == 0:
        return np.zeros((grid.ny, grid.nx), bool)
    pieces = [fp]
    step = turn_step_rad(pieces, min(grid.dx, grid.dy))
    polys = sweep_polygons(plan_moves(plan), pieces, step)
    ox, oy = ctx.origin
    shifted = [p - np.array([ox, oy]) for p in polys]
    return rasterise_convex(grid, shifted)


#: the raster a selected plan's coverage floor is confirmed on (the beds bench checks at 1 cm)
CONFIRM_RESOLUTION_M = 0.01
CONFIRM_TRIES = 6


def _confirm_floor(X: np.ndarray, F: np.ndarray, ctx: Context, i: int,
                   select: Callable[[np.ndarray, float], int]) -> int:
    """The selection, with a member chosen at or above :data:`COVERAGE_FLOOR` on a planning
    raster coarser than :data:`CONFIRM_RESOLUTION_M` re-measured on that finer raster: when
    it falls below the floor there (a 2 cm raster can overstate coverage by 0.1 point), its
    missed area in ``F`` is corrected to the finer figure and the rule applied again (at
    most :data:`CONFIRM_TRIES` times). Rules and limits stay the caller's."""
    if ctx.grid.resolution_m <= CONFIRM_RESOLUTION_M or ctx.visible_m2 <= 0:
        return i
    x0, y0, x1, y1 = ctx.bed.bounds
    grid = BedGrid(x1 - x0, y1 - y0, CONFIRM_RESOLUTION_M)
    xs = x0 + (np.arange(grid.nx) + 0.5) * grid.dx
    ys = y0 + (np.arange(grid.ny) + 0.5) * grid.dy
    gx, gy = np.meshgrid(xs, ys)
    mask = shapely.contains_xy(ctx.vt.visible, gx, gy)
    if not mask.any():
        return i
    for _ in range(CONFIRM_TRIES):
        if 1.0 - F[i, 0] / ctx.visible_m2 < COVERAGE_FLOOR:
            return i
        fp = _footprint_robot(ctx.cfg.camera, _mount(X[i]))
        seen = _seen_mask(build(X[i], ctx).plan, ctx, fp, grid)
        fine = float((mask & ~seen).sum()) / float(mask.sum())
        if 1.0 - fine >= COVERAGE_FLOOR:
            return i
        F[i, 0] = max(F[i, 0], fine * ctx.visible_m2)
        i = select(F, ctx.visible_m2)
    return i


def missed_m2(plan: Plan, ctx: Context, mount: Vector) -> float:
    seen = coverage_mask(plan, ctx, mount)
    return float((ctx.mask & ~seen).sum()) * ctx.cell_m2


def objectives(design: Vector, ctx: Context) -> np.ndarray:
    """[missed visible target m², path m, time s, energy J] of one design (robust: the worst
    missed area of the nominal plan and the two alternating ±tracking row offsets, computed
    for designs whose nominal coverage reaches ``robust_from_fraction``)."""
    try:
        b = build(design, ctx)
    except PlanError:
        return np.array([ctx.visible_m2, 1e5, 1e6, 1e7])
    v = np.asarray(design, float)
    miss = missed_m2(b.plan, ctx, v[:4])
    cfg = ctx.cfg
    if cfg.robust and cfg.tracking_m > 0 and ctx.visible_m2 > 0 \
            and 1.0 - miss / ctx.visible_m2 >= cfg.robust_from_fraction:
        for sign in (1.0, -1.0):
            off = build(design, ctx, offsets_m=sign * cfg.tracking_m, tour=b.tour,
                        pockets=b.pockets)
            miss = max(miss, missed_m2(off.plan, ctx, v[:4]))
    return np.array([miss, b.plan.path_length_m, b.time_s, b.energy_j])


# ---- the optimiser ------------------------------------------------------------------------

_CTX: Context | None = None


def _init_worker(ctx: Context) -> None:
    global _CTX
    _CTX = ctx


def _eval_chunk(designs: np.ndarray) -> np.ndarray:
    assert _CTX is not None
    return np.array([objectives(d, _CTX) for d in designs]).reshape(-1, len(OBJECTIVES))


def _Pool(ctx: Context, workers: int) -> WorkerPool:
    """The shared evaluation pool (:mod:`raptor.footprint.workers`: local processes, or a Dask
    cluster inside :func:`~raptor.footprint.workers.evaluation`; stops cleanly on Ctrl-C),
    holding the context (sent once per worker, not with every batch)."""
    return WorkerPool(workers, _eval_chunk, init=_init_worker, context=ctx)


#: seed mounts (paper coordinates, β at its bound): the true model's 4 × 2 optimum, the camera
#: yawed at either side, and straight ahead
_SEED_MOUNTS = ((-0.093, -0.055, 0.754), (-0.15, -0.10, 0.85), (0.15, -0.10, 0.0))
#: seed zig-zags: (overlap, row-end offset, end-of-row scan, start scan, end scan, first_dir) —
#: rows stopping short of the view's reach, the start scan sweeping the corner behind the first
#: row and the end scan the last corner, with no, small or large end-of-row scans
_SEED_ZIGZAGS = ((0.0, -0.3, 0.0, -2.7, 1.5, 1.0), (0.0, -0.3, 0.7, -2.7, 1.5, 1.0),
                 (0.0, -0.3, 1.4, -1.5, 1.5, 1.0), (0.05, -0.15, 0.0, -2.7, 2.7, 0.0),
                 (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


def seed_designs(ctx: Context, n: int) -> np.ndarray:
    """Up to ``n`` starting designs, interleaved over the seed sweep directions (edges first),
    from :data:`_SEED_MOUNTS` × :data:`_SEED_ZIGZAGS`."""
    lo, hi = bounds(ctx)
    beta = ctx.cfg.mount_bounds[3][1]
    per_angle = []
    for k in range(len(ctx.seed_angles())):
        rows = []
        for (ov, end, scan, ss, es, d), (x, y, alpha) in itertools.product(_SEED_ZIGZAGS,
                                                                          _SEED_MOUNTS):
            rows.append([x, y, alpha, beta, k + 0.5, 0.0, ov, 0.02, 0.02, end, end, scan, scan,
                         ss, es, d])
        per_angle.append(rows)
    out = [r for group in zip(*per_angle, strict=True) for r in group]
    return np.clip(np.array(out[:max(1, n)]), lo, hi)


@dataclass(frozen=True)
class Progress:
    generation: int
    generations: int
    best_coverage: float
    #: mission time of the member the selection (``plan_bed``'s ``select``) picks from the
    #: front so far; NaN while no member meets the request's limits
    best_time_s: float
    evaluations: int
    elapsed_s: float
    #: evaluations of the local refinement done so far (None during NSGA-II), of
    #: ``refine_evals``
    refined: int | None = None
    refine_evals: int = 0


@dataclass
class CeilingResult:
    """A ceiling's Pareto front, the selected plan and its figures."""

    bed: Bed
    cfg: CeilingConfig
    designs: np.ndarray             # (N, len(VARIABLES))
    objectives: np.ndarray          # (N, 4), see OBJECTIVES
    selected: int
    plan: Plan
    roles: list[MotionRole]
    cells: list[int | None]
    decomposition: Decomposition
    visible: VisibleTarget
    visible_m2: float
    figures: dict
    wall_s: float
    cpu_s: float
    evaluations: int
    context: Context

    def coverage_map(self) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
        """(seen, visible target, extent) rasters of the selected plan, ``[iy, ix]``: draw
        with ``imshow(..., origin="lower", extent=extent)``; missed = visible & ~seen."""
        ctx = self.context
        seen = coverage_mask(self.plan, ctx, self.designs[self.selected])
        x0, y0 = ctx.origin
        return seen, ctx.mask, (x0, x0 + ctx.grid.length_m, y0, y0 + ctx.grid.width_m)

    def coverage_fraction(self) -> np.ndarray:
        return 1.0 - self.objectives[:, 0] / self.visible_m2

    def design_json(self, i: int) -> dict[str, float]:
        return {k: float(x) for k, x in zip(VARIABLES, self.designs[i], strict=True)}


def select_default(objs: np.ndarray, visible_m2: float, margin: float = COVERAGE_MARGIN,
                   floor: float = COVERAGE_FLOOR) -> int:
    """The quickest member whose coverage is within ``margin`` of the best coverage found —
    but never below ``floor`` when the best reaches it (a flyable trade, not the slowest plan
    for the last hundredth of a per cent, nor a quick one that misses what could be seen)."""
    cov = 1.0 - objs[:, 0] / visible_m2
    best = float(cov.max())
    need = best - margin if best < floor else max(best - margin, floor)
    ok = np.nonzero(cov >= need - 1e-12)[0]
    return int(ok[np.argmin(objs[ok, 2])])


#: above this outline area a bed is *large* (B4's 240 m² office): smaller budget and screen
LARGE_BED_M2 = 100.0
#: seed designs screened per seed direction on a large bed (the first two zig-zags × the three
#: mounts); smaller beds screen all of them
LARGE_BED_SEEDS_PER_ANGLE = 2 * 3


def default_budget(bed: Bed) -> tuple[int, int]:
    """(population, generations) that plan the bed within about a minute on two cores (a
    large bed within 10 minutes): the evaluation cost grows with the bed's area (rows, cells,
    connectors, raster), so the budget shrinks."""
    area = bed.outline.area
    if area <= 10.0:
        return 40, 25
    if area <= 70.0:
        return 24, 12
    if area <= LARGE_BED_M2:
        return 24, 10
    return 16, 8


def screen_count(ctx: Context) -> int:
    """How many seed designs :func:`plan_bed` screens: all of them, or on a large bed
    :data:`LARGE_BED_SEEDS_PER_ANGLE` per seed direction (one evaluation of B4 costs seconds)."""
    if ctx.bed.outline.area <= LARGE_BED_M2:
        return 10**6
    return LARGE_BED_SEEDS_PER_ANGLE * len(ctx.seed_angles())


def _screen(candidates: np.ndarray, pool: WorkerPool, search: list[int], keep: int
            ) -> tuple[np.ndarray, int]:
    """The ``keep`` best seed designs (non-dominated rank, then coverage) of all candidates:
    every seed direction × mount × zig-zag is evaluated once, so a small population starts
    from the good ones instead of the first few. Returns them and the evaluations spent."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    F = pool.evaluate(candidates)
    fronts = NonDominatedSorting().do(F[:, search])
    order: list[int] = []
    for front in fronts:
        order.extend(sorted((int(i) for i in front), key=lambda i: float(F[i, 0])))
    return candidates[order[:keep]], len(candidates)


def plan_bed(bed: Bed, cfg: CeilingConfig | None = None, *, pop: int = 40, gens: int = 25,
             seed: int = 1, workers: int = 2,
             progress: Callable[[Progress], None] | None = None,
             select: Callable[[np.ndarray, float], int] | None = None) -> CeilingResult:
    """NSGA-II over :data:`VARIABLES` on the four :data:`OBJECTIVES` of ``bed``. Same seed →
    same front. ``progress`` after every generation and every batch of the refinement;
    ``select(objectives, visible_m2)`` picks
    the plan (default :func:`select_default`)."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.callback import Callback
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    cfg = cfg if cfg is not None else CeilingConfig()
    search = list(cfg.search)
    t0 = time.perf_counter()
    cpu0 = _cpu_s()
    ctx = Context(bed, cfg)
    lo, hi = bounds(ctx)
    candidates = seed_designs(ctx, screen_count(ctx))
    build(candidates[0], ctx)                  # a bed the robot cannot plan fails here
    pool = _Pool(ctx, workers)

    class _Problem(Problem):
        def __init__(self) -> None:
            super().__init__(n_var=len(VARIABLES), n_obj=len(search), xl=lo, xu=hi)

        def _evaluate(self, x, out, *args, **kwargs):
            full = pool.evaluate(np.asarray(x))
            out["F"] = full[:, search]
            out["full"] = full

    pick = select or select_default

    def emit(F: np.ndarray, generation: int, evaluations: int, refined: int | None) -> None:
        if progress is None:
            return
        cov = 1.0 - F[:, 0] / max(ctx.visible_m2, 1e-12)
        try:           # the time of the plan the selection would pick now, by the same rule
            time_s = float(F[pick(F, ctx.visible_m2), 2])
        except UsageError:                         # no member meets the request's limits yet
            time_s = math.nan
        progress(Progress(generation, gens, float(cov.max()), time_s, evaluations,
                          time.perf_counter() - t0, refined, cfg.refine_evals))

    class _Cb(Callback):
        def notify(self, algorithm):
            emit(algorithm.opt.get("full"), int(algorithm.n_gen),
                 int(algorithm.evaluator.n_eval), None)

    try:
        seeds, screened = _screen(candidates, pool, search, max(1, pop // 2))
        rng = np.random.default_rng(seed)
        init = np.vstack([seeds, lo + rng.random((pop - len(seeds), len(lo))) * (hi - lo)])
        res = minimize(_Problem(), NSGA2(pop_size=pop, sampling=init, eliminate_duplicates=True),
                       ("n_gen", gens), seed=seed, callback=_Cb(), verbose=False)
        n_eval = int(res.algorithm.evaluator.n_eval) + screened
        seen = [np.atleast_2d(res.opt.get("full"))]

        def refining(x: np.ndarray) -> np.ndarray:
            """An evaluation of the refinement, reported as progress like a generation."""
            f = pool.evaluate(x)
            seen.append(f)
            done = sum(len(s) for s in seen[1:])
            emit(np.vstack(seen), gens, n_eval - screened + done, done)
            return f

        def default_pick(f: np.ndarray) -> int:
            """Where the walks start, whatever ``select`` is: the refined front is then the
            same for every rule, which chooses from it."""
            return select_default(f, ctx.visible_m2)

        X, F, refined = refine(np.atleast_2d(res.X), seen[0], refining, default_pick, lo, hi,
                               len(ctx.seed_angles()), cfg.refine_evals, 2 * workers,
                               np.random.default_rng(seed), search,
                               COVERAGE_MARGIN * ctx.visible_m2)
        n_eval += refined
    except BaseException:
        pool.close(abort=True)
        raise
    pool.close()
    order = np.argsort(F[:, 2])
    X, F = X[order], F[order]
    i = _confirm_floor(X, F, ctx, (select or select_default)(F, ctx.visible_m2),
                       select or select_default)
    meta = {"model": "ceiling", "design": {k: float(x) for k, x in zip(VARIABLES, X[i],
                                                                     strict=True)}}
    b = build(X[i], ctx, meta=meta)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    figures = report(b, ctx, X[i])
    b.plan.meta.update({"objectives": dict(zip(OBJECTIVES, map(float, F[i]), strict=True)),
                        "ceiling": figures, "wall_s": wall})
    return CeilingResult(bed, cfg, X, F, i, b.plan, b.roles, b.cells, b.decomposition, ctx.vt,
                         ctx.visible_m2, figures, wall, cpu, n_eval, ctx)


def report(b: Built, ctx: Context, design: Vector) -> dict:
    """The figures of a built plan: coverage of the visible target (raster), unseeable area,
    path, time, energy, cells and the lower bounds for its footprint."""
    v = np.asarray(design, float)
    miss = missed_m2(b.plan, ctx, v[:4])
    fp = FootprintSize.of(_footprint_robot(ctx.cfg.camera, _mount(v)))
    bd: Bounds = lower_bounds(ctx.visible_m2, ctx.vt.pieces, fp, ctx.cfg.limits,
                              ctx.cfg.energy)
    turning = sum(abs(m.delta_rad) for m in plan_moves(b.plan) if m.kind == "rotate")
    return {"coverage_visible": 1.0 - miss / ctx.visible_m2 if ctx.visible_m2 else 1.0,
            "area_missed_m2": miss, "visible_m2": ctx.visible_m2,
            "target_m2": float(ctx.vt.target.area), "unseeable_m2": float(ctx.vt.unseeable.area),
            "path_m": b.plan.path_length_m, "time_s": b.time_s, "energy_j": b.energy_j,
            "rotation_total_rad": turning, "cells": len(b.decomposition.cells),
            "sweep_rad": b.decomposition.phi_rad, "resolution_m": ctx.grid.resolution_m,
            "footprint": {"area_m2": fp.area_m2, "width_max_m": fp.width_max_m,
                          "width_row_m": fp.width_row_m, "r_max_m": fp.r_max_m},
            "bounds": bd.to_json()}


def _cpu_s() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime
