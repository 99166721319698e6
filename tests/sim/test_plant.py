import math

import pytest

from raptor.bed import rectangle
from raptor.sim.plant import BatteryConfig, BodyConfig, SkidSteerPlant

EXACT = BodyConfig(turn_slip=0.0, rolling_slip=0.0, slip_noise=0.0)


def test_straight_drive_integrates_speed():
    plant = SkidSteerPlant(rectangle(4.0, 2.0), (0.5, 1.0, 0.0), body=EXACT)
    for _ in range(100):
        plant.step(0.01, (0.2, 0.2, 0.2, 0.2))
    assert plant.x_m == pytest.approx(0.7)
    assert plant.y_m == pytest.approx(1.0)


def test_turn_slip_makes_the_robot_turn_less_than_its_wheels_say():
    ideal = SkidSteerPlant(rectangle(4.0, 2.0), (2.0, 1.0, 0.0), body=EXACT)
    slipping = SkidSteerPlant(rectangle(4.0, 2.0), (2.0, 1.0, 0.0),
                              body=BodyConfig(turn_slip=0.25, slip_noise=0.0))
    for p in (ideal, slipping):
        for _ in range(100):
            p.step(0.01, (-0.1, 0.1, -0.1, 0.1))
    assert ideal.yaw_rad == pytest.approx(0.2 / 0.3)
    assert slipping.yaw_rad == pytest.approx(ideal.yaw_rad / 1.25)
    assert math.hypot(ideal.x_m - 2.0, ideal.y_m - 1.0) < 1e-9


def test_wall_stops_the_body_and_counts_one_collision():
    plant = SkidSteerPlant(rectangle(1.0, 1.0), (0.5, 0.5, 0.0), body=EXACT)
    moved = [plant.step(0.01, (0.5, 0.5, 0.5, 0.5)) for _ in range(200)]
    assert not all(moved)
    assert plant.collisions == 1
    assert plant.x_m + 0.39 / 2 <= 1.0 + 1e-12
    assert plant.state().in_contact


def test_start_outside_the_bed_is_refused():
    with pytest.raises(ValueError, match="outside"):
        SkidSteerPlant(rectangle(1.0, 1.0), (0.1, 0.5, 0.0))


def test_battery_discharges_under_load():
    plant = SkidSteerPlant(rectangle(4.0, 2.0), (2.0, 1.0, 0.0),
                           battery=BatteryConfig(capacity_mah=10.0))
    v0 = plant.battery_v
    for _ in range(100):
        plant.step(0.1, (0.0, 0.0, 0.0, 0.0), motor_current_a=2.0)
    assert plant.soc < 0.5
    assert plant.battery_v < v0 - 0.5
