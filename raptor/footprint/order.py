"""Connectors and the order of the cells.

**Connectors** (:class:`Roadmap`) are shortest paths in the turning C-space
(:attr:`raptor.footprint.cspace.CSpace.turn`): a polyline whose every point keeps the body's
circle clear, so it may be driven at any heading and turned on anywhere — it can never cross a
hole, a hatch or a void. The shortest path among polygons bends only at the C-space's reflex
vertices, so the roadmap is the visibility graph of those vertices (built once per bed with
vectorised shapely segment tests, all-pairs distances by scipy's Dijkstra); a query adds its
end points and their visible vertices. Why not a library: the candidates (``extremitypathfinder``,
``pyvisgraph``) rebuild or re-query their graph per pair and are not installed here, while the
planner asks for hundreds of pairs per evaluation in one min-plus product over the cached
all-pairs matrix.

**Cell order** (:func:`solve_order`): a small generalised travelling-salesman problem. Each cell
is driven in one of a few *modes* (the ceiling planner's four: entered at its bottom or its
top row, its first row driven either way — the entry corner, which fixes the exit corner); the
cost of a tour is the start connector, each cell's own time, the connectors between cells and
the end connector. Any number of modes M (``inner.shape[1]``). Up to :data:`EXACT_CELLS` cells
the Held–Karp dynamic programme over (visited set, last cell, mode) is solved exactly
(2ⁿ·(Mn)² operations, vectorised per set: 10 cells in a few ms). Above that, nearest-neighbour
construction followed by 2-opt and or-opt moves, the modes re-chosen optimally for each
sequence by a Viterbi pass. A dedicated solver (``elkai``/LKH, OR-Tools routing) would need
the GTSP transformed into an asymmetric TSP per evaluation; for the few dozen cells of a room
the DP and the local search are exact resp. within a few per cent and run in the optimiser's
inner loop without a subprocess or a solver start-up.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

EXACT_CELLS = 10
_VIS_TOL_M = 1e-6
_BATCH_HOLES = 256      # from this many segments on, holes are tested analytically


def _reflex_vertices(space: BaseGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The C-space's reflex vertices (where a shortest path may bend) and their ring
    neighbours before and after."""
    pts, prv, nxt = [], [], []
    for poly in shapely.get_parts(space):
        if not isinstance(poly, Polygon):
            continue
        poly = orient(poly, 1.0)
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)[:-1]
            if len(c) < 3:
                continue
            a = c - np.roll(c, 1, axis=0)
            b = np.roll(c, -1, axis=0) - c
            cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
            keep = cross < -1e-12
            pts.append(c[keep])
            prv.append(np.roll(c, 1, axis=0)[keep])
            nxt.append(np.roll(c, -1, axis=0)[keep])
    if not pts:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack(pts), np.vstack(prv), np.vstack(nxt)


def _tangent(u: np.ndarray, up: np.ndarray, un: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Whether the line u→other is tangent to the boundary at u (both of u's neighbours on
    one side of it): only such segments can be part of a shortest path bending at u."""
    d = other - u
    c1 = d[:, 0] * (up - u)[:, 1] - d[:, 1] * (up - u)[:, 0]
    c2 = d[:, 0] * (un - u)[:, 1] - d[:, 1] * (un - u)[:, 0]
    return c1 * c2 >= -1e-15


def _segments_enter(p: np.ndarray, q: np.ndarray, polys: np.ndarray, centres: np.ndarray,
                    r_in: np.ndarray, r_out: np.ndarray) -> np.ndarray:
    """Which segments p[i]→q[i] enter the interior of some convex polygon of ``polys``
    (K, M, 2) by more than the visibility tolerance. A segment passing within the inscribed
    radius ``r_in`` of a centre enters; one passing beyond the circumradius ``r_out`` does
    not; the pairs in between get a separating-axis test (all vectorised)."""
    d = q - p
    ln2 = np.maximum((d * d).sum(axis=1), 1e-30)
    out = np.zeros(len(p), bool)
    for lo in range(0, len(p), 2048):
        sl = slice(lo, lo + 2048)
        pc = centres[None, :, :] - p[sl, None, :]                         # (S, K, 2)
        t = np.clip((pc * d[sl, None, :]).sum(axis=2) / ln2[sl, None], 0.0, 1.0)
        near = p[sl, None, :] + t[..., None] * d[sl, None, :] - centres[None]
        d2 = (near * near).sum(axis=2)
        sure = (d2 < (np.maximum(r_in - _VIS_TOL_M, 0.0) ** 2)[None, :]).any(axis=1)
        out[sl] = sure
        band = (d2 < ((r_out + _VIS_TOL_M) ** 2)[None, :]) & ~sure[:, None]
        si, ki = np.nonzero(band)
        if not len(si):
            continue
        si = si + lo
        poly = polys[ki]                                                    # (C, M, 2)
        edge = np.roll(poly, -1, axis=1) - poly
        axes = np.concatenate([np.stack([edge[..., 1], -edge[..., 0]], axis=2),
                               np.stack([-d[si, 1], d[si, 0]], axis=1)[:, None, :]], axis=1)
        axes /= np.maximum(np.hypot(axes[..., 0], axes[..., 1]), 1e-30)[..., None]
        proj = np.einsum("cmk,cak->cam", poly, axes)                        # (C, A, M)
        a0 = np.einsum("ck,cak->ca", p[si], axes)
        a1 = np.einsum("ck,cak->ca", q[si], axes)
        # the depth to separate them along each axis; the interiors meet when it is > 0 on
        # every axis (a segment's projection on its own normal is a point: the polygon's
        # interval must straddle it)
        depth = np.minimum(proj.max(axis=2) - np.minimum(a0, a1),
                           np.maximum(a0, a1) - proj.min(axis=2))
        hit = (depth > _VIS_TOL_M).all(axis=1)
        out[si[hit]] = True
    return out


class Roadmap:
    """Shortest paths in one C-space polygon (bed frame). With ``base`` and ``holes`` (the
    polygon before convex holes — the rods' octagons — were cut from it), a segment's
    visibility is tested against ``base`` (few vertices) and the holes analytically instead
    of against the many-holed ``space``: the same answer, an order of magnitude faster."""

    def __init__(self, space: BaseGeometry, base: BaseGeometry | None = None,
                 holes: np.ndarray | None = None) -> None:
        self.space = space
        self._rows: dict[tuple[float, float], np.ndarray] = {}
        self._holes = np.zeros((0, 3, 2)) if holes is None or base is None else holes
        self._test = space.buffer(_VIS_TOL_M)
        shapely.prepare(self._test)
        self._base = (self._test if base is None or not len(self._holes)
                      else base.buffer(_VIS_TOL_M))
        shapely.prepare(self._base)
        self._centres = self._holes.mean(axis=1)
        rel = self._holes - self._centres[:, None, :]
        self._r_out = np.hypot(rel[..., 0], rel[..., 1]).max(axis=1)
        edge = np.roll(rel, -1, axis=1) - rel
        self._r_in = (np.abs(rel[..., 0] * edge[..., 1] - rel[..., 1] * edge[..., 0])
                      / np.maximum(np.hypot(edge[..., 0], edge[..., 1]), 1e-30)).min(axis=1)
        self.vertices, self._prev, self._next = _reflex_vertices(space)
        v = self.vertices
        n = len(v)
        if n:
            i, j = np.triu_indices(n, 1)
            tan = (_tangent(v[i], self._prev[i], self._next[i], v[j])
                   & _tangent(v[j], self._prev[j], self._next[j], v[i]))
            i, j = i[tan], j[tan]
            ok = self.visible(v[i], v[j])
            w = np.hypot(*(v[i] - v[j]).T)
            g = csr_matrix((np.r_[w[ok], w[ok]], (np.r_[i[ok], j[ok]], np.r_[j[ok], i[ok]])),
                           shape=(n, n))
            self.dist, self.pred = shortest_path(g, directed=False, return_predecessors=True)
        else:
            self.dist = np.zeros((0, 0))
            self.pred = np.zeros((0, 0), dtype=int)

    def visible(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Which segments p[i]→q[i] lie in the C-space."""
        p = np.atleast_2d(p)
        q = np.atleast_2d(q)
        if len(p) == 0:
            return np.zeros(0, bool)
        segs = shapely.linestrings(np.stack([p, q], axis=1))
        same = np.hypot(*(p - q).T) < 1e-12
        # a few segments: one GEOS test each against the whole space is cheaper than the
        # vectorised hole test's set-up
        split = len(self._holes) > 0 and len(p) >= _BATCH_HOLES
        test = self._base if split else self._test
        ok = shapely.covers(test, segs)
        if same.any():
            ok[same] = shapely.covers(test, shapely.points(p[same]))
        if split and ok.any():
            i = np.nonzero(ok)[0]
            ok[i] = ~_segments_enter(p[i], q[i], self._holes, self._centres, self._r_in,
                                    self._r_out)
        return ok

    def _to_vertices(self, p: np.ndarray) -> np.ndarray:
        """(m, V) distances to the visible vertices (inf where not visible); rows are cached
        per point (rows are placed on a lattice, so the same points come back)."""
        m, n = len(p), len(self.vertices)
        if n == 0 or m == 0:
            return np.full((m, n), np.inf)
        keys = [(round(float(x), 7), round(float(y), 7)) for x, y in p]
        todo = [i for i, k in enumerate(keys) if k not in self._rows]
        if todo:
            q = p[todo]
            pi = np.repeat(np.arange(len(q)), n)
            vi = np.tile(np.arange(n), len(q))
            vv = self.vertices[vi]
            tan = _tangent(vv, self._prev[vi], self._next[vi], q[pi])
            flat = np.zeros(len(pi), bool)
            flat[tan] = self.visible(q[pi][tan], vv[tan])
            ok = flat.reshape(len(q), n)
            d = np.hypot(q[:, None, 0] - self.vertices[None, :, 0],
                         q[:, None, 1] - self.vertices[None, :, 1])
            rows = np.where(ok, d, np.inf)
            if len(self._rows) > 50000:
                self._rows.clear()
            for i, r in zip(todo, rows, strict=True):
                self._rows[keys[i]] = r
        return np.array([self._rows[k] for k in keys])

    def distances(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(m, k) shortest-path lengths from every p to every q (inf: unreachable)."""
        p = np.asarray(p, float).reshape(-1, 2)
        q = np.asarray(q, float).reshape(-1, 2)
        m, k = len(p), len(q)
        pi = np.repeat(np.arange(m), k)
        qi = np.tile(np.arange(k), m)
        direct = np.where(self.visible(p[pi], q[qi]), np.hypot(*(p[pi] - q[qi]).T), np.inf)
        out = direct.reshape(m, k)
        if len(self.vertices) == 0:
            return out
        a = self._to_vertices(p)
        b = self._to_vertices(q)
        for r in range(m):
            ia = np.nonzero(np.isfinite(a[r]))[0]
            if not len(ia):
                continue
            t = (a[r][ia, None] + self.dist[ia]).min(axis=0)        # (V,) to each vertex
            out[r] = np.minimum(out[r], (t[None, :] + b).min(axis=1))
        return out

    def _seen_from(self, p: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Distances from the point ``p`` to the vertices ``idx`` (inf where not visible)."""
        vv = self.vertices[idx]
        pp = np.broadcast_to(p, vv.shape)
        ok = _tangent(vv, self._prev[idx], self._next[idx], pp)
        vis = np.zeros(len(idx), bool)
        if ok.any():
            vis[ok] = self.visible(pp[ok], vv[ok])
        return np.where(vis, np.hypot(*(vv - p).T), np.inf)

    def path(self, p: tuple[float, float], q: tuple[float, float]) -> list[tuple[float, float]]:
        """The shortest polyline p → q (end points included); ValueError if unreachable.

        Only vertices inside the ellipse |p − v| + |v − q| < the best length found so far
        are tested for visibility (nearest first, in growing batches): the first and the last
        bend of a shortest path lie in it, so the result is exact, and a short bypass round a
        rod tests a handful of vertices instead of all of them."""
        pa = np.asarray(p, float)
        qa = np.asarray(q, float)
        if self.visible(pa[None], qa[None])[0]:
            return [p, q]
        n = len(self.vertices)
        if n == 0:
            raise ValueError(f"no connector from {p} to {q}")
        lb = np.hypot(*(self.vertices - pa).T) + np.hypot(*(self.vertices - qa).T)
        order = np.argsort(lb)
        a = np.full(n, np.inf)
        b = np.full(n, np.inf)
        tested = np.zeros(n, bool)
        best, pos, batch = np.inf, 0, 16
        u = v = -1
        while True:
            if np.isfinite(best):
                idx = np.nonzero(~tested & (lb < best))[0]
            else:
                idx = order[pos:pos + batch]
                pos += batch
                batch *= 2
            if not len(idx):
                break
            tested[idx] = True
            a[idx] = self._seen_from(pa, idx)
            b[idx] = self._seen_from(qa, idx)
            ia = np.nonzero(np.isfinite(a))[0]
            ib = np.nonzero(np.isfinite(b))[0]
            if len(ia) and len(ib):
                tot = a[ia, None] + self.dist[np.ix_(ia, ib)] + b[None, ib]
                k = int(np.argmin(tot))
                if tot.flat[k] < best:
                    best = float(tot.flat[k])
                    u, v = int(ia[k // len(ib)]), int(ib[k % len(ib)])
        if not np.isfinite(best):
            raise ValueError(f"no connector from {p} to {q}")
        chain = [v]
        while chain[-1] != u:
            chain.append(int(self.pred[u, chain[-1]]))
        pts = [(float(self.vertices[i][0]), float(self.vertices[i][1]))
               for i in reversed(chain)]
        return [p, *pts, q]


@dataclass(frozen=True)
class Tour:
    """Cells in visiting order with the chosen mode of each, and the tour's cost."""

    cells: tuple[int, ...]
    modes: tuple[int, ...]
    cost: float
    #: what the indices in ``cells`` stand for (the caller's own cell numbers), when it says
    cell_ids: tuple[int, ...] = ()


def solve_order(inner: np.ndarray, trans: np.ndarray, start: np.ndarray,
                end: np.ndarray) -> Tour:
    """Cheapest tour: ``inner[i, m]`` a cell's own cost in mode m, ``trans[i, m, j, n]`` from
    cell i (mode m) to j (mode n), ``start[i, m]`` and ``end[i, m]`` the first and last
    connectors. Exact up to :data:`EXACT_CELLS` cells."""
    n = inner.shape[0]
    if n == 1:
        c = start[0] + inner[0] + end[0]
        m = int(np.argmin(c))
        return Tour((0,), (m,), float(c[m]))
    if n <= EXACT_CELLS:
        return _held_karp(inner, trans, start, end)
    return _local_search(inner, trans, start, end)


def _held_karp(inner, trans, start, end) -> Tour:
    n, nm_ = inner.shape
    t2 = trans.reshape(nm_ * n, nm_ * n) + inner.reshape(1, nm_ * n)
    size = 1 << n
    dp = np.full((size, nm_ * n), np.inf)
    back = np.full((size, nm_ * n), -1, dtype=np.int64)
    for j in range(n):
        dp[1 << j, nm_ * j:nm_ * j + nm_] = start[j] + inner[j]
    for mask in range(1, size):
        cur = dp[mask]
        if not np.isfinite(cur).any():
            continue
        cand = cur[:, None] + t2
        arg = np.argmin(cand, axis=0)
        best = cand[arg, np.arange(nm_ * n)]
        for k in range(n):
            if mask & (1 << k):
                continue
            nm = mask | (1 << k)
            sl = slice(nm_ * k, nm_ * k + nm_)
            better = best[sl] < dp[nm, sl]
            dp[nm, sl] = np.where(better, best[sl], dp[nm, sl])
            back[nm, sl] = np.where(better, arg[sl], back[nm, sl])
    full = size - 1
    total = dp[full] + end.reshape(nm_ * n)
    node = int(np.argmin(total))
    cost = float(total[node])
    seq = []
    mask = full
    while node >= 0:
        seq.append(node)
        prev = int(back[mask, node])
        mask &= ~(1 << (node // nm_))
        node = prev
    seq.reverse()
    return Tour(tuple(s // nm_ for s in seq), tuple(s % nm_ for s in seq), cost)


def _viterbi_batch(seqs: np.ndarray, inner, trans, start, end) -> np.ndarray:
    """Cost of each sequence (rows of ``seqs``, (C, n)) with its modes chosen optimally: the
    Viterbi recursion over the modes, vectorised over all candidate sequences at once."""
    n, nm_ = inner.shape
    step = (trans + inner[None, None, :, :]).transpose(0, 2, 1, 3).reshape(n * n, nm_, nm_)
    c = start[seqs[:, 0]] + inner[seqs[:, 0]]                            # (C, modes)
    for k in range(1, seqs.shape[1]):
        t = step[seqs[:, k - 1] * n + seqs[:, k]]                      # (C, m, m')
        c = (c[:, :, None] + t).min(axis=1)
    return (c + end[seqs[:, -1]]).min(axis=1)


def _viterbi(seq: list[int], inner, trans, start, end) -> tuple[float, list[int]]:
    cost = start[seq[0]] + inner[seq[0]]
    back = []
    for a, b in itertools.pairwise(seq):
        c = cost[:, None] + trans[a, :, b, :] + inner[b][None, :]
        back.append(np.argmin(c, axis=0))
        cost = c.min(axis=0)
    cost = cost + end[seq[-1]]
    m = int(np.argmin(cost))
    modes = [m]
    for bk in reversed(back):
        modes.append(int(bk[modes[-1]]))
    return float(cost[m]), modes[::-1]


def _local_search(inner, trans, start, end, starts: int = 4) -> Tour:
    n = inner.shape[0]
    pair = trans.min(axis=(1, 3))
    first = np.argsort(start.min(axis=1) + inner.min(axis=1))[:starts]
    best_tour: Tour | None = None
    for s0 in first:
        seq = [int(s0)]
        left = set(range(n)) - {seq[0]}
        while left:
            a = seq[-1]
            b = min(left, key=lambda j, a=a: float(pair[a, j]))  # type: ignore[misc]
            seq.append(b)
            left.remove(b)
        tour = _improve(seq, inner, trans, start, end)
        if best_tour is None or tour.cost < best_tour.cost:
            best_tour = tour
    assert best_tour is not None
    return best_tour


@functools.lru_cache(maxsize=64)
def _moves(n: int) -> np.ndarray:
    """Every 2-opt reversal and or-opt move (a segment of ≤ 3 cells moved elsewhere) of a
    sequence of ``n`` as index permutations, one per row."""
    s = np.arange(n)
    out = []
    for i in range(n - 1):
        for j in range(i + 1, n):
            out.append(np.r_[s[:i], s[i:j + 1][::-1], s[j + 1:]])
            if j - i < 3:
                seg = s[i:j + 1]
                rest = np.r_[s[:i], s[j + 1:]]
                for k in range(len(rest) + 1):
                    if k != i:
                        out.append(np.r_[rest[:k], seg, rest[k:]])
    return np.array(out, dtype=np.int64).reshape(-1, n)


def _improve(seq: list[int], inner, trans, start, end) -> Tour:
    """Best-improvement 2-opt and or-opt until no move improves the tour; every pass prices
    all moves in one vectorised Viterbi (modes re-chosen optimally for each sequence)."""
    best, modes = _viterbi(seq, inner, trans, start, end)
    while len(seq) > 1:
        cands = np.asarray(seq)[_moves(len(seq))]
        costs = _viterbi_batch(cands, inner, trans, start, end)
        k = int(np.argmin(costs))
        if not costs[k] < best - 1e-9:
            break
        seq = [int(c) for c in cands[k]]
        best, modes = _viterbi(seq, inner, trans, start, end)
    return Tour(tuple(seq), tuple(modes), best)


def polyline_turns(points: list[tuple[float, float]], heading_in: float | None,
                   heading_out: float | None) -> tuple[float, list[float]]:
    """(length, absolute turn angles) of driving a polyline, turning in place at its vertices,
    from ``heading_in`` and finally onto ``heading_out`` (None: no turn there)."""
    length = 0.0
    turns = []
    h = heading_in
    for a, b in itertools.pairwise(points):
        d = math.dist(a, b)
        if d < 1e-9:
            continue
        hb = math.atan2(b[1] - a[1], b[0] - a[0])
        if h is not None:
            turns.append(abs((hb - h + math.pi) % (2 * math.pi) - math.pi))
        h = hb
        length += d
    if heading_out is not None and h is not None:
        turns.append(abs((heading_out - h + math.pi) % (2 * math.pi) - math.pi))
    return length, turns
