"""Agreement of recent beacon fixes: the only way a fix may *place* the robot.

A fused fix is gated against the prediction, so one multipath outlier (0.5–2 m off; in a steel
plenum about one fix in twenty) cannot move the estimate. Two moments have no prediction to gate
against: the filter's start and a reacquisition after the estimate was found wrong. Taking a
single fix there let one outlier place the robot up to 2 m off (the fault campaign's
``beacon-outliers`` failed that way whenever the first fix was the outlier). Here a position is
offered only when ``need`` of the last ``window`` fixes lie within ``radius_m`` of their
component-wise median, and it is that median.

Pure and small: the runtime's hedgehog device uses it for the first pose, the EKF for
reacquiring.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from statistics import median


@dataclass(frozen=True)
class Agreement:
    """What the recent fixes agree on: the median position and how many fixes back it."""

    x_m: float
    y_m: float
    support: int


class FixConsensus:
    """Feed fixes in arrival order; :meth:`add` returns an :class:`Agreement` once enough agree.

    ``radius_m`` bounds the spread of the agreeing fixes, so it must cover the beacon's noise
    and the distance the robot moves across ``window`` fixes (at rest at the start; a few cm
    at row speed between reacquisition fixes)."""

    def __init__(self, need: int = 3, window: int = 5, radius_m: float = 0.10) -> None:
        if not 1 <= need <= window:
            raise ValueError(f"need {need} must be within 1..window {window}")
        if not radius_m > 0:
            raise ValueError(f"radius_m must be > 0, got {radius_m!r}")
        self.need = need
        self.radius_m = radius_m
        self._recent: deque[tuple[float, float]] = deque(maxlen=window)

    def add(self, x_m: float, y_m: float) -> Agreement | None:
        self._recent.append((x_m, y_m))
        if len(self._recent) < self.need:
            return None
        mx = median(p[0] for p in self._recent)
        my = median(p[1] for p in self._recent)
        close = [p for p in self._recent if math.hypot(p[0] - mx, p[1] - my) <= self.radius_m]
        if len(close) < self.need:
            return None
        return Agreement(median(p[0] for p in close), median(p[1] for p in close), len(close))

    def __len__(self) -> int:
        return len(self._recent)

    def clear(self) -> None:
        self._recent.clear()
