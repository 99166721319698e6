"""Reorder what is left of a plan once a keep-out has cut it: the step both replanners share
(the robot's :mod:`raptor.mission.replan_local`, the planner service's
:mod:`raptor.footprint.replan`).

Why: both keep the rest of the plan, each straight cut to its clear parts, and join the parts by
shortest paths in the C-space. In the old order a keep-out that cuts two neighbouring rows is
detoured twice — out past it to finish the first row, back past it for the second row's other
part (B1 with an 8 cm box: 184 s against 100 s unobstructed). Visiting the pieces near the cut
in a better order, either way along each row, lets the robot finish one side of the obstacle
before it crosses to the other.

Contract (pure; ``motions`` is the rest, already cut, in the old order):

* :func:`units_of` — the *window*: from the start of the rest, each row straight is a unit,
  with what follows it without a gap up to a later straight of the same row (the planner's
  bypass round a rod between a row's pieces: connectors and turns) and then the scans that
  stand at its end; transitions, turns and connectors between units are glue (dropped when
  reordered: the caller joins the units again). The window stops before a scan anywhere else
  (a pocket's, a cell's start scan: it keeps its place), before a row of another cell, or
  after :data:`MAX_UNITS` units.
* :func:`best_order` — the order of the window's units and their directions that minimises
  the connector cost from ``start`` through every unit and on to ``exit_m`` (the start of what
  follows the window, or the plan's end; None: free): exact (Held–Karp over subsets, both
  directions, or each the planned way when not ``reversible`` — a sideways camera sees the
  other side of a reversed row, :func:`raptor.footprint.replan_seen.reversal_keeps_swath`),
  ``distances(P)`` the (m, m) connector costs between m points (the caller's C-space roadmap,
  asked once for all the window's points: it may crop its roadmap to them). None when it
  does not beat the old order by :data:`MIN_GAIN_M`: the planner's tour is kept as it was.
* :func:`reorder` — the rest with the window in that order: a reversed unit drives its
  straights backwards in reverse order (its turns dropped: the mission turns onto each
  straight, and the plan checks measure that turn), its end scans first, after a turn in place
  to the row's old heading (so each scan sweeps the arc it swept before). Every output motion
  names the input position it comes from.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from raptor.plan import Motion, MotionRole, Rotate, Straight

#: the most units reordered (2^n subsets: 10 is 15 ms of CPU here, ~50 ms on a Pi 4)
MAX_UNITS = 10
#: a new order must save at least this much connector (m) to replace the planner's
MIN_GAIN_M = 0.05
#: the cost of a connector that does not exist (keeps the search finite; such an order loses)
NO_WAY_M = 1e4
_SAME_M = 1e-6

#: P (m, 2) → (m, m) connector costs from P[i] to P[j], inf where there is none
Distances = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Unit:
    """Motions ``first`` (a row straight) to ``last`` (the last straight of that row in the
    chain) of the rest, then its end scans up to ``stop`` (exclusive)."""

    first: int
    last: int
    stop: int


def units_of(motions: Sequence[Motion]) -> tuple[list[Unit], int]:
    """The window's units and the position where what follows the window starts (its first
    row straight or scan; ``len(motions)`` when the window reaches the end)."""
    units: list[Unit] = []
    cell: int | None = None
    i = 0
    while i < len(motions) and len(units) < MAX_UNITS:
        m = motions[i]
        if isinstance(m, Straight) and m.row is not None:
            if units and m.cell != cell:
                break
            cell = m.cell
            last = j = i
            while j + 1 < len(motions) and _bypass(motions[j + 1], m.row) and \
                    math.dist(_start(motions[j + 1]), _end(motions[j])) < _SAME_M:
                j += 1
                nxt = motions[j]
                if isinstance(nxt, Straight) and nxt.row == m.row:
                    last = j
            stop = last + 1
            end = _end(motions[last])
            while stop < len(motions) and _scan_at(motions[stop], end):
                stop += 1
            units.append(Unit(i, last, stop))
            i = stop
        elif isinstance(m, Rotate) and m.role is MotionRole.SCAN:
            break
        else:
            i += 1
    tail = units[-1].stop if units else 0
    while tail < len(motions) and not _anchor(motions[tail]):
        tail += 1
    return units, tail


def best_order(start_m: tuple[float, float], ends: Sequence[tuple[tuple[float, float],
                                                                  tuple[float, float]]],
               exit_m: tuple[float, float] | None, distances: Distances,
               reversible: bool = True) -> list[tuple[int, bool]] | None:
    """See the module docstring; ``ends[u]`` is unit u's (start, end) driven forwards. The
    order as (unit, reversed) pairs, or None (keep the old order)."""
    n = len(ends)
    if n < 2:
        return None
    # state 2u: unit u forwards (enter at its start, leave at its end); 2u + 1: backwards;
    # point 1 + s is where state s enters, 1 + (s ^ 1) where it leaves
    pts = [start_m, *(p for a, b in ends for p in (a, b)), *([] if exit_m is None else [exit_m])]
    d = _finite(distances(np.array(pts, float)))
    leave = 1 + (np.arange(2 * n) ^ 1)
    first = d[0, 1:2 * n + 1]
    step = d[np.ix_(leave, np.arange(1, 2 * n + 1))]
    last = np.zeros(2 * n) if exit_m is None else d[leave, -1]
    if not reversible:
        first[1::2] = np.inf
        step[:, 1::2] = np.inf
    old = first[0] + sum(step[2 * u, 2 * u + 2] for u in range(n - 1)) + last[2 * (n - 1)]
    full = (1 << n) - 1
    dp = np.full((1 << n, 2 * n), np.inf)
    parent = np.full((1 << n, 2 * n), -1, dtype=int)
    for u in range(n):
        dp[1 << u, 2 * u:2 * u + 2] = first[2 * u:2 * u + 2]
    for mask in range(1, full):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        cand = row[:, None] + step
        best_from = cand.argmin(axis=0)
        best = cand[best_from, np.arange(2 * n)]
        for v in range(n):
            if mask >> v & 1:
                continue
            nxt = mask | 1 << v
            for s in (2 * v, 2 * v + 1):
                if best[s] < dp[nxt, s]:
                    dp[nxt, s] = best[s]
                    parent[nxt, s] = best_from[s]
    total = dp[full] + last
    s = int(total.argmin())
    if not total[s] < old - MIN_GAIN_M:
        return None
    order: list[tuple[int, bool]] = []
    mask = full
    while s >= 0:
        order.append((s // 2, bool(s % 2)))
        prev = int(parent[mask, s])
        mask &= ~(1 << (s // 2))
        s = prev
    return order[::-1]


def reorder(motions: Sequence[Motion], start_m: tuple[float, float],
            end_m: tuple[float, float] | None, distances: Distances,
            reversible: bool = True) -> list[tuple[int, Motion]] | None:
    """The rest with its window reordered (see the module docstring), each motion with the
    position in ``motions`` it comes from; None when the old order stays. ``end_m``: where
    the plan must end when the window reaches the end of the rest (None: anywhere);
    ``reversible``: whether a row may be driven the other way
    (:func:`raptor.footprint.replan_seen.reversal_keeps_swath`)."""
    units, tail = units_of(motions)
    ends = [(_start(motions[u.first]), _end(motions[u.last])) for u in units]
    exit_m = _start(motions[tail]) if tail < len(motions) else end_m
    order = best_order(start_m, ends, exit_m, distances, reversible)
    if order is None:
        return None
    out: list[tuple[int, Motion]] = []
    for k, backwards in order:
        u = units[k]
        scans = [(i, motions[i]) for i in range(u.last + 1, u.stop)]
        if not backwards:
            out += [(i, motions[i]) for i in range(u.first, u.stop)]
            continue
        if scans:
            row = motions[u.last]
            assert isinstance(row, Straight)
            heading = math.atan2(row.to_m[1] - row.from_m[1], row.to_m[0] - row.from_m[0])
            out.append((u.last, Rotate(row.to_m, heading, row.cell, MotionRole.TURN)))
        out += scans
        out += [(i, replace(m, from_m=m.to_m, to_m=m.from_m))
                for i in range(u.last, u.first - 1, -1)
                if isinstance(m := motions[i], Straight)]
    return out + [(i, motions[i]) for i in range(tail, len(motions))]


def _bypass(m: Motion, row: int) -> bool:
    """Part of a row's chain: a straight of that row, a connector or a turn."""
    if isinstance(m, Rotate):
        return m.role is MotionRole.TURN
    return m.row == row or (m.row is None and m.role is MotionRole.CONNECTOR)


def _scan_at(m: Motion, p: tuple[float, float]) -> bool:
    return isinstance(m, Rotate) and m.role is MotionRole.SCAN and math.dist(m.at_m, p) < _SAME_M


def _anchor(m: Motion) -> bool:
    return (isinstance(m, Straight) and m.row is not None) or (
        isinstance(m, Rotate) and m.role is MotionRole.SCAN)


def _start(m: Motion) -> tuple[float, float]:
    return m.at_m if isinstance(m, Rotate) else m.from_m


def _end(m: Motion) -> tuple[float, float]:
    return m.at_m if isinstance(m, Rotate) else m.to_m


def _finite(a: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(a), a, NO_WAY_M)
