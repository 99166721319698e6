"""Boustrophedon decomposition of a ceiling's C-space into cells, for one sweep direction.

The bed is cut by row lines (constant ``y`` in the sweep frame of angle φ, see
:mod:`raptor.footprint.cspace`) every ``pitch_m``. On each line the straight-admissible set (the
row rectangle fits) is a union of intervals; a **run** is one such interval, or several joined
across a small obstacle, reduced to the stretch between its first and its last turning point
(rows start and end where the robot can turn in place).

* **Small obstacles do not fragment cells.** Two intervals of a line are joined into one run
  when what separates them is no longer along the row than ``bridge_m`` (default: the view's
  width across the row): a rod, a thin trapeze hanger, a short duct end. The run keeps the
  **break** — the last turning point before the obstacle and the first one after it — and the
  row is driven as two straights joined by a bypass (a shortest path in the turning C-space,
  built by :mod:`raptor.footprint.ceiling`), whose length and turns the objectives see.
* **Cells.** Consecutive lines' runs that overlap one-to-one belong to the same cell; a split
  or a merge (one run overlapping two) closes the cells involved and opens new ones — the
  events of a boustrophedon (Choset) decomposition, found on the lines rather than at the
  polygon's vertices. A step in a run's end by more than twice ``bridge_m`` from one line to
  the next (the inside corner of an L, not a hatch beside a wall) is an event too: the wall
  beyond the step then gets its own outer band, as every cell's walls do. Gradual width
  changes (a slanted wall) keep the cell. A side that borders other cells along ≥ 90 % of it
  is *open*: its rows are tiled up to the boundary, not beyond it.

Public API: :func:`line_runs` (runs of arbitrary lines, used for the real rows of a plan),
:func:`decompose` → :class:`Decomposition` of :class:`Cell` s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from raptor.footprint.cspace import CSpace, SweepFrame, complement, to_bed

DEFAULT_PITCH_M = 0.02
MIN_OVERLAP_M = 0.05
SLIVER_M = 0.3
#: a cell side counts as bordering another cell (not a wall) when this much of it is shared
SHARED_SIDE = 0.9


@dataclass(frozen=True)
class Run:
    """A drivable row line piece in the sweep frame: from x = ``a`` to x = ``b`` at ``y``,
    with ``breaks`` (leave_x, rejoin_x) where a bypass goes round a small obstacle."""

    y: float
    a: float
    b: float
    breaks: tuple[tuple[float, float], ...] = ()
    turns: tuple[tuple[float, float], ...] = ()     # where on it the robot may turn

    def turn_point(self, x: float, towards: float) -> float:
        """The turning point nearest ``x`` on the side of ``towards`` (a row end moved back
        into the turning space: a rod beside the line may forbid turning there)."""
        best = None
        for lo, hi in self.turns:
            if lo <= x <= hi:
                return x
            cand = hi if towards < x else lo
            if (cand - x) * (towards - x) >= 0 and (
                    best is None or abs(cand - x) < abs(best - x)):
                best = cand
        return x if best is None else best


@dataclass(frozen=True)
class Cell:
    """A cell of the decomposition: its lines' y (increasing) and turning extents."""

    index: int
    ys: np.ndarray
    a: np.ndarray
    b: np.ndarray
    open_lo: bool = False      # its lowest line borders other cells along ≥ 90 % (not a wall)
    open_hi: bool = False      # the same for its highest line

    @property
    def y_lo(self) -> float:
        return float(self.ys[0])

    @property
    def y_hi(self) -> float:
        return float(self.ys[-1])

    def extent_at(self, y: float) -> tuple[float, float]:
        i = int(np.argmin(np.abs(self.ys - y)))
        return float(self.a[i]), float(self.b[i])

    def polygon_sweep(self) -> Polygon:
        """The region its lines span (sweep frame, for pictures and the reports)."""
        if len(self.ys) == 1:
            y = float(self.ys[0])
            return Polygon([(self.a[0], y - 0.005), (self.b[0], y - 0.005),
                            (self.b[0], y + 0.005), (self.a[0], y + 0.005)])
        left = np.column_stack([self.a, self.ys])
        right = np.column_stack([self.b, self.ys])
        return Polygon(np.vstack([right, left[::-1]])).buffer(0)


@dataclass(frozen=True)
class Decomposition:
    phi_rad: float
    pitch_m: float
    bridge_m: float
    cells: tuple[Cell, ...]
    ys: np.ndarray                          # every line of the lattice (sweep frame)
    lines: tuple[tuple[Run, ...], ...]      # the runs of each line

    def line_at(self, y: float) -> tuple[float, tuple[Run, ...]]:
        """The lattice line nearest ``y``: rows are placed on lines (their runs are exact)."""
        step = (self.ys[-1] - self.ys[0]) / max(len(self.ys) - 1, 1)
        j = int(np.clip(round((y - self.ys[0]) / step) if step > 0 else 0, 0, len(self.ys) - 1))
        return float(self.ys[j]), self.lines[j]

    def polygons_bed(self) -> list[Polygon]:
        """Each cell's region in the bed frame."""
        out = []
        for c in self.cells:
            p = c.polygon_sweep()
            out.append(shapely.transform(p, lambda xy: to_bed(xy, self.phi_rad)))
        return out


def line_runs(cs: CSpace, fr: SweepFrame, ys: np.ndarray, bridge_m: float) -> list[list[Run]]:
    """The runs of each line ``y`` (sweep frame), left to right."""
    x0, x1 = fr.x_range
    hl = cs.row_half_length_m
    out: list[list[Run]] = []
    yl = [float(y) for y in ys]
    for y, blocked, turn in zip(yl, cs.row_blocked(fr, yl), cs.turn_intervals(fr, yl),
                                strict=True):
        free = complement(blocked, x0, x1)
        groups: list[list[tuple[float, float]]] = []
        for a, b in free:
            if groups and (a - groups[-1][-1][1]) - 2 * hl <= bridge_m:
                groups[-1].append((a, b))
            else:
                groups.append([(a, b)])
        runs = []
        for g in groups:
            spans = []
            turns: list[tuple[float, float]] = []
            for a, b in g:
                lo = np.maximum(turn[:, 0], a)
                hi = np.minimum(turn[:, 1], b)
                ok = hi >= lo
                if ok.any():
                    spans.append((float(lo[ok].min()), float(hi[ok].max())))
                    turns.extend((float(p), float(q)) for p, q in zip(lo[ok], hi[ok],
                                                                       strict=True))
            if spans:
                breaks = tuple((spans[i][1], spans[i + 1][0]) for i in range(len(spans) - 1))
                runs.append(Run(float(y), spans[0][0], spans[-1][1], breaks, tuple(turns)))
        out.append(runs)
    return out


def _shared(run: Run, others: list[Run]) -> float:
    """Share of ``run``'s length that the runs of the neighbouring line overlap."""
    if run.b <= run.a:
        return 0.0
    cover = sum(max(0.0, min(run.b, o.b) - max(run.a, o.a)) for o in others)
    return cover / (run.b - run.a)


def decompose(cs: CSpace, phi_rad: float, *, pitch_m: float = DEFAULT_PITCH_M,
              bridge_m: float) -> Decomposition:
    """Cells of the turning-reachable row lines for the sweep angle ``phi_rad``."""
    fr = cs.frame(phi_rad)
    _, y0, _, y1 = fr.turn.bounds
    n = max(2, int(np.ceil((y1 - y0) / pitch_m)) + 1)
    ys = np.linspace(y0 + 1e-6, y1 - 1e-6, n)
    lines = line_runs(cs, fr, ys, bridge_m)
    open_cells: dict[int, list[Run]] = {}     # index of the run on the last line → its cell
    closed: list[list[Run]] = []
    open_sides: dict[int, set[str]] = {}      # id(cell) → which sides border another cell
    prev: list[Run] = []
    for runs in lines:
        ov = np.array([[min(p.b, r.b) - max(p.a, r.a)
                        > min(MIN_OVERLAP_M, 0.5 * min(p.b - p.a, r.b - r.a)) for r in runs]
                       for p in prev], dtype=bool).reshape(len(prev), len(runs))
        nxt: dict[int, list[Run]] = {}
        for k, r in enumerate(runs):
            src = np.nonzero(ov[:, k])[0] if len(prev) else np.zeros(0, int)
            jump = len(src) == 1 and (abs(prev[int(src[0])].a - r.a) > 2 * bridge_m
                                      or abs(prev[int(src[0])].b - r.b) > 2 * bridge_m)
            if len(src) == 1 and ov[src[0]].sum() == 1 and int(src[0]) in open_cells \
                    and not jump:
                cell = open_cells.pop(int(src[0]))
                cell.append(r)
                nxt[k] = cell
            else:
                nxt[k] = [r]
                if _shared(r, prev) >= SHARED_SIDE:
                    open_sides.setdefault(id(nxt[k]), set()).add("lo")
        for p_idx, cell in open_cells.items():
            if _shared(prev[p_idx], runs) >= SHARED_SIDE:
                open_sides.setdefault(id(cell), set()).add("hi")
        closed.extend(open_cells.values())
        open_cells = nxt
        prev = runs
    closed.extend(open_cells.values())
    # slivers at the tips of a tilted C-space (one or two lines, a few cm long) are seen from
    # the neighbouring cell's rows; as cells of their own they would only add connectors
    kept = [c for c in closed
            if c[-1].y - c[0].y >= 2 * pitch_m or max(r.b - r.a for r in c) >= SLIVER_M]
    cells = []
    for i, runs in enumerate(sorted(kept, key=lambda c: (c[0].y, c[0].a))):
        sides = open_sides.get(id(runs), set())
        cells.append(Cell(i, np.array([r.y for r in runs]), np.array([r.a for r in runs]),
                          np.array([r.b for r in runs]), "lo" in sides, "hi" in sides))
    return Decomposition(phi_rad, pitch_m, bridge_m, tuple(cells), ys,
                         tuple(tuple(r) for r in lines))
