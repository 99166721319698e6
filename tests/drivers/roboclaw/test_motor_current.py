"""The motor model's current, duty and battery draw, and the simulated RoboClaw reporting them
(commands 48, 49, 24) as a real one would."""

import asyncio
import math

import pytest

from drivers.roboclaw.motor_model import MotorModel

M_PER_COUNT = math.pi * 0.065 / 1920


def _steady(motor: MotorModel, qpps: int, seconds: float = 0.5) -> None:
    motor.command_speed(qpps)
    for _ in range(round(seconds / 0.005)):
        motor.step(0.005)


def test_an_unloaded_motor_draws_nothing():
    motor = MotorModel(m_per_count=M_PER_COUNT)
    _steady(motor, 2000)
    assert motor.current_a == 0.0 and motor.battery_current_a == 0.0
    assert motor.pwm_fraction == pytest.approx(2000 / motor.max_qpps, rel=1e-3)


@pytest.mark.parametrize("force_n, qpps", [(0.2, 1880), (3.0, 1410), (-3.0, -1410),
                                           (1.5, -3000)])
def test_traction_costs_force_times_speed_over_efficiency_at_the_battery(force_n, qpps):
    motor = MotorModel(m_per_count=M_PER_COUNT, efficiency=0.5, supply_v=11.5)
    motor.set_traction(force_n)
    _steady(motor, qpps)
    v_m_s = motor.speed_qpps * M_PER_COUNT
    v_full_m_s = motor.max_qpps * M_PER_COUNT
    assert motor.current_a == pytest.approx(force_n * v_full_m_s / (0.5 * 11.5))
    assert motor.battery_current_a * 11.5 == pytest.approx(force_n * v_m_s / 0.5, rel=1e-6)


def test_current_is_proportional_to_torque_not_speed():
    slow, fast = (MotorModel(m_per_count=M_PER_COUNT) for _ in range(2))
    for motor, qpps in ((slow, 500), (fast, 5000)):
        motor.set_traction(2.0)
        _steady(motor, qpps)
    assert slow.current_a == pytest.approx(fast.current_a)
    assert fast.battery_current_a == pytest.approx(10 * slow.battery_current_a, rel=1e-3)


def test_a_lower_supply_draws_more_current_for_the_same_work():
    high, low = (MotorModel(m_per_count=M_PER_COUNT, supply_v=v) for v in (12.6, 10.5))
    for motor in (high, low):
        motor.set_traction(2.0)
        _steady(motor, 2000)
    assert low.current_a == pytest.approx(high.current_a * 12.6 / 10.5)
    assert low.battery_current_a * 10.5 == pytest.approx(high.battery_current_a * 12.6)


def test_a_stalled_wheel_draws_stall_current_through_a_resistive_duty():
    motor = MotorModel()
    motor.set_load(1.0, stalled=True)
    _steady(motor, 20000)
    assert motor.speed_qpps == 0.0
    assert motor.current_a == pytest.approx(motor.stall_current_a)
    assert motor.pwm_fraction == pytest.approx(1.0)


async def test_the_simulated_roboclaw_reports_currents_duty_and_voltages(rig):
    m1, m2 = rig.sim.motors
    for m in (m1, m2):
        m.m_per_count = M_PER_COUNT
        m.supply_v = 11.1
    rig.sim.main_battery_v = 11.1
    m1.set_traction(3.0)
    m2.set_traction(-0.25)
    await rig.client.set_speeds(1500, -1800)
    await asyncio.sleep(0.3)
    currents = await rig.client.read_currents()
    pwms = await rig.client.read_pwms()
    v_full = m1.max_qpps * M_PER_COUNT
    assert currents.m1_a == pytest.approx(3.0 * v_full / (0.5 * 11.1), abs=0.01)
    assert currents.m2_a == pytest.approx(-0.25 * v_full / (0.5 * 11.1), abs=0.01)
    assert pwms.m1_fraction == pytest.approx(1500 / m1.max_qpps, abs=1e-3)
    assert pwms.m2_fraction == pytest.approx(-1800 / m2.max_qpps, abs=1e-3)
    assert await rig.client.read_main_battery_v() == pytest.approx(11.1)
    battery_w = 11.1 * (pwms.m1_fraction * currents.m1_a + pwms.m2_fraction * currents.m2_a)
    mech_w = (3.0 * 1500 + 0.25 * 1800) * M_PER_COUNT
    assert battery_w == pytest.approx(mech_w / 0.5, rel=0.02)
