"""Safety monitors of the control loop: pure, clocked by the tick's nominal time.

Each turns a stream of observations into a reason to stop (a one-line string) or ``None``:

* :class:`BatteryMonitor` — main battery below the cut-off for longer than the delay (a short
  sag under acceleration is not a flat battery; a flat one must not be driven further).
* :class:`OverrunMonitor` — the loop started each tick more than one period late for longer
  than ``max_overrun_s``: the control loop has lost its rate, so the robot is not controlled.
* :class:`LoopTiming` — period, jitter and overrun statistics for telemetry and the benchmark
  (a bounded window of recent jitters for percentiles).
* :class:`HeadingCheck` — the beacon's track, while the robot drives straight, against the
  estimated heading: a robot told it faces east while it faces west drives into walls, and the
  estimator alone cannot tell (it trusts the heading it was given).
* :func:`status_fault` — the reason a RoboClaw status word means "stop".

The runtime decides what each reason does (fault the mission, cut the motors).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from typing import Any

from drivers.roboclaw.codec import Status


class BatteryMonitor:
    def __init__(self, cutoff_v: float, delay_s: float) -> None:
        self.cutoff_v, self.delay_s = cutoff_v, delay_s
        self._low_since: float | None = None

    def update(self, t_s: float, battery_v: float) -> str | None:
        if battery_v >= self.cutoff_v:
            self._low_since = None
            return None
        if self._low_since is None:
            self._low_since = t_s
        if t_s - self._low_since >= self.delay_s:
            return (f"main battery {battery_v:.2f} V below the cut-off {self.cutoff_v:.2f} V "
                    f"for {t_s - self._low_since:.1f} s")
        return None


class OverrunMonitor:
    """Stop when one stall, or a run of late ticks, keeps the loop off its schedule for
    ``max_overrun_s``. ``late_s`` is how late the tick started after its scheduled time."""

    def __init__(self, period_s: float, max_overrun_s: float) -> None:
        self.period_s, self.max_overrun_s = period_s, max_overrun_s
        self._late_since: float | None = None

    def update(self, t_s: float, late_s: float) -> str | None:
        if late_s <= self.period_s:
            self._late_since = None
            return None
        if self._late_since is None:
            self._late_since = t_s - late_s
        behind_s = t_s - self._late_since
        if behind_s >= self.max_overrun_s:
            return (f"control loop off its {self.period_s * 1e3:.0f} ms schedule for "
                    f"{behind_s:.2f} s")
        return None


def _percentile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return 0.0
    i = min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))
    return sorted_values[i]


class LoopTiming:
    """Jitter = how late a tick started after its nominal time; an overrun = a tick missed
    entirely (started more than one period late)."""

    def __init__(self, period_s: float, window: int = 3000) -> None:
        self.period_s = period_s
        self.ticks = 0
        self.overruns = 0
        self.max_jitter_s = 0.0
        self._jitter: deque[float] = deque(maxlen=window)
        self._wake: deque[float] = deque(maxlen=window)

    def record(self, late_s: float, missed_ticks: int, wake_s: float) -> None:
        self.ticks += 1
        self.overruns += missed_ticks
        self._jitter.append(late_s)
        self._wake.append(wake_s)
        self.max_jitter_s = max(self.max_jitter_s, late_s)

    def jitters(self) -> list[float]:
        return list(self._jitter)

    def as_dict(self) -> dict[str, Any]:
        jit = sorted(self._jitter)
        wakes = list(self._wake)
        periods = sorted(b - a for a, b in itertools.pairwise(wakes))
        return {
            "rate_hz": 1.0 / self.period_s,
            "ticks": self.ticks,
            "overruns": self.overruns,
            "period_p50_s": _percentile(periods, 0.5),
            "jitter_p50_s": _percentile(jit, 0.5),
            "jitter_p99_s": _percentile(jit, 0.99),
            "jitter_max_s": self.max_jitter_s,
        }


def status_fault(name: str, status: Status) -> str | None:
    """A stop reason for a RoboClaw status word with an error or E-stop bit, else ``None``."""
    if status.estop:
        return f"{name}: E-stop input active (status 0x{status.raw:08x})"
    if status.fault:
        return f"{name}: controller fault {status.flags!r} (status 0x{status.raw:08x})"
    return None


class HeadingCheck:
    """Compares the estimated heading with the direction the beacon antenna moves in.

    Fed the estimate every tick (:meth:`on_estimate`) and every beacon fix (:meth:`on_fix`):
    while the robot drives straight (``|v| >= min_speed_m_s``, ``|ω| <= max_omega_rad_s``) the
    antenna moves along the heading (backwards: against it), whatever the lever arm. Once it
    has moved ``track_m`` since the straight run began (or since the last comparison), the
    bearing of that track is compared with the heading; beyond ``tolerance_rad``,
    :attr:`disagreement` holds the reason until :meth:`reset` (a new pose). A turn restarts the
    track. ``checks`` counts the comparisons made.
    """

    def __init__(self, *, track_m: float = 0.30, tolerance_rad: float = math.radians(45),
                 min_speed_m_s: float = 0.03, max_omega_rad_s: float = 0.15) -> None:
        self.track_m, self.tolerance_rad = track_m, tolerance_rad
        self.min_speed_m_s, self.max_omega_rad_s = min_speed_m_s, max_omega_rad_s
        self.disagreement: str | None = None
        self.checks = 0
        self._yaw_rad: float | None = None
        self._forward = True
        self._anchor: tuple[float, float] | None = None

    def reset(self) -> None:
        self.disagreement = None
        self._yaw_rad = None
        self._anchor = None

    def on_estimate(self, yaw_rad: float, v_m_s: float, omega_rad_s: float) -> None:
        if abs(v_m_s) >= self.min_speed_m_s and abs(omega_rad_s) <= self.max_omega_rad_s:
            self._yaw_rad, self._forward = yaw_rad, v_m_s > 0
        else:
            self._yaw_rad = self._anchor = None

    def on_fix(self, x_m: float, y_m: float) -> None:
        if self._yaw_rad is None:
            return
        if self._anchor is None:
            self._anchor = (x_m, y_m)
            return
        dx, dy = x_m - self._anchor[0], y_m - self._anchor[1]
        moved_m = math.hypot(dx, dy)
        if moved_m < self.track_m:
            return
        self._anchor = (x_m, y_m)
        self.checks += 1
        bearing = math.atan2(dy, dx) + (0.0 if self._forward else math.pi)
        error = math.remainder(bearing - self._yaw_rad, math.tau)
        if abs(error) > self.tolerance_rad and self.disagreement is None:
            self.disagreement = (
                f"heading {self._yaw_rad:.2f} rad disagrees with the beacon's track "
                f"{math.remainder(bearing, math.tau):.2f} rad over {moved_m:.2f} m "
                "(set the pose again)")
