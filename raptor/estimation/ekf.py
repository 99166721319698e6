"""The robot's pose estimator: a filterpy EKF fusing four wheel encoders, the gyro and the beacon.

How time works. The filter advances in *encoder intervals*: each ``on_wheels`` call closes the
interval since the previous one, predicts across it with the skid-steer model (the interval's
mean speed and yaw rate are the control input) and then applies, at the interval's end, the mean
of the gyro samples that fell inside it (and the IMU heading if enabled). A beacon fix is late
(≈ 60 ms at 16 Hz): it is fused at the time it was taken — attached to the interval containing
that time, with the measurement model moving the interval-end state back to the fix's time — and
the intervals after it are replayed from a short history of states and inputs. When encoders stop,
intervals are closed by the IMU or beacon instead and predicted with a constant-velocity model
(dead reckoning on the last speeds, with the uncertainty growing fast).

Every measurement is accounted for in :attr:`PoseEstimator.stats`: accepted, gated (Mahalanobis
distance above the sensor's gate, tested *before* the update is committed), duplicates, out of
order (older than that sensor's previous one, older than the last ``set_pose``, or older than the
history), before start (taken before the time the estimator was created at — a start from a fix
is followed by fixes taken before that moment and delivered after it: expected, not a fault),
timeouts (fresh → stale transitions). Nothing is dropped silently.

:meth:`PoseEstimator.estimate` is pure; the measurement calls and :meth:`PoseEstimator.advance`
move the filter's notion of now (which timeouts are counted against).

All times are floats in seconds from the caller (event-loop time), so replays are deterministic.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from raptor.estimation import models as m
from raptor.estimation.config import EkfConfig, HeadingMode
from raptor.estimation.consensus import FixConsensus


class Health(enum.Enum):
    OK = "ok"
    DEGRADED = "degraded"
    """A sensor timed out: running on what is left (dead reckoning without the beacon)."""
    LOST = "lost"
    """Position uncertainty above ``EkfConfig.lost_position_sigma_m``: do not trust the pose."""


@dataclass(frozen=True)
class Estimate:
    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    v_m_s: float
    omega_rad_s: float
    cov: np.ndarray
    """3×3 covariance of (x_m, y_m, yaw_rad), read-only."""
    health: Health
    position_sigma_m: float
    """1σ position uncertainty along the worst axis."""
    gyro_bias_rad_s: float = 0.0
    odometry_scale: float = 1.0
    """Estimated ground travel per encoder travel (1 − rolling slip, wheel-size error)."""


@dataclass
class SensorStats:
    accepted: int = 0
    gated: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    timeouts: int = 0
    before_start: int = 0
    """Taken before the estimator's start time (not after a ``set_pose``: that is out of
    order); refused like out-of-order ones, but expected right after a start."""
    ignored: int = 0
    """Read but not used by design: IMU headings with ``heading_mode`` off, or all but the
    latest heading of an encoder interval."""

    def count(self, accepted: bool, n: int = 1) -> None:
        if accepted:
            self.accepted += n
        else:
            self.gated += n

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class _Interval:
    """One encoder interval: its inputs (kept for replay) and the posterior at its end."""

    t0_s: float
    t1_s: float
    v_m_s: float
    """Encoder speed (before the odometry scale) with wheels, the held speed without."""
    omega_rad_s: float
    has_wheels: bool
    standstill: bool = False
    gyro_rad_s: list[float] = field(default_factory=list)
    heading_rad: float | None = None
    heading_back_s: float = 0.0
    beacons: list[tuple[float, np.ndarray]] = field(default_factory=list)
    x: np.ndarray | None = None
    P: np.ndarray | None = None


class _SkidSteerEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the skid-steer prediction (its own ``predict_x`` is linear)."""

    x: np.ndarray
    P: np.ndarray

    def __init__(self) -> None:
        super().__init__(dim_x=m.DIM_X, dim_z=2)

    def predict_x(self, u=0) -> None:
        v_m_s, omega_rad_s, dt_s = u
        self.x = m.predict_state(self.x, v_m_s, omega_rad_s, dt_s)

    def predict_control(self, v_m_s: float, omega_rad_s: float, dt_s: float, F: np.ndarray,
                        Q: np.ndarray) -> None:
        self.F = F
        self.Q = Q
        self.predict(u=(v_m_s, omega_rad_s, dt_s))

    def gated_update(self, z: np.ndarray, H: np.ndarray, hx: np.ndarray, R: np.ndarray,
                     gate_sigma: float, angle: bool = False) -> bool:
        """Update with ``z`` unless its Mahalanobis distance exceeds ``gate_sigma`` (0: no gate).

        filterpy offers the distance only after it has corrected the state, so the distance is
        taken from the innovation ``y`` and ``S⁻¹`` its update formed (S is not formed twice)
        and a refused update is undone: the prior state and covariance are put back (filterpy
        replaces them, never writes into them). Its diagnostic attributes (``y``, ``S``, ``K``,
        ``x_post`` …) then describe the refused update.
        """
        x, P = self.x, self.P
        self.update(z, lambda _x: H, lambda _x: hx, R=R,
                    residual=m.wrap_residual if angle else np.subtract)
        if gate_sigma > 0.0:
            y = self.y
            d2 = float((y.T @ self.SI @ y)[0, 0])
            if not d2 <= gate_sigma * gate_sigma:
                self.x, self.P = x, P
                return False
        self.x[m.IYAW, 0] = m.wrap_angle(float(self.x[m.IYAW, 0]))
        self.P = 0.5 * (self.P + self.P.T)
        return True


def _position_sigma(P: np.ndarray) -> float:
    a, b, d = float(P[0, 0]), float(P[0, 1]), float(P[1, 1])
    return math.sqrt(max(0.0, 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)))


class PoseEstimator:
    """Planar pose of the robot in the bed frame from encoders, gyro (and heading) and beacon."""

    # set by _reset_pose (from __init__ on), read by methods defined before it
    _t1_s: float
    _beacon_reject_since: float | None
    _rejected: FixConsensus

    def __init__(self, config: EkfConfig, t0_s: float = 0.0,
                 pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.config = config
        self._kf = _SkidSteerEKF()
        c = config
        self._q_diag = np.diag([c.pose_walk_m_sqrt_s ** 2, c.pose_walk_m_sqrt_s ** 2,
                                c.yaw_walk_rad_sqrt_s ** 2, 0.0, 0.0,
                                c.gyro_bias_walk_rad_s_sqrt_s ** 2,
                                c.odometry_scale_walk_sqrt_s ** 2])
        self._r_beacon = np.eye(2) * c.beacon_sigma_m ** 2
        self._r_gyro = np.array([[c.gyro_sigma_rad_s ** 2]])
        #: the noise of a mean of n gyro samples, per n (the same few n every interval)
        self._r_gyro_n: dict[int, np.ndarray] = {}
        self._r_heading = np.array([[c.heading_sigma_rad ** 2]])
        self._lever = (float(c.beacon_lever_arm_m[0]), float(c.beacon_lever_arm_m[1]))
        self._stats = {name: SensorStats() for name in ("wheels", "imu", "heading", "beacon")}
        self._replays = 0
        self._reacquired = 0
        self._time_jumps = 0
        self._jump_candidate_s: float | None = None
        self._kf.x = np.zeros((m.DIM_X, 1))
        self._kf.x[m.IK, 0] = 1.0
        self._kf.P = np.diag([c.initial_position_sigma_m ** 2, c.initial_position_sigma_m ** 2,
                              c.initial_yaw_sigma_rad ** 2, 0.01, 0.01,
                              c.gyro_bias_sigma_rad_s ** 2, c.odometry_scale_sigma ** 2])
        self._last_counts: tuple[int, int, int, int] | None = None
        self._last_t = {"wheels": -math.inf, "imu": -math.inf, "beacon": -math.inf}
        self._last_seen = {"wheels": -math.inf, "imu": -math.inf, "beacon": -math.inf}
        self._stale = {"wheels": False, "imu": False, "beacon": False}
        self._timeout_s = {"wheels": c.wheel_timeout_s, "imu": c.imu_timeout_s,
                           "beacon": c.beacon_timeout_s}
        self._now_s = t0_s
        self._t_start_s = t0_s
        self._reset_pose(t0_s, *pose)

    # ---- public API ----

    def on_wheels(self, t_s: float, counts: tuple[int, int, int, int]) -> None:
        """Cumulative encoder counts (FL, FR, BL, BR), forward positive, read at ``t_s``."""
        st = self._stats["wheels"]
        try:
            now = tuple(map(int, counts))
        except (TypeError, ValueError, OverflowError):
            now = ()
        if len(now) != 4:
            st.gated += 1
            return
        if not self._in_order("wheels", t_s):
            return
        self._touch(t_s)
        prev, prev_t = self._last_counts, self._last_seen["wheels"]
        self._last_counts = now
        self._last_seen["wheels"] = t_s
        if prev is None or not math.isfinite(prev_t) or t_s <= self._t1_s:
            st.accepted += 1
            self._fresh("wheels", t_s)
            return
        dt_enc = t_s - prev_t
        deltas = (now[0] - prev[0], now[1] - prev[1], now[2] - prev[2], now[3] - prev[3])
        c = self.config
        max_counts = c.max_wheel_speed_m_s * dt_enc / c.metres_per_count
        if max(abs(deltas[0]), abs(deltas[1]), abs(deltas[2]), abs(deltas[3])) > max_counts:
            st.gated += 1
            self._close_interval(t_s, None)
            return
        st.accepted += 1
        self._fresh("wheels", t_s)
        v, w = m.skid_steer_speeds(deltas, dt_enc, c.metres_per_count, c.effective_track_m)
        self._close_interval(t_s, (v, w), standstill=not any(deltas))

    def on_imu(self, t_s: float, yaw_rate_rad_s: float, yaw_rad: float | None = None) -> None:
        """A gyro yaw rate (and optionally the device's heading) sampled at ``t_s``."""
        if not self._in_order("imu", t_s):
            return
        self._touch(t_s)
        if not math.isfinite(yaw_rate_rad_s) or not math.isfinite(
                0.0 if yaw_rad is None else yaw_rad):
            self._stats["imu"].gated += 1
            return
        self._pending_imu.append((t_s, float(yaw_rate_rad_s),
                                  None if yaw_rad is None else float(yaw_rad)))
        if t_s - max(self._last_seen["wheels"], self._t_reset_s) > self.config.wheel_timeout_s:
            self._close_interval(t_s, None)

    def on_beacon(self, t_meas_s: float, x_m: float, y_m: float) -> bool:
        """A beacon fix taken at ``t_meas_s`` (host time). Returns whether it was fused."""
        st = self._stats["beacon"]
        if not self._in_order("beacon", t_meas_s):
            return False
        self._touch(t_meas_s)
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            st.gated += 1
            return False
        z = np.array([[float(x_m)], [float(y_m)]])
        if t_meas_s - self._t1_s > self.config.wheel_timeout_s:
            self._close_interval(t_meas_s, None)
        k = self._interval_index(t_meas_s)
        if k is None:
            st.out_of_order += 1
            return False
        iv = self._history[k]
        assert iv.x is not None and iv.P is not None  # every interval in the history is closed
        back_s = iv.t1_s - t_meas_s
        kf = self._kf
        kf.x, kf.P = iv.x.copy(), iv.P.copy()
        H = m.beacon_jacobian(kf.x, *self._lever, back_s)
        hx = m.beacon_h(kf.x, *self._lever, back_s)
        if kf.gated_update(z, H, hx, self._r_beacon, self.config.beacon_gate_sigma):
            iv.beacons.append((back_s, z))
            iv.x, iv.P = kf.x.copy(), kf.P.copy()
            self._replay_after(k)
            st.accepted += 1
            self._fresh("beacon", t_meas_s)
            self._beacon_reject_since = None
            return True
        last = self._history[-1]
        assert last.x is not None and last.P is not None
        kf.x, kf.P = last.x.copy(), last.P.copy()
        st.gated += 1
        if self._beacon_reject_since is None:
            self._beacon_reject_since = t_meas_s
            self._rejected.clear()
        agreed = self._rejected.add(float(x_m), float(y_m))
        if agreed is not None and t_meas_s - self._beacon_reject_since >= self.config.reacquire_s:
            self._reacquire(np.array([[agreed.x_m], [agreed.y_m]]))
            self._fresh("beacon", t_meas_s)
            return True
        return False

    def estimate(self, t_s: float) -> Estimate:
        """The pose predicted from the filter's latest interval to ``t_s``. Pure: nothing
        changes, not even the filter's notion of now or the timeout counts (``health`` is
        judged at ``t_s``); see :meth:`advance` for that."""
        x, P = self._kf.x, self._kf.P
        dt = t_s - self._t1_s
        if dt != 0.0:
            v, w = float(x[m.IV, 0]), float(x[m.IW, 0])
            g = m.noise_jacobian(x, v, w, dt)
            F = m.dead_reckoning_jacobian(x, dt, g)
            x = m.predict_state(x, v, w, dt)
            # the noise Jacobian over |dt| is the one just made when dt > 0 (every tick)
            P = F @ P @ F.T + self._dead_reckoning_q(self._kf.x, abs(dt),
                                                     g if dt > 0.0 else None)
        cov = P[:3, :3].copy()
        cov.setflags(write=False)
        sigma = _position_sigma(P)
        px, py, yaw, v_m_s, w_rad_s, bias, scale = x[:, 0].tolist()
        return Estimate(t_s=t_s, x_m=px, y_m=py, yaw_rad=yaw, v_m_s=v_m_s,
                        omega_rad_s=w_rad_s, cov=cov,
                        health=self._health(t_s, sigma), position_sigma_m=sigma,
                        gyro_bias_rad_s=bias, odometry_scale=scale)

    def advance(self, t_s: float) -> None:
        """The caller's clock reached ``t_s`` with nothing more to feed: sensors silent beyond
        their timeout are counted as timed out (once per fresh → stale), and :attr:`stats`
        speaks of ``t_s``. Every measurement call does this for its own time; a caller whose
        sensors may all fall silent calls it once per tick. Never moves now backwards."""
        if math.isfinite(t_s):
            self._touch(t_s)

    def set_pose(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Reset the pose (and its uncertainty) at ``t_s``; older measurements are then refused."""
        if not all(math.isfinite(v) for v in (t_s, x_m, y_m, yaw_rad)):
            raise ValueError(f"set_pose needs finite values, got {(t_s, x_m, y_m, yaw_rad)!r}")
        self._touch(t_s)
        self._reset_pose(t_s, x_m, y_m, yaw_rad)

    @property
    def stats(self) -> dict:
        """Counters per sensor, the health at the latest time seen, replays and reacquisitions."""
        health = self.estimate(self._now_s).health.value
        out: dict = {name: s.as_dict() for name, s in self._stats.items()}
        out["health"] = health
        out["replays"] = self._replays
        out["reacquired"] = self._reacquired
        out["time_jumps"] = self._time_jumps
        return out

    # ---- internals ----

    def _reset_pose(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        c = self.config
        kf = self._kf
        kf.x = kf.x.copy()
        kf.x[m.IX, 0], kf.x[m.IY, 0] = x_m, y_m
        kf.x[m.IYAW, 0] = m.wrap_angle(yaw_rad)
        P = kf.P.copy()
        P[:3, :] = 0.0
        P[:, :3] = 0.0
        P[0, 0] = P[1, 1] = c.initial_position_sigma_m ** 2
        P[2, 2] = c.initial_yaw_sigma_rad ** 2
        kf.P = P
        self._t1_s = t_s
        self._t_reset_s = t_s
        self._history: deque[_Interval] = deque()
        self._history.append(_Interval(t_s, t_s, float(kf.x[m.IV, 0]), float(kf.x[m.IW, 0]),
                                       False, x=kf.x.copy(), P=kf.P.copy()))
        self._pending_imu: list[tuple[float, float, float | None]] = [
            s for s in getattr(self, "_pending_imu", []) if s[0] > t_s]
        self._heading_offset_rad: float | None = None
        self._beacon_reject_since = None
        self._rejected = FixConsensus(c.consensus_fixes, c.consensus_window, c.consensus_m)

    def _in_order(self, sensor: str, t_s: float) -> bool:
        """Refuse (and count) a duplicate or out-of-order measurement of ``sensor``."""
        st = self._stats[sensor]
        last = self._last_t[sensor]
        if not math.isfinite(t_s):
            st.out_of_order += 1
            return False
        if t_s == last:
            st.duplicates += 1
            return False
        if t_s < self._t_start_s and self._t_reset_s == self._t_start_s:
            st.before_start += 1
            return False
        if t_s < last or t_s < self._t_reset_s:
            st.out_of_order += 1
            return False
        if t_s > self._t1_s + self.config.max_time_jump_s:
            cand = self._jump_candidate_s
            if cand is None or abs(t_s - cand) > self.config.max_time_jump_s:
                self._jump_candidate_s = t_s
                st.out_of_order += 1
                return False
            self._time_jump(t_s)
        self._jump_candidate_s = None
        self._last_t[sensor] = t_s
        return True

    def _time_jump(self, t_s: float) -> None:
        """Move the filter's clock to ``t_s`` across a gap in which nothing was measured.

        Up to ``max_dead_reckoning_s`` it is dead reckoned (the uncertainty grows honestly, so
        the beacon is accepted again). Beyond, predicting would be fiction and numerically
        absurd: the speeds are zeroed (the motors stop when control is lost) and the position
        σ raised by 4× the ``lost`` bound, so health is ``lost`` until the beacon is back."""
        self._time_jumps += 1
        c, kf = self.config, self._kf
        if t_s - self._t1_s <= c.max_dead_reckoning_s:
            self._close_interval(t_s, None)
            return
        x, P = kf.x.copy(), kf.P.copy()
        for i in (m.IV, m.IW):
            x[i, 0] = 0.0
            P[i, :] = 0.0
            P[:, i] = 0.0
            P[i, i] = 0.01
        P[0, 0] += (4.0 * c.lost_position_sigma_m) ** 2
        P[1, 1] += (4.0 * c.lost_position_sigma_m) ** 2
        P[2, 2] += c.initial_yaw_sigma_rad ** 2
        kf.x, kf.P = x, P
        self._t1_s = t_s
        self._history.clear()
        self._history.append(_Interval(t_s, t_s, 0.0, 0.0, False, x=x.copy(), P=P.copy()))
        self._pending_imu = [s for s in self._pending_imu if s[0] > t_s]

    def _touch(self, t_s: float) -> None:
        if t_s > self._now_s:
            self._now_s = t_s
        self._check_timeouts(self._now_s)

    def _fresh(self, sensor: str, t_s: float) -> None:
        self._last_seen[sensor] = max(self._last_seen[sensor], t_s)
        self._stale[sensor] = False

    def _check_timeouts(self, t_s: float) -> None:
        t_reset_s, seen, timeout_s = self._t_reset_s, self._last_seen, self._timeout_s
        for sensor, stale in self._stale.items():
            if stale:
                continue
            last = seen[sensor]
            if t_s - (last if last >= t_reset_s else t_reset_s) > timeout_s[sensor]:
                self._stale[sensor] = True
                self._stats[sensor].timeouts += 1

    def _health(self, t_s: float, sigma_m: float) -> Health:
        if sigma_m > self.config.lost_position_sigma_m:
            return Health.LOST
        for sensor in self._stale:
            if t_s - max(self._last_seen[sensor], self._t_reset_s) > self._timeout_s[sensor]:
                return Health.DEGRADED
        return Health.OK

    def _dead_reckoning_q(self, x: np.ndarray, dt_s: float,
                          g: np.ndarray | None = None) -> np.ndarray:
        """``g``: :func:`~raptor.estimation.models.noise_jacobian` of ``x`` over ``dt_s``, if
        the caller has it already."""
        c = self.config
        if g is None:
            g = m.noise_jacobian(x, float(x[m.IV, 0]), float(x[m.IW, 0]), dt_s)
        q_u = np.array([c.dead_reckoning_accel_m_s2 ** 2 * dt_s,
                        c.dead_reckoning_yaw_accel_rad_s2 ** 2 * dt_s])
        return (g * q_u) @ g.T + self._q_diag * dt_s  # g @ diag(q_u) @ g.T, bit for bit

    def _close_interval(self, t1_s: float, control: tuple[float, float] | None,
                        standstill: bool = False) -> None:
        """Close the interval ending at ``t1_s`` (``control`` None: no encoder data) and run it.

        ``standstill``: no wheel moved by a count, so the robot stands (a zero-velocity update
        that lets the gyro bias be learned free of wheel-diameter errors)."""
        if t1_s <= self._t1_s:
            return
        n = 0
        while n < len(self._pending_imu) and self._pending_imu[n][0] <= t1_s:
            n += 1
        samples, self._pending_imu = self._pending_imu[:n], self._pending_imu[n:]
        x = self._kf.x
        if control is None:
            iv = _Interval(self._t1_s, t1_s, float(x[m.IV, 0]), float(x[m.IW, 0]), False)
        else:
            iv = _Interval(self._t1_s, t1_s, control[0], control[1], True, standstill)
        if samples:
            iv.gyro_rad_s = [s[1] for s in samples]
            headings = [(s[0], s[2]) for s in samples if s[2] is not None]
            if headings and self.config.heading_mode is HeadingMode.OFF:
                self._stats["heading"].ignored += len(headings)
            elif headings:
                self._stats["heading"].ignored += len(headings) - 1
                iv.heading_back_s = t1_s - headings[-1][0]
                iv.heading_rad = headings[-1][1]
        self._run(iv, live=True)
        self._t1_s = t1_s
        self._history.append(iv)
        horizon = t1_s - self.config.history_s
        while len(self._history) > 1 and self._history[0].t1_s < horizon:
            self._history.popleft()

    def _run(self, iv: _Interval, live: bool) -> None:
        """Predict across ``iv`` from the filter's state and apply its updates; store the result.

        Live, the gyro and heading are gated and counted (a rejected one is removed from the
        interval so a replay does not apply it); in a replay every stored input is re-applied.
        """
        c, kf = self.config, self._kf
        dt = iv.t1_s - iv.t0_s
        if dt > 0.0:
            x = kf.x
            if iv.standstill:
                sv, sw = c.standstill_speed_sigma_m_s, c.standstill_yaw_rate_sigma_rad_s
            if iv.has_wheels and not iv.standstill:
                sv = c.wheel_speed_sigma_m_s + c.wheel_speed_slip_fraction * abs(iv.v_m_s)
                sw = c.wheel_yaw_rate_sigma_rad_s + c.wheel_turn_slip_fraction * abs(iv.omega_rad_s)
            if iv.has_wheels:
                v = float(x[m.IK, 0]) * iv.v_m_s
                g = m.noise_jacobian(x, v, iv.omega_rad_s, dt)
                Q = (g * np.array([sv * sv, sw * sw])) @ g.T + self._q_diag * dt
                F = m.wheel_predict_jacobian(x, iv.v_m_s, iv.omega_rad_s, dt, g)
            else:
                v = iv.v_m_s
                Q = self._dead_reckoning_q(x, dt)
                F = m.dead_reckoning_jacobian(x, dt)
            kf.predict_control(v, iv.omega_rad_s, dt, F, Q)
        if iv.gyro_rad_s:
            H, hx = m.gyro_jacobian(kf.x), m.gyro_h(kf.x)
            if live and c.gyro_gate_sigma > 0.0:
                s = float((H @ kf.P @ H.T)[0, 0]) + c.gyro_sigma_rad_s ** 2
                limit = c.gyro_gate_sigma * math.sqrt(s)
                kept = [r for r in iv.gyro_rad_s if abs(r - float(hx[0, 0])) <= limit]
                self._stats["imu"].count(True, len(kept))
                self._stats["imu"].count(False, len(iv.gyro_rad_s) - len(kept))
                iv.gyro_rad_s = kept
            if iv.gyro_rad_s:
                n = len(iv.gyro_rad_s)
                r = self._r_gyro_n.get(n)
                if r is None:
                    r = self._r_gyro_n[n] = self._r_gyro / n
                kf.gated_update(np.array([[sum(iv.gyro_rad_s) / n]]), H, hx, r, 0.0)
                if live:
                    self._fresh("imu", iv.t1_s)
        if iv.heading_rad is not None:
            if self._heading_offset_rad is None:
                self._heading_offset_rad = (
                    m.wrap_angle(float(kf.x[m.IYAW, 0]) - iv.heading_rad)
                    if c.heading_mode is HeadingMode.RELATIVE else 0.0)
            z = np.array([[m.wrap_angle(iv.heading_rad + self._heading_offset_rad)]])
            ok = kf.gated_update(z, m.heading_jacobian(kf.x, iv.heading_back_s),
                                 m.heading_h(kf.x, iv.heading_back_s),
                                 self._r_heading, c.heading_gate_sigma if live else 0.0,
                                 angle=True)
            if live:
                self._stats["heading"].count(ok)
                if not ok:
                    iv.heading_rad = None
        for back_s, z in iv.beacons:
            kf.gated_update(z, m.beacon_jacobian(kf.x, *self._lever, back_s),
                            m.beacon_h(kf.x, *self._lever, back_s), self._r_beacon, 0.0)
        iv.x, iv.P = kf.x.copy(), kf.P.copy()

    def _interval_index(self, t_s: float) -> int | None:
        """Index of the history interval holding ``t_s``; the latest for a slightly newer time."""
        hist = self._history
        if t_s > hist[-1].t1_s:
            return len(hist) - 1
        for k in range(len(hist) - 1, -1, -1):
            if hist[k].t0_s < t_s <= hist[k].t1_s:
                return k
        if t_s == hist[0].t1_s:
            return 0
        return None

    def _replay_after(self, k: int) -> None:
        if k < len(self._history) - 1:
            self._replays += 1
        for j in range(k + 1, len(self._history)):
            self._run(self._history[j], live=False)

    def _reacquire(self, z: np.ndarray) -> None:
        """Put the position on the beacon fix: the estimate, not the beacon, has been wrong."""
        kf, c = self._kf, self.config
        yaw = float(kf.x[m.IYAW, 0])
        lx, ly = self._lever
        x = kf.x.copy()
        x[m.IX, 0] = float(z[0, 0]) - (lx * math.cos(yaw) - ly * math.sin(yaw))
        x[m.IY, 0] = float(z[1, 0]) - (lx * math.sin(yaw) + ly * math.cos(yaw))
        P = kf.P.copy()
        P[:2, :] = 0.0
        P[:, :2] = 0.0
        P[0, 0] = P[1, 1] = 4.0 * c.beacon_sigma_m ** 2
        kf.x, kf.P = x, P
        last = self._history[-1]
        self._history.clear()
        self._history.append(_Interval(last.t0_s, last.t1_s, last.v_m_s, last.omega_rad_s,
                                       last.has_wheels, x=x.copy(), P=P.copy()))
        self._reacquired += 1
        self._beacon_reject_since = None
