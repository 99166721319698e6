"""Blocked or stuck: the wheels turn, the body does not move as they claim. Pure, no clock.

A robot pushing against a box, a rod or a web higher than its wheels keeps its encoders turning
(the wheels slip or spin), so the odometry goes on while the body stays. Two independent
witnesses see it:

* **The beacon, for travel.** Each fix (its centre, through the lever arm) is compared with
  the wheels' dead reckoning at the fix's own time: the residual ``r = beacon − odometry`` is
  constant while the wheels tell the truth (up to slow drift, which a reference ``a`` follows
  with time constant ``reference_time_constant_s``) and falls behind by the wheels' travel
  when the body is held. So each fix since a candidate onset ``j`` (every fix of the last
  ``beacon_window_s`` while the wheels claim travel) is weighed by the log-likelihood ratio of
  "held since j" against "free": the lag ``l = (a_j − r)·u`` along the way the wheels claim
  to move (``u``), against the reference as it was at ``j`` (frozen: a held body's lag must
  not be absorbed while it grows), and ``μ`` the wheels' travel since ``j`` (what a held
  body's lag is): ``(l·μ − μ²/2) / σ²`` with ``σ = beacon_noise_m``, ``l`` clipped at
  ``μ + LAG_CLIP·σ`` (one fix's 4σ noise must not weigh like a held body's lag). Blocked
  when the best onset's sum exceeds ``beacon_llr_threshold`` (a matched filter for a ramp:
  a held body at 0.2 m/s makes it within about 0.45 s of contact, 6–7 fixes), the mean lag
  of its last :data:`RECENT_FIXES` fixes is at least ``beacon_lag_min_m`` (still growing, not
  a step that stayed), and both confirmations below agree. A short transient (a T-bar web the
  wheels climb, a slip in a turn) leaves a lag of a centimetre or two that no ramp fits. A
  reference younger than a few fixes (after an outage) is too noisy to serve an onset
  (:data:`MATURE_REF_VAR`).

  Why two confirmations: with 2 cm of noise per fix and 1.25 cm of lag per fix at 0.2 m/s,
  the beacon alone cannot separate a held body from a run of unlucky fixes within 0.5 s well
  enough for a whole mission — a B3 demo fired on open floor after 737 s, and a simulated
  free run of 1000 s did at 614 s (five fixes 1.5σ behind, then one 4σ; they look like a
  hold, and no beacon test that fires within 0.5 s can tell). So:

  - *heading-free*: a wrong heading makes the same lag (the odometry runs one way, the body
    another), so over the span since the onset (at least :data:`MOVED_SPAN_S`) the beacon's
    own displacement (means of :data:`RECENT_FIXES` fixes at each end) must be less than
    ``beacon_moved_fraction`` of the wheels' claim plus :data:`MOVED_NOISE_M` (a body held
    still or sliding along a face passes; one driving at full speed another way does not);
  - *pushing*: a held body's motors work against what holds it — the currents of a free body
    rolling straight are a fraction of an ampere (0.07 A in the simulator), pushing a box or
    spinning against a step several (3.1 A): a motor's latest current (the energy meter polls
    them at 25 Hz while moving, :meth:`on_currents`) must be at least ``current_gate_a``.
    Without current readings (none for :data:`CURRENT_STALE_S`, or the gate 0) the beacon
    decides alone. A body that *rotates* draws more: the wheels scrub sideways, a Coulomb
    friction that is near its full value at a few hundredths of a rad/s (1.1 A in the
    simulator's in-place turns and the ramps into and out of them) — the currents of a
    rotating body say nothing of a push. So a current at the gate confirms a push (and lowers
    the threshold to ``beacon_llr_threshold_pushing``) only while the gyro saw the body hold
    its heading (the mean magnitude of its rates over the last :data:`CURRENT_SPAN_S` within
    ``current_gate_max_yaw_rate_rad_s``, as a held body's is); else the beacon decides alone,
    at ``beacon_llr_threshold`` (an unobstructed B3 demo fired twice in turns at a log-likelihood
    ratio of 7–8 before this rule). A current below the gate vetoes a detection either way.

  Without fixes (an outage) nothing accumulates; after a gap longer than ``beacon_gap_s`` the
  reference restarts at the next fix. A fix farther than ``beacon_outlier_m`` from the
  reference is an outlier (an ultrasound reflection) and skipped — a held body's lag reaches
  that only well after the detection.
* **The gyro, for turning.** The yaw rate the wheels claim (over the effective track, i.e. with
  the skid-steer's ``track_slip_factor``) against the gyro's: the missing rotation beyond
  ``rotation_missing_fraction`` of the claim is integrated; blocked when it exceeds
  ``rotation_threshold_rad`` (a corner turning into a rod).

Wheel speeds disagreeing (one side's front and back wheels, which share the ground) and the
motors' latest currents are reported with a detection (``evidence``).

:meth:`BlockedDetector.update` returns a :class:`Detection` once per episode (then the sums
restart); the caller stops the robot.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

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
#: a fix's lag counts at most this many ``beacon_noise_m`` beyond the held body's (one fix's
#: 4σ noise must not weigh like a held body's growing lag)
LAG_CLIP = 1.0
#: the currents' confirmation looks this far back, s (the energy meter polls them at 25 Hz
#: while moving), and without a reading this recent the beacon decides alone, s
CURRENT_SPAN_S = 0.3
CURRENT_STALE_S = 0.5
#: a reference serves as an onset's once its variance (in units of one fix's) is this low:
#: after an outage the first fixes' mean is too noisy to measure a lag against
MATURE_REF_VAR = 1 / 6


#: ``[blocked] replan``: what follows a back-off (``service``: the planner service, then the
#: local replan when no plan comes within ``replan_timeout_s``)
REPLAN_MODES = ("service", "local", "none")
#: the longest back-off (the mission's reverse primitive, :meth:`raptor.mission.machine.
#: MissionMachine.back_off`, holds it too)
BACKOFF_MAX_M = 0.25
#: the longest ``[blocked] replan_timeout_s`` (the robot holds still while it waits)
MAX_REPLAN_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class BlockedConfig:
    """``[blocked]``: see the module docstring; ``keepout_m`` (the side of the square keep-out
    marked at the contact), ``contact_margin_m`` (how far the keep-out also reaches back from
    the estimated contact towards the body: the contact is the mean of a few beacon fixes,
    a couple of centimetres off, and a replan turns as close to the keep-out as its clearance
    allows), ``backoff_m`` (how far the robot backs away along the way it came,
    at most 0.25 m; 0.2 m by default: room to turn in place for a replan, docs/runtime.md),
    ``backoff_speed_m_s``, ``same_place_m`` (a second detection within this distance of a
    marked keep-out asks for an operator), ``replan`` (after the back-off:
    ``"service"`` asks the planner service for the rest and, when no admissible plan comes
    within ``replan_timeout_s``, replans locally; ``"local"`` carries on by itself with
    :func:`raptor.mission.replan_local.replan_rest` around the keep-out; ``"none"`` waits for
    an operator — :mod:`raptor.runtime.blocked_replan`)."""

    enabled: bool = True
    beacon_noise_m: float = 0.02
    beacon_llr_threshold: float = 14.0
    beacon_llr_threshold_pushing: float = 6.0
    beacon_window_s: float = 1.5
    beacon_lag_min_m: float = 0.04
    beacon_moved_fraction: float = 0.6
    beacon_outlier_m: float = 0.25
    reference_time_constant_s: float = 1.0
    beacon_gap_s: float = 0.5
    current_gate_a: float = 1.0
    current_gate_max_yaw_rate_rad_s: float = 0.03
    rotation_missing_fraction: float = 0.5
    rotation_threshold_rad: float = 0.1
    min_claimed_omega_rad_s: float = 0.15
    keepout_m: float = 0.3
    contact_margin_m: float = 0.03
    backoff_m: float = 0.2
    backoff_speed_m_s: float = 0.05
    same_place_m: float = 0.25
    replan: str = "service"
    replan_timeout_s: float = 20.0

    def __post_init__(self) -> None:
        for name in ("beacon_noise_m", "beacon_llr_threshold", "beacon_llr_threshold_pushing",
                     "beacon_window_s",
                     "beacon_lag_min_m", "beacon_outlier_m", "reference_time_constant_s",
                     "beacon_gap_s", "current_gate_max_yaw_rate_rad_s",
                     "rotation_threshold_rad", "min_claimed_omega_rad_s",
                     "keepout_m", "backoff_speed_m_s", "same_place_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.contact_margin_m <= 0.05:
            raise ValueError(f"contact_margin_m must be in [0, 0.05] m (the back-off leaves "
                             f"room to turn for no more), got {self.contact_margin_m}")
        if not self.current_gate_a >= 0:
            raise ValueError(f"current_gate_a must be >= 0 (0: off), got {self.current_gate_a}")
        if not 0 < self.beacon_moved_fraction < 1:
            raise ValueError(f"beacon_moved_fraction must be in (0, 1), got "
                             f"{self.beacon_moved_fraction}")
        if not 0 < self.rotation_missing_fraction < 1:
            raise ValueError(f"rotation_missing_fraction must be in (0, 1), got "
                             f"{self.rotation_missing_fraction}")
        if self.replan not in REPLAN_MODES:
            raise ValueError(f"replan must be one of {', '.join(REPLAN_MODES)}, got "
                             f"{self.replan!r}")
        if not 0 < self.replan_timeout_s <= MAX_REPLAN_TIMEOUT_S:
            raise ValueError(f"replan_timeout_s must be in (0, {MAX_REPLAN_TIMEOUT_S:g}] s, got "
                             f"{self.replan_timeout_s}")
        if not 0 <= self.backoff_m <= BACKOFF_MAX_M:
            raise ValueError(f"backoff_m must be in [0, {BACKOFF_MAX_M:g}] m, got "
                             f"{self.backoff_m}")


class Motion(enum.StrEnum):
    TRAVEL = "travel"
    TURN = "turn"


class Push(enum.Enum):
    """What the motor currents say of a push (:meth:`BlockedDetector._pushing`)."""

    MEASURED = "measured"
    UNKNOWN = "unknown"
    NO = "no"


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


class _Odo(NamedTuple):
    """The wheels' odometry at ``t_s`` (a named tuple: one is made per encoder reading and per
    interpolation, several a tick)."""

    t_s: float
    x_m: float
    y_m: float
    s_m: float          # signed travel along the body
    theta_rad: float    # wheel-claimed rotation
    left_m: tuple[float, float]    # (front, back) wheel travel of the left side
    right_m: tuple[float, float]


class _Onset:
    """A candidate onset of a hold at fix time ``t_s``: the reference and the wheels' travel
    then, and the log-likelihood ratio summed since (mutable: one per fix, updated in place)."""

    __slots__ = ("llr", "ref", "s_m", "t_s")

    def __init__(self, t_s: float, ref: tuple[float, float], s_m: float) -> None:
        self.t_s = t_s
        self.ref = ref
        self.s_m = s_m
        self.llr = 0.0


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
        self._ref_var = 1.0
        self._onsets: deque[_Onset] = deque()
        self._recent: deque[tuple[tuple[float, float], float, float, float]] = deque(
            maxlen=RECENT_FIXES)
        self._fixes: deque[tuple[float, float, float]] = deque()
        self._last_fix_t = -math.inf
        self.travel_llr = 0.0
        self.turn_sum_rad = 0.0
        self._last_gyro_t: float | None = None
        self._rates: deque[tuple[float, float]] = deque()
        self._pending: tuple[Motion, int, str] | None = None
        self.currents_a: tuple[float, ...] = ()
        self._currents: dict[str, tuple[float, float]] = {}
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
        cfg = self.cfg
        lx, ly = self.lever_arm_m
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        cx, cy = x_m - (c * lx - s * ly), y_m - (s * lx + c * ly)
        r = (cx - odo.x_m, cy - odo.y_m)
        gap = t_s - self._last_fix_t
        if (self._ref is not None and gap <= cfg.beacon_gap_s and math.hypot(
                r[0] - self._ref[0], r[1] - self._ref[1]) > cfg.beacon_outlier_m):
            return   # an outlier (a reflection; the estimator gates it too) — after
            # beacon_gap_s of nothing else the reference restarts
        self._last_fix_t = t_s
        self._fixes.append((t_s, cx, cy))
        while self._fixes[0][0] < t_s - HISTORY_S:
            self._fixes.popleft()
        if self._ref is None or gap > cfg.beacon_gap_s:
            self._ref, self._ref_n, self._ref_var = r, 1, 1.0
            self._clear_travel()
            return
        v, direction = self._claimed(t_s)
        if abs(v) < CLAIM_SPEED_M_S:
            self._clear_travel()
        else:
            self._weigh(t_s, r, odo.s_m, direction, yaw_rad, v)
        # a new reference is the mean of its fixes until the time constant takes over (one
        # fix's 2 cm noise must not bias the lags of the next second)
        self._ref_n += 1
        alpha = max(1.0 - math.exp(-gap / cfg.reference_time_constant_s), 1 / self._ref_n)
        self._ref = (self._ref[0] + alpha * (r[0] - self._ref[0]),
                     self._ref[1] + alpha * (r[1] - self._ref[1]))
        self._ref_var = (1 - alpha) ** 2 * self._ref_var + alpha ** 2
        if abs(v) >= CLAIM_SPEED_M_S and self._ref_var <= MATURE_REF_VAR:
            self._onsets.append(_Onset(t_s, self._ref, odo.s_m))

    def _weigh(self, t_s: float, r: tuple[float, float], s_m: float, direction: int,
               yaw_rad: float, v: float) -> None:
        """This fix's evidence for every candidate onset (see the module docstring)."""
        cfg = self.cfg
        while self._onsets and self._onsets[0].t_s < t_s - cfg.beacon_window_s:
            self._onsets.popleft()
        ux, uy = direction * math.cos(yaw_rad), direction * math.sin(yaw_rad)
        self._recent.append((r, s_m, ux, uy))
        sigma = cfg.beacon_noise_m
        inv_var = 1.0 / sigma ** 2
        best: _Onset | None = None
        for o in self._onsets:
            mu = max(0.0, direction * (s_m - o.s_m))
            lag = min((o.ref[0] - r[0]) * ux + (o.ref[1] - r[1]) * uy, mu + LAG_CLIP * sigma)
            o.llr += (lag * mu - mu * mu / 2) * inv_var
            if best is None or o.llr > best.llr:
                best = o
        self.travel_llr = 0.0 if best is None else max(0.0, best.llr)
        if best is None or self._pending is not None or len(self._recent) < RECENT_FIXES:
            return
        pushing = self._pushing(t_s)
        threshold = (cfg.beacon_llr_threshold_pushing if pushing is Push.MEASURED
                     else cfg.beacon_llr_threshold)
        if best.llr <= threshold:
            return
        lags = [(best.ref[0] - rr[0]) * vx + (best.ref[1] - rr[1]) * vy
                for rr, _, vx, vy in self._recent]
        recent = sum(lags) / len(lags)
        if (recent >= cfg.beacon_lag_min_m and pushing is not Push.NO
                and self._held(t_s, best.t_s)):
            self._pending = (Motion.TRAVEL, direction,
                             f"beacon lags the wheels: log-likelihood ratio {best.llr:.1f} "
                             f"of a body held since {t_s - best.t_s:.2f} s (the last fixes "
                             f"{recent:.3f} m behind) at a claimed {abs(v):.2f} m/s")

    def _clear_travel(self) -> None:
        self._onsets.clear()
        self._recent.clear()
        self.travel_llr = 0.0

    def on_gyro(self, t_s: float, yaw_rate_rad_s: float) -> None:
        dt = 0.0 if self._last_gyro_t is None else max(0.0, t_s - self._last_gyro_t)
        self._last_gyro_t = t_s
        self._rates.append((t_s, abs(yaw_rate_rad_s)))
        while self._rates[0][0] < t_s - HISTORY_S:
            self._rates.popleft()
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

    def on_currents(self, t_s: float, source: str, currents_a: tuple[float, ...]) -> None:
        """One controller's (``source``) motor currents received at ``t_s``: the second witness
        of a travel detection and reported with every detection (see the module docstring)."""
        self._currents[source] = (t_s, max((abs(a) for a in currents_a), default=0.0))
        self.currents_a = tuple(a for _, (_, a) in sorted(self._currents.items()))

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
        self._clear_travel()
        self.turn_sum_rad = 0.0

    # ---- internals -------------------------------------------------------------------------

    def _held(self, t_s: float, onset_t_s: float) -> bool:
        """The heading-free confirmation (see the module docstring)."""
        t0 = min(onset_t_s, t_s - MOVED_SPAN_S)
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

    def _pushing(self, t_s: float) -> Push:
        """The currents' confirmation: ``MEASURED`` when a controller's latest reading, at
        most :data:`CURRENT_SPAN_S` old, has a motor at ``current_gate_a`` or more and the body
        held its heading meanwhile (:meth:`_steady`); ``UNKNOWN`` when no currents are known
        (none in the last :data:`CURRENT_STALE_S`, or the gate 0) or the body rotated (its
        scrub draws what a push would): then the beacon decides alone; else ``NO``."""
        gate = self.cfg.current_gate_a
        fresh = [a for t, a in self._currents.values() if t >= t_s - CURRENT_STALE_S]
        if gate <= 0 or not fresh:
            return Push.UNKNOWN
        if any(a >= gate for t, a in self._currents.values() if t >= t_s - CURRENT_SPAN_S):
            return Push.MEASURED if self._steady(t_s) else Push.UNKNOWN
        return Push.NO

    def _steady(self, t_s: float) -> bool:
        """The gyro saw the body hold its heading over the currents' span up to ``t_s`` (and
        since, up to the latest rate): the rates' mean magnitude within
        ``current_gate_max_yaw_rate_rad_s`` (the mean: a held body's single jolt is no turn),
        and at least one rate in the span (without a gyro, rotation cannot be ruled out)."""
        span = [w for t, w in self._rates if t >= t_s - CURRENT_SPAN_S]
        return bool(span) and sum(span) / len(span) <= self.cfg.current_gate_max_yaw_rate_rad_s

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
