"""What the simulated robot draws from its battery, against the energy model
(``E = (C_rr·m·g/η)·d + (m·g·(μ_lat·a + C_rr·c)/η)·|θ| + P0·T``): the world is driven through
its motors (as the RoboClaws' velocity loops would) with no devices served."""

import math

import pytest

from raptor.energy import EnergyModel
from raptor.geofence import DEFAULT_BODY
from raptor.sim.battery import BatteryConfig
from raptor.sim.plant import BodyConfig
from raptor.sim.world import SimWorld, WorldConfig

DT_S = 0.005
EXACT = BodyConfig(turn_slip=0.0, rolling_slip=0.0, slip_noise=0.0)


def _world(tmp_path, body=EXACT) -> SimWorld:
    return SimWorld(WorldConfig(bed_length_m=6.0, bed_width_m=4.0, start=(1.0, 2.0, 0.0),
                                body=body), tmp_path / "dev")


def _drive(world: SimWorld, left_m_s: float, right_m_s: float, seconds: float) -> None:
    """Command both sides (through each channel's map) and step the world."""
    m_per_count = math.pi * world.config.wheel_diameter_m / world.config.encoder_counts_per_rev
    speeds = {"left": left_m_s, "right": right_m_s}
    for sim, maps in ((world.front, world.config.front_map), (world.back, world.config.back_map)):
        for motor, m in zip(sim.motors, maps, strict=True):
            motor.command_speed(round(m.sign * speeds[m.side] / m_per_count), 2000)
    for _ in range(round(seconds / DT_S)):
        world.step(DT_S)


def _model_j(body: BodyConfig, distance_m: float, turned_rad: float, time_s: float,
             p0_w: float) -> float:
    """raptor.energy's model with the simulated body's parameters."""
    model = EnergyModel(mass_kg=body.mass_kg, c_rr=body.c_rr, mu_lat=body.mu_lat,
                        a_m=body.wheel_offset_m, c_m=body.track_m / 2,
                        efficiency=body.motor_efficiency, p0_w=p0_w)
    return (model.straight_j_per_m * distance_m + model.turn_j_per_rad * turned_rad
            + model.p0_w * time_s)


def test_the_simulated_body_is_the_energy_models_by_default():
    body, model = BodyConfig(), EnergyModel()
    assert (body.mass_kg, body.c_rr, body.mu_lat, body.wheel_offset_m, body.track_m / 2,
            body.motor_efficiency) == (model.mass_kg, model.c_rr, model.mu_lat, model.a_m,
                                       model.c_m, model.efficiency)
    assert BatteryConfig().electronics_w == model.p0_w
    assert (body.length_m, body.width_m) == (DEFAULT_BODY.length_m, DEFAULT_BODY.width_m)


def test_a_drive_and_turn_profile_costs_what_the_energy_model_says(tmp_path):
    world = _world(tmp_path)
    plant = world.plant
    _drive(world, 0.2, 0.2, 5.0)
    _drive(world, 0.0, 0.0, 1.0)
    x_after_straight = plant.x_m
    c = EXACT.track_m / 2
    _drive(world, -1.0 * c, 1.0 * c, math.pi / 2)
    _drive(world, 0.0, 0.0, 1.0)
    _drive(world, 0.2, 0.2, 3.0)
    _drive(world, 0.0, 0.0, 1.0)
    distance = (x_after_straight - 1.0) + math.hypot(plant.x_m - x_after_straight,
                                                     plant.y_m - 2.0)
    turned = abs(plant.yaw_rad)
    assert distance == pytest.approx(1.6, abs=0.02)
    assert turned == pytest.approx(math.pi / 2, abs=0.02)
    time_s = plant.t_s
    measured = plant.pack.energy_j
    predicted = _model_j(EXACT, distance, turned, time_s, world.config.battery.electronics_w)
    assert measured == pytest.approx(predicted, rel=0.01)
    motors_only = measured - world.config.battery.electronics_w * time_s
    motors_model = predicted - world.config.battery.electronics_w * time_s
    assert motors_only == pytest.approx(motors_model, rel=0.01)


def test_turning_in_place_draws_far_more_motor_current_than_rolling(tmp_path):
    world = _world(tmp_path)
    _drive(world, 0.2, 0.2, 2.0)
    rolling_a = [abs(m.current_a) for m in world.front.motors]
    rolling_a_batt = sum(m.battery_current_a for m in (*world.front.motors, *world.back.motors))
    _drive(world, -0.15, 0.15, 2.5)
    turning_a = [abs(m.current_a) for m in world.front.motors]
    turning_a_batt = sum(m.battery_current_a for m in (*world.front.motors, *world.back.motors))
    assert min(turning_a) > 10 * max(rolling_a)
    assert turning_a_batt > 10 * rolling_a_batt > 0
    assert world.front.main_battery_v == pytest.approx(world.plant.battery_v)
    assert world.plant.battery_v < world.plant.pack.ocv_v()


def test_turn_slip_costs_energy_the_rigid_model_does_not_see(tmp_path):
    """With the default 25 % turn slip the wheels turn 25 % further than the body: a turn
    costs (1 + turn_slip) times the rigid model's motor energy."""
    slipping = BodyConfig(slip_noise=0.0, rolling_slip=0.0)
    world = _world(tmp_path, slipping)
    c_eff = slipping.track_m / 2 * (1 + slipping.turn_slip)
    _drive(world, -c_eff, c_eff, 2.0)
    _drive(world, 0.0, 0.0, 0.5)
    turned = abs(world.plant.yaw_rad)
    assert turned == pytest.approx(2.0, abs=0.15)
    motors_j = world.plant.pack.energy_j - 5.0 * world.plant.t_s
    rigid_j = _model_j(slipping, 0.0, turned, 0.0, 0.0)
    assert motors_j == pytest.approx(rigid_j * (1 + slipping.turn_slip), rel=0.03)


def test_the_controllers_report_the_packs_voltage_from_the_start(tmp_path):
    world = SimWorld(WorldConfig(battery=BatteryConfig(initial_soc=0.5)), tmp_path / "dev")
    assert world.front.main_battery_v == world.back.main_battery_v == world.plant.battery_v
    assert world.plant.battery_v == pytest.approx(11.4, abs=0.05)
    assert all(m.supply_v == world.plant.battery_v for m in world.front.motors)
