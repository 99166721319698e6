"""The order in which a cell's rows are driven: boustrophedon or snake.

A cell's rows are tiled across it (index 0 at the entry wall, n − 1 at the far one). The
**boustrophedon** drives them in that order: each row change is one row pitch, and the cell
ends at its far wall. The **snake** (Fields2Cover's ``SnakeOrder``; here written from its
description, not its code) drives the even rows out — 0, 2, 4, … — and the odd rows back —
…, 5, 3, 1 — so the cell ends on row 1, beside the row it started on, at the price of row
changes two pitches wide (one at the turnaround). Its extra lateral travel is about the cell's
width, so it pays only when the boustrophedon's end is expensive to leave: a mission that must
return to the hatch it started from, round a corner or an obstacle, or a next cell beside the
entry. Which one a cell gets is part of its *mode*, chosen by the cell-order GTSP
(:func:`raptor.footprint.order.solve_order`) with the real cost of each.

Rows alternate their driving direction in driving order (the robot only drives forwards and
turns at the row ends), so a snake's row k is not driven the way the boustrophedon drives it:
its band (which side of the robot the lopsided view falls) follows the driving direction, and
:func:`raptor.footprint.ceiling` places each row for the direction it is driven in. With an odd
number of rows any order ends at the far *end* of its rows; the snake then still ends beside
the start across the rows.
"""

from __future__ import annotations

from enum import Enum


class RowOrder(Enum):
    BOUSTROPHEDON = "boustrophedon"
    SNAKE = "snake"


def drive_order(n: int, order: RowOrder) -> list[int]:
    """The tile indices (0 … n − 1, 0 at the entry wall) of a cell's rows in driving order.

    The snake keeps the driving direction of both wall rows (tiles 0 and n − 1) what the
    boustrophedon gives them: a lopsided view sees a wall's strip only from one direction,
    and the design's row count and first direction were chosen so that both walls are seen.
    Evens out and odds back puts tile n − 1 at an even position when n ≡ 0 or 3 (mod 4), the
    other parity than the boustrophedon's; then the top three tiles are driven one after
    the other at the turnaround instead (the same total lateral travel)."""
    if n < 0:
        raise ValueError(f"row count must be >= 0, got {n}")
    if order is RowOrder.BOUSTROPHEDON or n <= 2:
        return list(range(n))
    snake = list(range(0, n, 2)) + list(range(1, n, 2))[::-1]
    if snake.index(n - 1) % 2 == (n - 1) % 2:
        return snake
    if n == 3:
        return [0, 1, 2]        # the top three tiles are all of them: the boustrophedon
    rest = range(n - 3)
    out = [t for t in rest if t % 2 == 0]
    back = [t for t in rest if t % 2 == 1][::-1]
    down, up = [n - 1, n - 2, n - 3], [n - 3, n - 2, n - 1]
    a = out[-1]
    b = back[0] if back else None

    def jump(group: list[int]) -> int:
        return max(abs(group[0] - a), abs(group[-1] - b) if b is not None else 0)

    top = down if b is None or jump(down) <= jump(up) else up
    return out + top + back


def distinct(n: int, order: RowOrder) -> bool:
    """Whether ``order`` drives ``n`` rows differently from the boustrophedon (a snake of 3
    rows or fewer is the boustrophedon: the GTSP need not price it twice)."""
    return order is RowOrder.BOUSTROPHEDON or drive_order(n, order) != list(range(n))
