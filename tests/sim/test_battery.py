"""The simulated 3S LiPo: its curve, its sag under load, its charge and energy accounting."""

import pytest

from raptor.sim.battery import BatteryConfig, LipoBattery


def test_open_circuit_voltage_follows_the_cell_curve():
    pack = LipoBattery()
    assert pack.ocv_v(1.0) == pytest.approx(12.6)
    assert pack.ocv_v(0.5) == pytest.approx(11.4)
    assert pack.ocv_v(0.0) == pytest.approx(9.81)
    assert pack.ocv_v(0.25) == pytest.approx(3 * (3.69 + 3.73) / 2)


def test_voltage_sags_by_the_internal_resistance_drop():
    cfg = BatteryConfig(internal_resistance_ohm=0.1, electronics_w=5.0)
    pack = LipoBattery(cfg)
    for motor_a in (0.0, 2.0, 10.0):
        v = pack.voltage_under(motor_a)
        electronics_a = cfg.electronics_w / v
        assert v == pytest.approx(12.6 - 0.1 * (motor_a + electronics_a), abs=1e-9)
    assert pack.voltage_under(10.0) < pack.voltage_under(2.0) - 0.75


def test_electronics_draw_constant_power_so_more_current_when_low():
    full = LipoBattery(BatteryConfig(initial_soc=1.0))
    low = LipoBattery(BatteryConfig(initial_soc=0.05))
    full.step(1.0, 0.0)
    low.step(1.0, 0.0)
    assert full.terminal_v * full.current_a == pytest.approx(5.0)
    assert low.terminal_v * low.current_a == pytest.approx(5.0)
    assert low.current_a > full.current_a * 1.2


def test_discharge_counts_charge_and_energy_and_the_voltage_falls():
    pack = LipoBattery(BatteryConfig(capacity_mah=2800.0, electronics_w=0.0,
                                     internal_resistance_ohm=0.0))
    v_start = pack.terminal_v
    energy = 0.0
    for _ in range(1800):
        v = pack.step(1.0, 2.8)
        energy += v * 2.8
    assert pack.charge_mah == pytest.approx(1400.0)
    assert pack.soc == pytest.approx(0.5)
    assert pack.energy_j == pytest.approx(energy)
    assert pack.terminal_v == pytest.approx(11.4, abs=0.01)
    assert v_start - pack.terminal_v > 1.1


def test_a_3s_2800_mah_pack_holds_about_31_wh():
    pack = LipoBattery(BatteryConfig(electronics_w=0.0))
    while pack.soc > 0.0:
        pack.step(10.0, 5.6)
    assert 30.0 < pack.energy_j / 3600 < 33.5


def test_bad_battery_settings_are_refused():
    for kw in ({"capacity_mah": 0.0}, {"initial_soc": 1.5}, {"cells": 0},
               {"electronics_w": -1.0}):
        with pytest.raises(ValueError):
            BatteryConfig(**kw)
