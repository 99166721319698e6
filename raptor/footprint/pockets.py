"""Pocket scans: the target a plan's rows and row ends leave unseen, scanned from a turning pose.

Rows see what their bands cover and row ends what the view reaches; a pocket beside a hatch,
behind a keep-out's end or in a corner the body cannot enter is seen by neither (B3: the
0.4 m strip between its hatch and the east wall). :func:`find_pockets` takes the missed
visible target of a built plan (a raster), groups it into connected pockets and, for each one
of at least ``min_cells``, picks greedily the turning poses (candidates: the turning C-space's
vertices moved a few millimetres inside, where corners next to pockets are) from which an
in-place rotation sees most of it, and the shortest arc of headings that sees at least
:data:`ARC_SHARE` of what that pose can see. The ceiling planner drives there from the
nearest row end, rotates through the arc, and drives back; the objectives pay for it.

Contract: poses are points of the turning space (every rotation there fits the body with its
clearance and tracking margin); headings are absolute (counter-clockwise from the bed's +x);
the footprint is the mount's, in the robot frame about the rotation centre.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

#: headings sampled per turn when a pose's arc is chosen
HEADINGS = 48
#: the arc must see this share of what a full turn at the pose would see
ARC_SHARE = 0.95
#: poses per pocket at most (a pocket between two corners needs two, a keep-out's middle one
#: from each side and each end, a strip along a wall one every metre; each must be worth
#: its cost)
POSES_PER_POCKET = 8
#: cells of one pocket tested per pose (a random but fixed subsample beyond)
SAMPLE_CELLS = 200
#: candidate poses per pocket tested exactly (those with most of it in the view's annulus)
POSES_TESTED = 6
#: candidates per pocket checked for being usable, the most promising first
CANDIDATES_CHECKED = 4 * POSES_TESTED
#: a pocket at least this long (m) and narrower than the view's band gets a pass
PASS_MIN_M = 0.8
#: lateral spacing of the placements of a pass tried, how many of the best are checked
#: against the C-space, and its cost per metre (at the transition speed)
PASS_STEP_M = 0.04
PASS_TRIES = 40
PASS_S_PER_M = 5.0
#: pockets per plan at most, the largest first
MAX_POCKETS = 48


@dataclass(frozen=True)
class Pocket:
    """One scan: drive to ``pose``, rotate through ``headings`` (absolute, in order; the first
    is turned onto, each next one reached the shorter way); ``gain_m2`` is what it sees of the
    missed target by the raster estimate. A *pass* (``end`` set) turns onto ``headings[0]``
    at ``pose`` and drives straight to ``end``: a strip along a wall or between rows, too
    long for a turn to see."""

    pose: tuple[float, float]
    headings: tuple[float, ...]
    gain_m2: float
    #: reached by one straight from its row end (a pose the turning space's mission piece
    #: does not connect to, e.g. behind rods), not by a connector
    direct: bool = False
    end: tuple[float, float] | None = None


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Points (…, 2) inside the convex polygon ``poly`` (counter-clockwise or clockwise):
    on the same side of every edge, one edge at a time (no (…, edges, 2) temporaries)."""
    px, py = points[..., 0], points[..., 1]
    pos = np.ones(px.shape, bool)
    neg = np.ones(px.shape, bool)
    for (ax, ay), (bx, by) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        cross = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
        pos &= cross >= 0
        neg &= cross <= 0
    return pos | neg


def _seen_by_heading(cells: np.ndarray, pose: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``[cell, heading]``: the cell lies in the footprint at that sampled heading."""
    h = np.arange(HEADINGS) * (2 * math.pi / HEADINGS)
    rel = cells - pose
    c, s = np.cos(h), np.sin(h)
    xr = rel[:, None, 0] * c + rel[:, None, 1] * s
    yr = -rel[:, None, 0] * s + rel[:, None, 1] * c
    return _inside(np.stack([xr, yr], axis=-1), fp)


def _arc(good: np.ndarray) -> tuple[int, int, int]:
    """(first heading index, arc length in steps, cells seen): the shortest arc of sampled
    headings that sees ≥ :data:`ARC_SHARE` of the cells some heading sees."""
    can = good.any(axis=1)
    need = math.ceil(ARC_SHARE * int(can.sum()))
    g = good[can].astype(np.int32)
    cs = np.concatenate([np.zeros((len(g), 1), np.int32), np.cumsum(np.hstack([g, g]), axis=1)],
                        axis=1)
    h0 = np.arange(HEADINGS)
    for length in range(HEADINGS):
        seen = ((cs[:, h0 + length + 1] - cs[:, h0]) > 0).sum(axis=0)
        k = int(np.argmax(seen))
        if seen[k] >= need:
            return k, length, int(seen[k])
    return 0, HEADINGS - 1, int(can.sum())


def _annulus(fp: np.ndarray) -> tuple[float, float]:
    """(nearest, farthest) distance of the footprint from the rotation centre: a rotation
    in place sees at most the annulus between them."""
    a, b = fp, np.roll(fp, -1, axis=0)
    e = b - a
    t = np.clip(-(a * e).sum(axis=1) / np.maximum((e * e).sum(axis=1), 1e-12), 0.0, 1.0)
    near = float(np.hypot(*(a + t[:, None] * e).T).min())
    if _inside(np.zeros((1, 2)), fp)[0]:
        near = 0.0
    return near, float(np.hypot(fp[:, 0], fp[:, 1]).max())


def _pass(cells: np.ndarray, footprint: np.ndarray,
          ok: Callable[[tuple[float, float], tuple[float, float]], bool]
          ) -> tuple[tuple[float, float], tuple[float, float], float, np.ndarray] | None:
    """The straight that sees most of an elongated pocket: along its principal axis (or the
    bed axis nearest to it), either way, at lateral placements every :data:`PASS_STEP_M`
    across the view's band, from where the footprint's near edge reaches the first cell in
    the band to where its far edge reaches the last. A straight's sweep is the convex hull
    of the footprint's two end copies, so what it sees is exact. Returns (start, end,
    heading, seen mask) of the best placement ``ok(start, end)`` admits, or None."""
    if len(cells) < 3:
        return None
    mean = cells.mean(axis=0)
    rel = cells - mean
    w, v = np.linalg.eigh(rel.T @ rel)
    pca = v[:, int(np.argmax(w))]
    snapped = np.array([1.0, 0.0]) if abs(pca[0]) >= abs(pca[1]) else np.array([0.0, 1.0])
    x_lo, x_hi = float(footprint[:, 0].min()), float(footprint[:, 0].max())
    w_lo, w_hi = float(footprint[:, 1].min()), float(footprint[:, 1].max())
    placements = []
    for ax in (pca, snapped):
        for sign in (1.0, -1.0):
            u = sign * ax
            left = np.array([-u[1], u[0]])
            along, lat = rel @ u, rel @ left
            if along.max() - along.min() < PASS_MIN_M:
                continue
            for off in np.arange(lat.min() - w_hi, lat.max() - w_lo, PASS_STEP_M):
                band = (lat - off >= w_lo) & (lat - off <= w_hi)
                if band.sum() >= 3:
                    placements.append((int(band.sum()), u, left, float(off), band, along))
    # a straight sees nothing outside its band: the band's count bounds what a placement sees
    placements.sort(key=lambda t: -t[0])
    cands: list[tuple[int, tuple[float, float], tuple[float, float], float, np.ndarray]] = []
    top: list[int] = []                        # the PASS_TRIES largest counts seen so far
    for bound, u, left, off, band, along in placements:
        if len(top) >= PASS_TRIES and bound <= top[0]:
            break                                  # no later placement enters the top
        a, b = float(along[band].min()) - x_lo, float(along[band].max()) - x_hi
        if b - a < 0.5 * PASS_MIN_M:
            continue
        h = math.atan2(u[1], u[0])
        c, sn = math.cos(h), math.sin(h)
        fp = footprint @ np.array([[c, -sn], [sn, c]]).T
        p0, p1 = mean + a * u + off * left, mean + b * u + off * left
        copies = np.vstack([fp + p0, fp + p1])
        seen = _inside(cells, copies[_hull(copies)])
        cands.append((int(seen.sum()), (float(p0[0]), float(p0[1])),
                      (float(p1[0]), float(p1[1])), h, seen))
        heapq.heappush(top, int(seen.sum()))
        if len(top) > PASS_TRIES:
            heapq.heappop(top)
    cands.sort(key=lambda t: -t[0])
    for n_seen, start, end, h, seen in cands[:PASS_TRIES]:
        if n_seen and ok(start, end):
            return start, end, h, seen
    return None


def _hull(pts: np.ndarray) -> np.ndarray:
    """Indices of the convex hull of ``pts`` (N, 2), counter-clockwise (monotone chain)."""
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    lower: list[int] = []
    upper: list[int] = []
    for seq, out in ((order, lower), (order[::-1], upper)):
        for i in seq:
            while len(out) >= 2:
                o, a = pts[out[-2]], pts[out[-1]]
                if (a[0] - o[0]) * (pts[i][1] - o[1]) - (a[1] - o[1]) * (pts[i][0] - o[0]) > 0:
                    break
                out.pop()
            out.append(int(i))
    return np.array(lower[:-1] + upper[:-1])


def find_pockets(missed: np.ndarray, origin: tuple[float, float], cell_m: float,
                 poses: np.ndarray, footprint: np.ndarray, min_cells: int,
                 usable: Callable[[tuple[float, float]], bool] | None = None,
                 cost_s: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                 rate_m2_s: float = 0.0,
                 pass_ok: Callable[[tuple[float, float], tuple[float, float]], bool] | None = None
                 ) -> list[Pocket]:
    """Scans for the missed raster ``missed[iy, ix]`` (cell (ix, iy) centred at
    origin + (ix + ½, iy + ½)·cell_m) from candidate ``poses`` (K, 2), with the mount's
    ``footprint`` (robot frame); pockets and gains below ``min_cells`` cells are left.

    ``cost_s(poses (K, 2), arcs_rad (K,))`` is what a scan at each pose costs in seconds (the
    detour there and back and the arc; default: nothing) and ``rate_m2_s`` what a second is
    worth: candidates are ranked by the net gain ``area − rate·cost`` their view's annulus
    promises, the best :data:`POSES_TESTED` of them for which ``usable(pose)`` holds (the plan
    can drive there: a pose in a piece of the turning space the mission does not reach may
    still be reached by a straight) are tested with every sampled heading, and the largest
    net gain wins — so a row end beside a small pocket beats a corner that sees a little
    more for a long detour, and a large pocket still gets the pose that sees most of it."""
    if len(footprint) < 3 or len(poses) == 0 or missed.sum() < min_cells:
        return []
    cost = cost_s if cost_s is not None else (lambda p, _arc: np.zeros(len(p)))
    cell_m2 = cell_m * cell_m
    step = 2 * math.pi / HEADINGS
    r_near, r_far = _annulus(footprint)
    lab, n = ndimage.label(missed)
    if n == 0:
        return []
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    big = [k for k in np.argsort(-sizes[1:]) + 1 if sizes[k] >= min_cells][:MAX_POCKETS]
    slices = ndimage.find_objects(lab)
    rng = np.random.default_rng(0)
    out: list[Pocket] = []
    for k in big:
        sl = slices[k - 1]
        iy, ix = np.nonzero(lab[sl] == k)
        cells = np.column_stack([origin[0] + (ix + sl[1].start + 0.5) * cell_m,
                                 origin[1] + (iy + sl[0].start + 0.5) * cell_m])
        scale = len(cells) / min(len(cells), SAMPLE_CELLS)
        if len(cells) > SAMPLE_CELLS:
            cells = cells[rng.choice(len(cells), SAMPLE_CELLS, replace=False)]
        lo, hi = cells.min(axis=0) - r_far, cells.max(axis=0) + r_far
        near = poses[((poses >= lo) & (poses <= hi)).all(axis=1)]
        if len(near) == 0:
            continue
        to_reach = rate_m2_s * cost(near, np.zeros(len(near)))
        left = np.ones(len(cells), bool)
        passed = False
        for _ in range(POSES_PER_POCKET):
            if left.sum() * scale < min_cells:
                break
            d = np.hypot(cells[None, left, 0] - near[:, None, 0],
                         cells[None, left, 1] - near[:, None, 1])
            ring = ((d >= r_near) & (d <= r_far)).sum(axis=1)
            best: tuple[float, np.ndarray, np.ndarray, int, int, int] | None = None
            tested = 0
            for i in np.argsort(to_reach - ring * scale * cell_m2)[:CANDIDATES_CHECKED]:
                if tested >= POSES_TESTED:
                    break
                if ring[i] * scale < min_cells:
                    continue
                p = near[i]
                if usable is not None and not usable((float(p[0]), float(p[1]))):
                    continue
                tested += 1
                good = np.zeros((len(cells), HEADINGS), bool)
                good[left] = _seen_by_heading(cells[left], p, footprint)
                if not good.any():
                    continue
                h0, length, seen = _arc(good)
                if seen * scale < min_cells:
                    continue
                net = seen * scale * cell_m2 - rate_m2_s * float(
                    cost(p[None], np.array([length * step]))[0])
                if best is None or net > best[0]:
                    best = (net, p, good, h0, length, seen)
            # what is left of the pocket may be a strip a pass sees better (one per pocket)
            found = None if passed or pass_ok is None else _pass(cells[left], footprint, pass_ok)
            if found is not None:
                p0, p1, h, seen_p = found
                ends = cost(np.array([p0, p1]), np.zeros(2))
                net = float(seen_p.sum()) * scale * cell_m2 - rate_m2_s * (
                    0.5 * float(ends.sum()) + PASS_S_PER_M * math.dist(p0, p1))
                if seen_p.sum() * scale >= min_cells and (best is None or net > best[0]) \
                        and (rate_m2_s == 0 or net > 0):
                    out.append(Pocket(p0, (math.remainder(h, 2 * math.pi),),
                                      float(seen_p.sum()) * scale * cell_m2, end=p1))
                    idx = np.nonzero(left)[0]
                    left[idx[seen_p]] = False
                    passed = True
                    continue
            if best is None or (rate_m2_s > 0 and best[0] <= 0):
                break
            _, p, good, h0, length, seen = best
            a, b = h0 * step, (h0 + length) * step
            heads = [a] if length == 0 else (
                [a, b] if b - a <= math.pi - 1e-6 else [a, 0.5 * (a + b), b])
            out.append(Pocket((float(p[0]), float(p[1])),
                              tuple(math.remainder(x, 2 * math.pi) for x in heads),
                              seen * scale * cell_m2))
            left &= ~good.any(axis=1)
    return out
