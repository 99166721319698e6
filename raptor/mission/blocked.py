"""Blocked or stuck: the wheels turn, the body does not move as they claim. Pure, no clock.

A robot pushing against a box, a rod or a web higher than its wheels keeps its encoders turning
(the wheels slip or spin), so the odometry goes on while the body stays. Two independent
witnesses see it:

* **The beacon, for travel.** Each fix (its centre, through the lever arm) is compared with
  the wheels' dead reckoning at the fix's own time: the residual ``r = beacon − odometry`` is
  constant while the wheels tell the truth (up to slow drift, which a reference ``a`` follows
  with time constant ``reference_time_constant_s``) and falls behind at the claimed speed when
  the body is held. The lag ``(a − r)·u`` along the direction the wheels claim to move (``u``)
  (capped at ``beacon_lag_cap_m``: one fix's 4σ noise must not weigh like a held body's
  growing lag) feeds a one-sided CUSUM ``S ← max(0, S + lag − beacon_drift_m)``; blocked when
  ``S > beacon_threshold_m`` while the mean lag of the last :data:`RECENT_FIXES` fixes is at
  least ``beacon_lag_min_m`` (the lag is still growing, not a step that stayed). One fix's
  noise (2 cm) cannot fire it, a held body at 0.2 m/s does within about 0.45 s of contact
  (the lags of 5–7 fixes add up), and a short transient (a T-bar web the wheels climb, a slip
  in a turn) leaves a lag of a centimetre or two the reference absorbs. A wrong heading makes
  the same lag (the odometry runs one way, the body another), so the detection is confirmed
  heading-free: over the span the sum has grown (at least :data:`MOVED_SPAN_S`), the
  beacon's own displacement (means of :data:`RECENT_FIXES` fixes at each end) must be less
  than ``beacon_moved_fraction`` of the wheels' claim plus :data:`MOVED_NOISE_M`. A body held
  still or sliding along a face passes; a body driving at full speed in another direction
  (the heading check's case) does not. Without fixes (an outage) nothing accumulates; after a
  gap longer than ``beacon_gap_s`` the reference restarts at the next fix. A fix farther than
  ``beacon_outlier_m`` from the reference is an outlier (an ultrasound reflection) and skipped
  — a held body's lag reaches that only well after the detection.
* **The gyro, for turning.** The yaw rate the wheels claim (over the effective track, i.e. with
  the skid-steer's ``track_slip_factor``) against the gyro's: the missing rotation beyond
  ``rotation_missing_fraction`` of the claim is integrated; blocked when it exceeds
  ``rotation_threshold_rad`` (a corner turning into a rod).

Wheel speeds disagreeing (one side's front and back wheels, which share the ground) and the
motors' currents are reported with a detection (``evidence``) but do not decide it: on this
robot the currents are polled once per ``status_period_s`` (1 s), too slowly for 0.5 s.

:meth:`BlockedDetector.update` returns a :class:`Detection` once per episode (then the sums
restart); the caller stops the robot.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

#: how much wheel history is kept (beacon fixes arrive with their latency, ~0.06 s)
HISTORY_S = 2.0
#: the wheels claim motion when they move faster than this (translation), m/s
CLAIM_SPEED_M_S = 0.03
#: the span over which the claimed speeds are taken, s
CLAIM_SPAN_S = 0.1
#: how many of the latest fixes' lags must average ``beacon_lag_min_m``
RECENT_FIXES = 3
#: the beacon-displacement confirmation's allowance for the fixes' noise, m, and its least
#: span, s (long enough for the wheels' claim to exceed the noise allowance several times)
MOVED_NOISE_M = 0.02
MOVED_SPAN_S = 0.4


#: ``[blocked] replan``: what follows a back-off
REPLAN_MODES = ("local", "none")


@dataclass(frozen=True)
class BlockedConfig:
    """``[blocked]``: see the module docstring; ``keepout_m`` (the side of the square keep-out
    marked at the contact), ``backoff_m`` (how far the robot backs away along the way it came,
    at most 0.15 m, the default: room to turn in place for a replan),
    ``backoff_speed_m_s``, ``same_place_m`` (a second detection within this distance of a
    marked keep-out asks for an operator), ``replan`` (after the back-off:
    ``"local"`` carries on by itself with :func:`raptor.mission.replan_local.replan_rest`
    around the keep-out, ``"none"`` waits for an operator)."""

    enabled: bool = True
    beacon_drift_m: float = 0.02
    beacon_threshold_m: float = 0.08
    beacon_lag_min_m: float = 0.04
    beacon_moved_fraction: float = 0.6
    beacon_outlier_m: float = 0.25
    beacon_lag_cap_m: float = 0.05
    reference_time_constant_s: float = 1.0
    beacon_gap_s: float = 0.5
    rotation_missing_fraction: float = 0.5
    rotation_threshold_rad: float = 0.1
    min_claimed_omega_rad_s: float = 0.15
    keepout_m: float = 0.3
    backoff_m: float = 0.15
    backoff_speed_m_s: float = 0.05
    same_place_m: float = 0.25
    replan: str = "local"

    def __post_init__(self) -> None:
        for name in ("beacon_drift_m", "beacon_threshold_m", "beacon_lag_min_m", "beacon_outlier_m",
                     "beacon_lag_cap_m",
                     "reference_time_constant_s",
                     "beacon_gap_s", "rotation_threshold_rad", "min_claimed_omega_rad_s",
                     "keepout_m", "backoff_speed_m_s", "same_place_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.beacon_moved_fraction < 1:
            raise ValueError(f"beacon_moved_fraction must be in (0, 1), got "
                             f"{self.beacon_moved_fraction}")
        if not 0 < self.rotation_missing_fraction < 1:
            raise ValueError(f"rotation_missing_fraction must be in (0, 1), got "
                             f"{self.rotation_missing_fraction}")
        if self.replan not in REPLAN_MODES:
            raise ValueError(f"replan must be one of {', '.join(REPLAN_MODES)}, got "
                             f"{self.replan!r}")
        if not 0 <= self.backoff_m <= 0.15:
            raise ValueError(f"backoff_m must be in [0, 0.15] m, got {self.backoff_m}")


class Motion(enum.StrEnum):
    TRAVEL = "travel"
    TURN = "turn"


@dataclass(frozen=True)
class Detection:
    """Blocked at ``t_s``: the body's centre ``(x_m, y_m)``, heading ``yaw_rad``, the contact
    point estimate ``contact_m`` (the body's edge in the direction the wheels pushed),
    ``direction`` (+1 forward, −1 backward, 0 turning), and what was seen."""

    t_s: float
    motion: Motion
    x_m: float
    y_m: float
    yaw_rad: float
    contact_m: tuple[float, float]
    direction: int
    evidence: str


@dataclass(frozen=True)
class _Odo:
    t_s: float
    x_m: float
    y_m: float
    s_m: float          # signed travel along the body
    theta_rad: float    # wheel-claimed rotation
    left_m: tuple[float, float]    # (front, back) wheel travel of the left side
    right_m: tuple[float, float]


class BlockedDetector:
    """See the module docstring. ``metres_per_count``, ``track_eff_m`` (track × slip factor),
    ``lever_arm_m`` (the beacon's), ``half_length_m`` (the body's, for the contact point)."""

    def __init__(self, cfg: BlockedConfig, *, metres_per_count: float, track_eff_m: float,
                 lever_arm_m: tuple[float, float] = (0.0, 0.0),
                 half_length_m: float = 0.195) -> None:
        self.cfg = cfg
        self.m_per_count = metres_per_count
        self.track_eff_m = track_eff_m
        self.lever_arm_m = lever_arm_m
        self.half_length_m = half_length_m
        self._odo: deque[_Odo] = deque()
        self._counts: tuple[int, int, int, int] | None = None
        self._ref: tuple[float, float] | None = None
        self._ref_n = 0
        self._lags: deque[float] = deque(maxlen=RECENT_FIXES)
        self._fixes: deque[tuple[float, float, float]] = deque()
        self._sum_start_t: float | None = None
        self._last_fix_t = -math.inf
        self.travel_sum_m = 0.0
        self.turn_sum_rad = 0.0
        self._last_gyro_t: float | None = None
        self._pending: tuple[Motion, int, str] | None = None
        self.currents_a: tuple[float, ...] = ()
        self.detections = 0

    # ---- inputs ----------------------------------------------------------------------------

    def on_wheels(self, t_s: float, counts: tuple[int, int, int, int], yaw_rad: float) -> None:
        """Continuous forward-positive counts (front left, front right, back left, back
        right) at ``t_s``; ``yaw_rad`` the heading then (the estimate's)."""
        if self._counts is None or not self._odo:
            self._counts = counts
            z = (0.0, 0.0)
            self._odo.append(_Odo(t_s, 0.0, 0.0, 0.0, 0.0, z, z))
            return
        d = [(c - p) * self.m_per_count for c, p in zip(counts, self._counts, strict=True)]
        self._counts = counts
        last = self._odo[-1]
        dl, dr = (d[0] + d[2]) / 2, (d[1] + d[3]) / 2
        ds = (dl + dr) / 2
        left = (last.left_m[0] + d[0], last.left_m[1] + d[2])
        right = (last.right_m[0] + d[1], last.right_m[1] + d[3])
        self._odo.append(_Odo(t_s, last.x_m + ds * math.cos(yaw_rad),
                              last.y_m + ds * math.sin(yaw_rad), last.s_m + ds,
                              last.theta_rad + (dr - dl) / self.track_eff_m, left, right))
        while self._odo and self._odo[0].t_s < t_s - HISTORY_S:
            self._odo.popleft()

    def on_fix(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        """A beacon fix (the antenna's position) measured at ``t_s``."""
        odo = self._at(t_s)
        if odo is None:
            return
        lx, ly = self.lever_arm_m
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        cx, cy = x_m - (c * lx - s * ly), y_m - (s * lx + c * ly)
        r = (cx - odo.x_m, cy - odo.y_m)
        gap = t_s - self._last_fix_t
        if (self._ref is not None and gap <= self.cfg.beacon_gap_s and math.hypot(
                r[0] - self._ref[0], r[1] - self._ref[1]) > self.cfg.beacon_outlier_m):
            return   # an outlier (a reflection; the estimator gates it too) — after
            # beacon_gap_s of nothing else the reference restarts
        self._last_fix_t = t_s
        self._fixes.append((t_s, cx, cy))
        while self._fixes[0][0] < t_s - HISTORY_S:
            self._fixes.popleft()
        if self._ref is None or gap > self.cfg.beacon_gap_s:
            self._ref, self.travel_sum_m, self._ref_n = r, 0.0, 1
            self._lags.clear()
            return
        v, direction = self._claimed(t_s)
        if abs(v) < CLAIM_SPEED_M_S:
            self.travel_sum_m = max(0.0, self.travel_sum_m - self.cfg.beacon_drift_m)
            self._lags.clear()
        else:
            ux, uy = direction * math.cos(yaw_rad), direction * math.sin(yaw_rad)
            lag = min((self._ref[0] - r[0]) * ux + (self._ref[1] - r[1]) * uy,
                      self.cfg.beacon_lag_cap_m)
            was = self.travel_sum_m
            self.travel_sum_m = max(0.0, self.travel_sum_m + lag - self.cfg.beacon_drift_m)
            if self.travel_sum_m == 0.0:
                self._sum_start_t = None
            elif was == 0.0:
                self._sum_start_t = t_s
            self._lags.append(lag)
            recent = sum(self._lags) / len(self._lags)
            if (self.travel_sum_m > self.cfg.beacon_threshold_m and len(self._lags) == RECENT_FIXES
                    and recent >= self.cfg.beacon_lag_min_m and self._pending is None
                    and self._held(t_s)):
                self._pending = (Motion.TRAVEL, direction,
                                 f"beacon lags the wheels: {self.travel_sum_m:.3f} m summed "
                                 f"lag (this fix {lag:.3f} m) at a claimed "
                                 f"{abs(v):.2f} m/s")
        # a new reference is the mean of its fixes until the time constant takes over (one
        # fix's 2 cm noise must not bias the lags of the next second)
        self._ref_n += 1
        alpha = max(1.0 - math.exp(-gap / self.cfg.reference_time_constant_s), 1 / self._ref_n)
        self._ref = (self._ref[0] + alpha * (r[0] - self._ref[0]),
                     self._ref[1] + alpha * (r[1] - self._ref[1]))

    def on_gyro(self, t_s: float, yaw_rate_rad_s: float) -> None:
        dt = 0.0 if self._last_gyro_t is None else max(0.0, t_s - self._last_gyro_t)
        self._last_gyro_t = t_s
        w = self._claimed_omega(t_s)
        cfg = self.cfg
        if abs(w) < cfg.min_claimed_omega_rad_s:
            self.turn_sum_rad = 0.0
            return
        missing = (w - yaw_rate_rad_s) * math.copysign(1.0, w) \
            - cfg.rotation_missing_fraction * abs(w)
        self.turn_sum_rad = max(0.0, self.turn_sum_rad + missing * dt)
        if self.turn_sum_rad > cfg.rotation_threshold_rad and self._pending is None:
            self._pending = (Motion.TURN, 0,
                             f"gyro {yaw_rate_rad_s:.2f} rad/s against a claimed "
                             f"{w:.2f} rad/s ({self.turn_sum_rad:.3f} rad missing)")

    def on_currents(self, currents_a: tuple[float, ...]) -> None:
        """The latest motor currents (reported with a detection, see the module docstring)."""
        self.currents_a = currents_a

    # ---- the decision ----------------------------------------------------------------------

    def update(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> Detection | None:
        """A detection made since the last call (once per episode), at the pose now — for
        travel, at the mean of the latest fixes' centres (where the body is held)."""
        if self._pending is None or not self.cfg.enabled:
            self._pending = None
            return None
        motion, direction, why = self._pending
        if motion is Motion.TRAVEL and self._fixes:
            # where the beacon holds it, not the estimate the wheels dragged ahead
            last = list(self._fixes)[-RECENT_FIXES:]
            x_m = sum(f[1] for f in last) / len(last)
            y_m = sum(f[2] for f in last) / len(last)
        self.reset()
        self.detections += 1
        reach = self.half_length_m * direction
        contact = (x_m + reach * math.cos(yaw_rad), y_m + reach * math.sin(yaw_rad))
        return Detection(t_s, motion, x_m, y_m, yaw_rad, contact, direction,
                         why + self._wheel_evidence() + self._current_evidence())

    def reset(self) -> None:
        """Start over (after a detection, or once the robot stood still on purpose)."""
        self._pending = None
        self._ref = None
        self._lags.clear()
        self._sum_start_t = None
        self.travel_sum_m = self.turn_sum_rad = 0.0

    # ---- internals -------------------------------------------------------------------------

    def _held(self, t_s: float) -> bool:
        """The heading-free confirmation (see the module docstring)."""
        if self._sum_start_t is None:
            return False
        t0 = min(self._sum_start_t, t_s - MOVED_SPAN_S)
        before = [f for f in self._fixes if f[0] <= t0][-RECENT_FIXES:]
        after = list(self._fixes)[-RECENT_FIXES:]
        if not before:
            return False
        bx0, by0 = (sum(f[1] for f in before) / len(before), sum(f[2] for f in before) /
                    len(before))
        bx1, by1 = sum(f[1] for f in after) / len(after), sum(f[2] for f in after) / len(after)
        t_before = sum(f[0] for f in before) / len(before)
        t_after = sum(f[0] for f in after) / len(after)
        a, b = self._at(t_before), self._at(t_after)
        if a is None or b is None:
            return False
        moved = math.hypot(bx1 - bx0, by1 - by0)
        return moved < self.cfg.beacon_moved_fraction * abs(b.s_m - a.s_m) + MOVED_NOISE_M

    def _at(self, t_s: float) -> _Odo | None:
        """The odometry at ``t_s`` (linear between samples; the nearest end outside)."""
        odo = self._odo
        if not odo or t_s < odo[0].t_s - CLAIM_SPAN_S:
            return None
        if t_s >= odo[-1].t_s:
            return odo[-1]
        later = odo[-1]
        for o in reversed(odo):   # the times asked for are recent: search from the end
            if o.t_s <= t_s:
                f = (t_s - o.t_s) / (later.t_s - o.t_s)
                return _Odo(t_s, o.x_m + f * (later.x_m - o.x_m),
                            o.y_m + f * (later.y_m - o.y_m), o.s_m + f * (later.s_m - o.s_m),
                            o.theta_rad + f * (later.theta_rad - o.theta_rad),
                            later.left_m, later.right_m)
            later = o
        return odo[0]

    def _span(self, t_s: float) -> tuple[_Odo, _Odo] | None:
        end = self._at(t_s)
        start = self._at(t_s - CLAIM_SPAN_S)
        if end is None or start is None or end.t_s - start.t_s <= 0:
            return None
        return start, end

    def _claimed(self, t_s: float) -> tuple[float, int]:
        span = self._span(t_s)
        if span is None:
            return 0.0, 0
        a, b = span
        v = (b.s_m - a.s_m) / (b.t_s - a.t_s)
        return v, 1 if v >= 0 else -1

    def _claimed_omega(self, t_s: float) -> float:
        span = self._span(t_s)
        if span is None:
            return 0.0
        a, b = span
        return (b.theta_rad - a.theta_rad) / (b.t_s - a.t_s)

    def _wheel_evidence(self) -> str:
        if len(self._odo) < 2:
            return ""
        a, b = self._odo[max(0, len(self._odo) - 26)], self._odo[-1]
        worst = max(abs((b.left_m[0] - a.left_m[0]) - (b.left_m[1] - a.left_m[1])),
                    abs((b.right_m[0] - a.right_m[0]) - (b.right_m[1] - a.right_m[1])))
        return f"; front/back wheels differ by {worst:.3f} m over the last 0.5 s"

    def _current_evidence(self) -> str:
        if not self.currents_a:
            return ""
        return "; motor currents " + ", ".join(f"{a:.1f}" for a in self.currents_a) + " A"
