"""PoseEstimator: API contract, gating, ordering, timeouts and health, latency compensation."""

import math

import numpy as np
import pytest

from raptor.errors import ConfigError
from raptor.estimation import EkfConfig, HeadingMode, Health, PoseEstimator
from raptor.estimation.models import wrap_angle

MPC = 0.0001
TRACK = 0.3


class Robot:
    """Perfect sensors on a robot driving with constant (v, ω) from a pose; feeds an estimator."""

    def __init__(self, est, pose=(0.0, 0.0, 0.0), v=0.0, w=0.0, t=0.0, lever=(0.0, 0.0)):
        self.est, self.v, self.w, self.t, self.lever = est, v, w, t, lever
        self.x, self.y, self.yaw = pose
        self.travel = [0.0, 0.0]
        self.tick = 0
        est.on_wheels(t, self.counts())

    def counts(self):
        left, right = (math.floor(s / MPC) for s in self.travel)
        return (left, right, left, right)

    def beacon_at_now(self):
        lx, ly = self.lever
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return self.x + lx * c - ly * s, self.y + lx * s + ly * c

    def step(self, wheels=True, imu=True, gyro_bias=0.0):
        """Advance 10 ms; IMU every step, wheels every second step."""
        dt = 0.01
        mid = self.yaw + 0.5 * self.w * dt
        self.x += self.v * dt * math.cos(mid)
        self.y += self.v * dt * math.sin(mid)
        self.yaw = wrap_angle(self.yaw + self.w * dt)
        self.travel[0] += (self.v - 0.5 * TRACK * self.w) * dt
        self.travel[1] += (self.v + 0.5 * TRACK * self.w) * dt
        self.t = round(self.t + dt, 9)
        self.tick += 1
        if imu:
            self.est.on_imu(self.t, self.w + gyro_bias)
        if wheels and self.tick % 2 == 0:
            self.est.on_wheels(self.t, self.counts())

    def run(self, seconds, beacon_every=0, **kw):
        for _ in range(round(seconds / 0.01)):
            self.step(**kw)
            if beacon_every and self.tick % beacon_every == 0:
                self.est.on_beacon(self.t, *self.beacon_at_now())

    def error(self):
        e = self.est.estimate(self.t)
        return math.hypot(e.x_m - self.x, e.y_m - self.y), wrap_angle(e.yaw_rad - self.yaw)


def config(**kw):
    return EkfConfig(metres_per_count=MPC, track_width_m=TRACK, **kw)


def test_estimate_contract_and_state_shapes():
    est = PoseEstimator(config(), 5.0, (1.0, 2.0, 0.5))
    e = est.estimate(5.0)
    assert (e.t_s, e.x_m, e.y_m, e.yaw_rad) == (5.0, 1.0, 2.0, 0.5)
    assert e.cov.shape == (3, 3) and isinstance(e.health, Health)
    assert e.position_sigma_m == pytest.approx(config().initial_position_sigma_m)
    robot = Robot(est, (1.0, 2.0, 0.5), v=0.2, t=5.0)
    robot.run(1.0, beacon_every=6)
    assert est._kf.x.shape == (7, 1) and est._kf.P.shape == (7, 7)
    assert robot.error()[0] < 0.005
    stats = est.stats
    for sensor in ("wheels", "imu", "beacon"):
        assert set(stats[sensor]) >= {"accepted", "gated", "duplicates", "out_of_order",
                                      "timeouts"}
    assert stats["health"] == "ok"
    assert stats["beacon"]["accepted"] == 16 and stats["imu"]["accepted"] == 100


def test_straight_drive_follows_truth_and_estimate_extrapolates():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.25)
    robot.run(2.0)
    e = est.estimate(robot.t + 0.1)
    assert e.x_m == pytest.approx(robot.x + 0.025, abs=0.003)
    assert e.v_m_s == pytest.approx(0.25, abs=0.01)


def test_yaw_wraps_across_pi_while_turning():
    est = PoseEstimator(config(), 0.0, (1.0, 1.0, 3.0))
    robot = Robot(est, (1.0, 1.0, 3.0), w=1.0)
    seen = []
    for _ in range(40):
        robot.run(0.1, beacon_every=6)
        e = est.estimate(robot.t)
        seen.append(e.yaw_rad)
        assert -math.pi <= e.yaw_rad < math.pi
        assert abs(wrap_angle(e.yaw_rad - robot.yaw)) < 0.01
    assert max(seen) > 3.0 and min(seen) < -2.5  # went through the seam
    assert est.stats["imu"]["gated"] == 0 and est.stats["beacon"]["gated"] == 0


def test_heading_update_across_the_seam_is_a_small_correction():
    est = PoseEstimator(config(heading_mode=HeadingMode.ABSOLUTE), 0.0, (0.0, 0.0, math.pi - 0.002))
    robot = Robot(est, (0.0, 0.0, math.pi - 0.002))
    robot.step()
    est.on_imu(robot.t + 0.005, 0.0, -math.pi + 0.002)
    robot.t = round(robot.t + 0.01, 9)
    est.on_wheels(robot.t, robot.counts())
    yaw = est.estimate(robot.t).yaw_rad
    assert abs(wrap_angle(yaw - math.pi)) < 0.002
    assert est.stats["heading"]["accepted"] == 1


def test_beacon_outlier_is_gated_counted_and_changes_nothing():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(1.0, beacon_every=6)
    before = est.estimate(robot.t)
    assert est.on_beacon(robot.t - 0.01, robot.x + 0.8, robot.y) is False
    after = est.estimate(robot.t)
    assert (after.x_m, after.y_m, after.yaw_rad) == (before.x_m, before.y_m, before.yaw_rad)
    assert est.stats["beacon"]["gated"] == 1
    assert est.on_beacon(robot.t, robot.x + 0.005, robot.y) is True


def test_gate_zero_disables_the_beacon_gate():
    est = PoseEstimator(config(beacon_gate_sigma=0.0), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(0.5)
    assert est.on_beacon(robot.t, robot.x + 0.8, robot.y) is True


def test_gyro_spike_is_gated_and_wheel_glitch_is_gated():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(1.0)
    est.on_imu(robot.t + 0.001, 25.0)
    robot.run(0.1)
    assert est.stats["imu"]["gated"] == 1
    assert abs(robot.error()[1]) < 0.005
    robot.travel[0] += 50.0  # counter jump
    robot.run(0.02)
    assert est.stats["wheels"]["gated"] == 1


def test_duplicates_and_out_of_order_are_refused_and_counted():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(1.0)
    assert est.on_beacon(0.9, robot.x - 0.02, robot.y)
    assert not est.on_beacon(0.9, robot.x - 0.02, robot.y)
    assert not est.on_beacon(0.85, robot.x - 0.03, robot.y)
    est.on_imu(robot.t, 0.0)
    est.on_imu(robot.t - 0.5, 0.0)
    est.on_wheels(robot.t, robot.counts())
    s = est.stats
    assert (s["beacon"]["duplicates"], s["beacon"]["out_of_order"]) == (1, 1)
    assert (s["imu"]["duplicates"], s["imu"]["out_of_order"]) == (1, 1)
    assert s["wheels"]["duplicates"] == 1


def test_beacon_older_than_the_history_is_refused():
    est = PoseEstimator(config(history_s=0.3), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(2.0)
    assert not est.on_beacon(robot.t - 1.0, robot.x, robot.y)
    assert est.stats["beacon"]["out_of_order"] == 1


def test_timeouts_drive_health_ok_degraded_lost_and_back():
    est = PoseEstimator(config(lost_position_sigma_m=0.08), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(1.0, beacon_every=6)
    assert est.estimate(robot.t).health is Health.OK
    robot.run(1.5)  # beacon silent
    e = est.estimate(robot.t)
    assert e.health is Health.DEGRADED and est.stats["beacon"]["timeouts"] == 1
    robot.run(3.0, wheels=False, imu=False)  # everything silent: pure extrapolation
    e = est.estimate(robot.t)
    assert e.health is Health.LOST and e.position_sigma_m > 0.08
    assert est.stats["wheels"]["timeouts"] == 0  # estimate() is pure: nothing counted yet
    est.advance(robot.t)  # the caller's tick: the silence is counted
    s = est.stats
    assert s["health"] == "lost" and s["wheels"]["timeouts"] == 1 and s["imu"]["timeouts"] == 1
    robot.run(3.0, beacon_every=6)
    e = est.estimate(robot.t)
    assert e.health is Health.OK and robot.error()[0] < 0.01


def test_imu_without_wheels_dead_reckons_and_stays_degraded():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, w=0.5)
    robot.run(1.0)
    robot.run(0.5, wheels=False)
    e = est.estimate(robot.t)
    assert e.health is Health.DEGRADED and est.stats["wheels"]["timeouts"] == 1
    assert abs(wrap_angle(e.yaw_rad - robot.yaw)) < 0.02


def test_set_pose_resets_and_refuses_older_data():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(1.0)
    est.set_pose(robot.t, 3.0, 1.0, math.pi / 2)
    robot.x, robot.y, robot.yaw = 3.0, 1.0, math.pi / 2
    assert not est.on_beacon(robot.t - 0.05, 0.0, 0.0)
    assert est.stats["beacon"]["out_of_order"] == 1
    robot.run(1.0, beacon_every=6)
    e = est.estimate(robot.t)
    assert e.x_m == pytest.approx(3.0, abs=0.005) and e.y_m == pytest.approx(1.2, abs=0.005)


def test_delayed_fix_is_fused_at_its_own_time():
    """A 60 ms old fix of a robot at 0.5 m/s must not pull the estimate back by 3 cm."""
    def run(stamp_at_arrival):
        est = PoseEstimator(config(), 0.0, (0.0, 0.03, 0.0))  # starts 3 cm off sideways
        robot = Robot(est, v=0.5)
        history = []
        for _ in range(200):
            robot.step()
            history.append((robot.t, robot.x, robot.y))
            if robot.tick % 6 == 0 and len(history) > 6:
                t_m, bx, by = history[-7]
                est.on_beacon(robot.t if stamp_at_arrival else t_m, bx, by)
        e = est.estimate(robot.t)
        return e.x_m - robot.x, e.y_m - robot.y, est.stats["replays"]

    dx, dy, replays = run(stamp_at_arrival=False)
    assert abs(dx) < 0.003 and abs(dy) < 0.005 and replays > 0
    dx_naive, _, _ = run(stamp_at_arrival=True)
    assert dx_naive < -0.01  # the naive filter lags behind


def test_reacquires_after_persistent_disagreement():
    est = PoseEstimator(config(reacquire_s=1.0), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(0.5, beacon_every=6)
    est.set_pose(robot.t, robot.x + 1.0, robot.y, robot.yaw)  # a wrong reset
    robot.run(2.0, beacon_every=6)
    s = est.stats
    assert s["reacquired"] == 1 and s["beacon"]["gated"] > 10
    assert robot.error()[0] < 0.02


@pytest.mark.parametrize("phase", [0, 1])
def test_a_reacquisition_is_not_placed_by_an_outlier(phase):
    # after a wrong reset, every other gated fix is a multipath outlier (0.6–2 m off, each
    # elsewhere): the position is reset where the good ones agree, not on whichever fix came
    # when reacquire_s ran out
    est = PoseEstimator(config(reacquire_s=1.0), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(0.5, beacon_every=6)
    est.set_pose(robot.t, robot.x + 1.0, robot.y, robot.yaw)
    for k in range(40):
        robot.run(0.06)
        bx, by = robot.beacon_at_now()
        if k % 2 == phase:
            bx, by = bx + 0.6 + 0.35 * (k % 5), by + (0.4 if k % 3 else -0.4)
        est.on_beacon(robot.t, bx, by)
    s = est.stats
    assert s["reacquired"] == 1
    assert robot.error()[0] < 0.03


def test_bias_is_learned_while_driving_straight():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(5.0, gyro_bias=0.02)
    assert est.estimate(robot.t).gyro_bias_rad_s == pytest.approx(0.02, abs=0.003)


def test_config_from_mapping_names_file_and_key():
    cfg = EkfConfig.from_mapping({"beacon_sigma_m": 0.03, "heading_mode": "relative",
                                  "beacon_lever_arm_m": [0.1, 0.0]}, "robot.toml")
    assert cfg.beacon_sigma_m == 0.03 and cfg.heading_mode is HeadingMode.RELATIVE
    with pytest.raises(ConfigError, match=r"robot.toml: ekf.beacon_sigma: unknown key"):
        EkfConfig.from_mapping({"beacon_sigma": 0.03}, "robot.toml")
    with pytest.raises(ConfigError, match=r"robot.toml: ekf.beacon_sigma_m: must be a number > 0"):
        EkfConfig.from_mapping({"beacon_sigma_m": -1}, "robot.toml")
    with pytest.raises(ConfigError, match=r"ekf.heading_mode"):
        EkfConfig.from_mapping({"heading_mode": "sometimes"}, "robot.toml")
    with pytest.raises(ConfigError, match=r"ekf.wheel_timeout_s: must be a number"):
        EkfConfig.from_mapping({"wheel_timeout_s": "fast"}, "robot.toml")


def test_nan_measurements_are_counted_not_fused():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(0.5)
    assert not est.on_beacon(robot.t, float("nan"), 0.0)
    est.on_imu(robot.t + 0.001, float("nan"))
    est.on_wheels(robot.t + 0.001, (1, 2, 3))
    est.on_wheels(robot.t + 0.002, (1, 2, 3, float("nan")))
    s = est.stats
    assert s["beacon"]["gated"] == 1 and s["imu"]["gated"] == 1 and s["wheels"]["gated"] == 2
    assert np.isfinite(est._kf.x).all()
    with pytest.raises(ValueError, match="finite"):
        est.set_pose(robot.t, float("nan"), 0.0, 0.0)


def test_relative_heading_learns_its_offset_and_holds_yaw_against_gyro_bias():
    est = PoseEstimator(config(heading_mode=HeadingMode.RELATIVE), 0.0, (0.0, 0.0, 0.3))
    robot = Robot(est, (0.0, 0.0, 0.3))
    for _ in range(1000):  # 10 s standing, gyro biased, wheels say nothing turns
        robot.step(imu=False)
        est.on_imu(robot.t + 0.001, 0.05, wrap_angle(robot.yaw + 1.0))
    e = est.estimate(robot.t)
    assert abs(wrap_angle(e.yaw_rad - 0.3)) < 0.01
    assert est.stats["heading"]["accepted"] > 400


def test_standstill_learns_the_gyro_bias_and_holds_heading():
    est = PoseEstimator(config(), 0.0, (0.0, 0.0, 1.0))
    robot = Robot(est, (0.0, 0.0, 1.0))
    robot.run(3.0, gyro_bias=-0.03)
    e = est.estimate(robot.t)
    assert e.gyro_bias_rad_s == pytest.approx(-0.03, abs=0.002)
    assert abs(wrap_angle(e.yaw_rad - 1.0)) < 0.003


def test_a_bogus_future_timestamp_is_refused_and_a_long_gap_is_survived():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(1.0, beacon_every=6)
    assert not est.on_beacon(robot.t + 1e6, robot.x, robot.y)  # a corrupt stamp
    robot.run(1.0, beacon_every=6)
    s = est.stats
    assert s["beacon"]["out_of_order"] == 1 and s["time_jumps"] == 0
    assert est.estimate(robot.t).health is Health.OK and robot.error()[0] < 0.005
    robot.v = 0.0
    robot.run(0.1)
    robot.t += 60.0  # the process was stopped for a minute; the robot stood still
    robot.run(0.3)
    e = est.estimate(robot.t)
    assert est.stats["time_jumps"] == 1 and e.health is Health.LOST
    robot.run(1.0, beacon_every=6)
    assert est.estimate(robot.t).health is Health.OK and robot.error()[0] < 0.01


def test_imu_heading_is_ignored_by_default_but_counted():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est)
    for _ in range(10):
        robot.step(imu=False)
        est.on_imu(robot.t - 0.001, 0.0, 2.0)  # a heading far from the estimate
    robot.step(imu=False)
    robot.step(imu=False)  # the next encoder interval takes the last sample
    assert abs(est.estimate(robot.t).yaw_rad) < 1e-6
    s = est.stats["heading"]
    assert s["ignored"] == 10 and s["accepted"] == 0 and s["gated"] == 0


def test_odometry_scale_is_learned_from_the_beacon_and_helps_dead_reckoning():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.25)
    robot.travel_scale = 1.0 / 0.97  # encoders over-count 3 % (slip, a wrong wheel diameter)
    for _ in range(1000):  # 10 s with the beacon
        robot.travel[0] += 0.25 * 0.01 * (robot.travel_scale - 1.0)
        robot.travel[1] += 0.25 * 0.01 * (robot.travel_scale - 1.0)
        robot.step()
        if robot.tick % 6 == 0:
            est.on_beacon(robot.t, *robot.beacon_at_now())
    assert est.estimate(robot.t).odometry_scale == pytest.approx(0.97, abs=0.005)
    for _ in range(300):  # 3 s without: the learned scale keeps dead reckoning on track
        robot.travel[0] += 0.25 * 0.01 * (robot.travel_scale - 1.0)
        robot.travel[1] += 0.25 * 0.01 * (robot.travel_scale - 1.0)
        robot.step()
    assert robot.error()[0] < 0.01  # unscaled it would be 0.75 m × 3 % ≈ 2.3 cm


def test_estimate_is_pure():
    est = PoseEstimator(config(), 0.0)
    robot = Robot(est, v=0.2)
    robot.run(0.2, beacon_every=6)
    before = est.stats
    far = est.estimate(1.5)  # well past every timeout
    assert far.health is not Health.OK
    assert est.stats == before  # no timeouts counted, health still judged at 0.2 s
    assert est.estimate(robot.t).health is Health.OK
    robot.run(0.02)  # fresh wheel data
    assert est.stats["health"] == "ok"
    assert all(est.stats[s]["timeouts"] == 0 for s in ("wheels", "imu", "beacon"))


def test_a_start_from_a_fix_does_not_count_the_fixes_taken_before_it_as_out_of_order():
    est = PoseEstimator(config(), 1.0)
    robot = Robot(est, v=0.0, t=1.0)
    assert not est.on_beacon(0.96, robot.x, robot.y)  # taken before the start, arrives after
    est.on_imu(0.99, 0.0)
    robot.run(0.5, beacon_every=6)
    s = est.stats
    assert (s["beacon"]["out_of_order"], s["beacon"]["before_start"]) == (0, 1)
    assert (s["imu"]["out_of_order"], s["imu"]["before_start"]) == (0, 1)
    est.set_pose(robot.t, robot.x, robot.y, robot.yaw)  # after a set_pose: out of order
    assert not est.on_beacon(robot.t - 0.05, robot.x, robot.y)
    assert est.stats["beacon"]["out_of_order"] == 1


def test_gated_update_inverts_s_once_and_a_refused_one_is_undone(monkeypatch):
    """The gate reads the distance from filterpy's own update (one S⁻¹ per measurement, not
    two); a refused update puts back the very prior state and covariance."""
    import filterpy.kalman.EKF as filterpy_ekf

    from raptor.estimation.ekf import _SkidSteerEKF

    kf = _SkidSteerEKF()
    kf.x = np.zeros((7, 1))
    kf.P = np.eye(7) * 0.01
    H = np.zeros((2, 7))
    H[0, 0] = H[1, 1] = 1.0
    R = np.eye(2) * 0.02 ** 2
    inverses = []
    inv = filterpy_ekf.linalg.inv
    monkeypatch.setattr(filterpy_ekf.linalg, "inv", lambda a: inverses.append(1) or inv(a))
    x, P = kf.x, kf.P
    assert kf.gated_update(np.array([[1.0], [0.0]]), H, H @ kf.x, R, 3.0) is False
    assert kf.x is x and kf.P is P and len(inverses) == 1
    assert kf.gated_update(np.array([[0.05], [0.0]]), H, H @ kf.x, R, 3.0) is True
    assert len(inverses) == 2 and 0.0 < kf.x[0, 0] < 0.05
