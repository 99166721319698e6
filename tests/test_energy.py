"""Time and energy of plans: the reference's hand figures, the runtime's own motion laws, and
the recorded missions' times."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from raptor.capture.reader import read_capture
from raptor.config import load_config, parse_config
from raptor.energy import (
    EnergyModel,
    MotionLimits,
    predict,
    straight_cost,
    straight_time,
    turn_cost,
    turn_time,
)
from raptor.errors import ConfigError
from raptor.mission.controller import STILL, follow_line, line_error, turn_in_place
from raptor.plan import MotionRole, Plan, Pose2D, Rotate, Straight, plan_from_json
from raptor.runtime.mixing import Mixer

ROOT = Path(__file__).resolve().parents[1]
TOML = ROOT / "systemd" / "raptor.toml"


def test_the_reference_figures():
    """Reference §3.1: 25.7 J/m straight at 0.2 m/s and 6.8 J/rad turning at 1 rad/s, at
    1.2 kg; 27.4 J/m and 11.0 J/rad at 4 kg."""
    m = EnergyModel()
    assert m.straight_j_per_m + m.p0_w / 0.2 == pytest.approx(25.7, abs=0.01)
    assert m.turn_j_per_rad + m.p0_w / 1.0 == pytest.approx(6.8, abs=0.01)
    heavy = EnergyModel(mass_kg=4.0)
    assert heavy.straight_j_per_m + heavy.p0_w / 0.2 == pytest.approx(27.4, abs=0.06)
    assert heavy.turn_j_per_rad + heavy.p0_w / 1.0 == pytest.approx(11.0, abs=0.01)
    # by hand: 0.03 · 1.2 · 9.81 / 0.5 = 0.70632 J/m; 1.2 · 9.81 · (0.6 · 0.12 + 0.03 · 0.15)
    # / 0.5 = 1.80112 J/rad
    assert m.straight_j_per_m == pytest.approx(0.70632)
    assert m.turn_j_per_rad == pytest.approx(1.801116)


def test_straight_profile_by_hand():
    lim = MotionLimits()
    # 10 m at 0.2 m/s, a = 0.5: ramps 0.4 s each end; the last 1 cm is coasted (0.2 s less)
    t, e = straight_cost(10.0, lim)
    assert float(t) == pytest.approx(10.0 / 0.2 + 0.4 - 0.2)
    assert float(e) == pytest.approx(0.70632 * 10.0 + 5.0 * float(t))
    # over long rows the energy per metre tends to the reference's 25.7 J/m
    t, e = straight_cost(np.array([100.0, 200.0]), lim)
    assert float((e[1] - e[0]) / 100.0) == pytest.approx(25.706, abs=1e-3)
    # too short to reach the speed: 2·sqrt(d/a) − sqrt(2·0.01/a)
    assert float(straight_time(0.05, 0.2, lim)) == pytest.approx(
        2 * math.sqrt(0.1) - math.sqrt(0.04))
    assert float(straight_time(0.005, 0.2, lim)) == 0.0
    np.testing.assert_array_equal(straight_cost(np.zeros(3), lim)[1], np.zeros(3))


def test_turn_energy_per_radian_tends_to_the_reference():
    lim = MotionLimits(track_slip_factor=1.0)   # the reference's body turning as commanded
    t, e = turn_cost(np.array([2.0, 3.0]), lim)
    assert float(t[1] - t[0]) == pytest.approx(1.0, abs=0.03)   # cruising at 1 rad/s
    assert float(e[1] - e[0]) == pytest.approx(6.8, abs=0.15)
    t, e = turn_cost(np.array([-1.0, 1.0, 0.01]), lim)
    assert t[0] == t[1] > 0 and t[2] == 0.0 and e[2] == 0.0   # within the tolerance: no turn


@pytest.mark.parametrize("slip", [1.0, 1.25])
@pytest.mark.parametrize("theta", [0.05, 0.3, 1.0, math.pi / 2, 2.9])
def test_turn_time_is_the_runtime_laws(theta, slip):
    """turn_in_place + the mixer's ramp, run tick by tick on a body that turns ``slip`` times
    slower than commanded, take the time turn_time predicts (within one tick)."""
    cfg = load_config(TOML)
    lim = MotionLimits(**{**MotionLimits.from_config(cfg).__dict__, "track_slip_factor": slip})
    mixer = Mixer(cfg.geometry, cfg.limits)
    dt = 1.0 / cfg.control.rate_hz
    yaw, ticks = 0.0, 0
    while True:
        cmd = turn_in_place(yaw, theta, cfg.control, cfg.limits)
        if cmd == STILL:
            break
        out = mixer.limit(cmd, dt)
        yaw += out.omega_rad_s / slip * dt
        ticks += 1
    assert float(turn_time(theta, lim)) == pytest.approx(ticks * dt, abs=dt + 1e-9)


@pytest.mark.parametrize("length_m", [0.1, 0.5, 1.2, 4.0])
def test_straight_time_is_the_runtime_laws(length_m):
    cfg = load_config(TOML)
    lim = MotionLimits.from_config(cfg)
    mixer = Mixer(cfg.geometry, cfg.limits)
    dt = 1.0 / cfg.control.rate_hz
    x, ticks = 0.0, 0
    while True:
        err = line_error((0.0, 0.0), (length_m, 0.0), x, 0.0, 0.0)
        if err.remaining_m <= lim.arrive_m:
            break
        out = mixer.limit(follow_line(err, cfg.control.row_speed_m_s, cfg.control,
                                      cfg.limits), dt)
        x += out.v_m_s * dt
        ticks += 1
    assert float(straight_time(length_m, lim.row_speed_m_s, lim)) == pytest.approx(
        ticks * dt, abs=2 * dt)


def test_the_planners_default_robot_turns_as_the_simulated_one():
    # the planner predicts with MotionLimits() (no robot config): a skid-steer scrubs, and the
    # default config, the simulated plant (raptor demo's robot) and these defaults agree on it —
    # at 1.0 a 90° turn was predicted 2.44 s and driven in 2.96–3.04 s (B1 demo, 2026-12-17)
    from raptor.sim.plant import BodyConfig

    assert MotionLimits().track_slip_factor == pytest.approx(1.0 + BodyConfig().turn_slip)
    assert float(turn_time(math.pi / 2, MotionLimits())) == pytest.approx(3.0, abs=0.02)


def test_limits_come_from_the_runtime_config():
    cfg = load_config(TOML)
    assert MotionLimits.from_config(cfg) == MotionLimits()
    assert cfg.energy == EnergyModel()
    doc = tomllib.loads(TOML.read_text())
    doc["energy"] = {"p0_w": 3.5, "settle_s": 0.1}
    doc["limits"]["max_wheel_speed_m_s"] = 0.1      # the mixer caps ω at 0.1 / 0.145 rad/s
    doc["estimator"]["track_slip_factor"] = 1.25
    cfg = parse_config(doc, "robot.toml")
    assert cfg.energy == EnergyModel(p0_w=3.5, settle_s=0.1)
    lim = MotionLimits.from_config(cfg)
    assert lim.yaw_rate_rad_s == pytest.approx(0.1 / 0.145)
    assert lim.row_speed_m_s == 0.1 and lim.track_slip_factor == 1.25


@pytest.mark.parametrize(("table", "message"), [
    ({"p0_watts": 3.0}, "robot.toml: energy.p0_watts: unknown key"),
    ({"efficiency": 1.5}, "robot.toml: energy: efficiency must be ≤ 1, got 1.5"),
    ({"mass_kg": -1.0}, "robot.toml: energy: mass_kg must be > 0, got -1.0"),
    ({"c_rr": "low"}, "robot.toml: energy.c_rr: "),
])
def test_bad_energy_tables(table, message):
    doc = tomllib.loads(TOML.read_text())
    doc["energy"] = table
    with pytest.raises(ConfigError) as info:
        parse_config(doc, "robot.toml")
    assert str(info.value).startswith(message)


def test_predict_a_hand_made_plan():
    lim, model = MotionLimits(), EnergyModel()
    p = Plan(4.0, 2.0, Pose2D(0.5, 0.5, 0.0), (
        Straight((0.5, 0.5), (3.5, 0.5), 0),
        Rotate((3.5, 0.5), math.pi / 2, role=MotionRole.SCAN),
        Straight((3.5, 0.5), (3.5, 1.5), None, role=MotionRole.CONNECTOR),
        Straight((3.6, 1.5), (0.5, 1.5), 1)))           # 0.1 m gap: aligned by driving it
    pr = predict(p, lim, model)
    t_row, e_row = straight_cost(3.0, lim, model)
    t_turn, _ = turn_cost(math.pi / 2, lim, model)
    t_back, _ = turn_cost(math.pi, lim, model)
    t_con, _ = straight_cost(1.0, lim, model)
    t_gap, _ = straight_cost(0.1, lim, model)
    t_3_1, _ = straight_cost(3.1, lim, model)
    assert [c.role for c in pr.motions] == [MotionRole.ROW, MotionRole.SCAN,
                                             MotionRole.CONNECTOR, MotionRole.ROW]
    assert pr.motions[0].time_s == pytest.approx(float(t_row))
    assert pr.motions[0].energy_j == pytest.approx(float(e_row))
    assert pr.motions[1].time_s == pytest.approx(float(t_turn))
    assert pr.motions[2].time_s == pytest.approx(float(t_con))
    # motion 3: turn right to face the gap (−π/2), drive 0.1 m, turn round to π, drive 3.1 m
    assert pr.motions[3].time_s == pytest.approx(float(t_turn) + float(t_gap) + float(t_back)
                                                 + float(t_3_1))
    assert pr.motions[3].turn_rad == pytest.approx(1.5 * math.pi)
    assert pr.time_s == pytest.approx(sum(c.time_s for c in pr.motions))
    assert pr.path_m == pytest.approx(3.0 + 1.0 + 0.1 + 3.1)
    assert pr.turn_rad == pytest.approx(2 * math.pi)
    assert pr.by_role()[MotionRole.ROW][0] == pytest.approx(pr.motions[0].time_s
                                                             + pr.motions[3].time_s)
    settled = predict(p, lim, EnergyModel(settle_s=0.5))
    n_moves = 1 + 1 + 1 + 4     # rotate, row, connector, and motion 3's turn/drive/turn/drive
    assert settled.time_s == pytest.approx(pr.time_s + 0.5 * n_moves)


@pytest.mark.parametrize("name", ["mission-2x2", "beacon-faults"])
def test_predicted_time_matches_the_recorded_missions(name):
    """The fixtures were driven by the real runtime on the simulated world (its plant turns
    1.25 × slower than commanded, which the recorded config's track_slip_factor says): each
    motion's predicted time is within 0.2 s of the recorded one (0.17 s at worst, the last motion of
    the 2026-12-17 re-recording of mission-2x2), the mission within 1 %."""
    captures = ROOT / "tests" / "captures"
    cap = read_capture(captures / f"{name}.mcap")
    cfg = parse_config(tomllib.loads(cap.config_text))
    plan = plan_from_json(next(j.obj for j in cap.json if j.topic == "/plan")["plan"])
    pr = predict(plan, MotionLimits.from_config(cfg))
    times = [t for t, _, _ in json.loads((captures / f"{name}.json").read_text())["transitions"]]
    recorded = np.diff(times[1:])
    assert len(recorded) == len(plan.motions)
    np.testing.assert_allclose([c.time_s for c in pr.motions], recorded, atol=0.2)
    assert pr.time_s == pytest.approx(times[-1] - times[0], rel=0.01)


def test_lower_bounds_of_the_reference():
    """Reference §3 on 4 × 2 (w 0.569 m, r_max 0.593 m, A_F 0.157 m²): L ≥ 5.8 m, E ≥ ≈325 J."""
    from raptor.energy import lower_bound

    lb = lower_bound(8.0, 0.157, 0.569, 0.593, limits=MotionLimits(track_slip_factor=1.0))
    assert lb.path_m == pytest.approx((8.0 - math.pi * 0.593 ** 2) / (2 * 0.593))
    assert lb.path_m == pytest.approx(5.8, abs=0.05)
    assert lb.energy_j == pytest.approx(325, abs=2)
    assert lb.turn_rad == pytest.approx((8.0 - 0.157 - 0.569 * lb.path_m) / (0.5 * 0.593 ** 2))
    # turning dearer than driving: the bound drives the whole strip instead
    dear = lower_bound(8.0, 0.157, 0.569, 0.593, limits=MotionLimits(track_slip_factor=1.0),
                       model=EnergyModel(p0_w=0.0, mu_lat=100.0))
    assert dear.turn_rad == 0.0
    assert dear.energy_j == pytest.approx(EnergyModel().straight_j_per_m * (8.0 - 0.157) / 0.569)
    with pytest.raises(ValueError):
        lower_bound(8.0, 0.157, 0.0, 0.593)
