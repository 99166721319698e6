"""A simulated battery swap: another pack in the plant, the controllers reading its voltage,
the delivered-energy count going on; `raptor sim` swaps on SIGUSR1."""

import json
import signal
import subprocess
import time

import pytest

from raptor.sim.battery import BatteryConfig, LipoBattery
from raptor.sim.world import SimWorld, WorldConfig
from tests.sim.test_stopping import RAPTOR, env


def test_a_swapped_pack_is_full_and_the_energy_count_goes_on():
    low = LipoBattery(BatteryConfig(capacity_mah=300.0, initial_soc=0.12))
    for _ in range(100):
        low.step(0.1, 1.0)
    fresh = low.swapped()
    assert fresh.soc == 1.0 and fresh.config.capacity_mah == 300.0
    assert fresh.terminal_v == pytest.approx(12.6, abs=0.05)
    assert fresh.terminal_v > low.terminal_v + 1.5
    assert fresh.energy_j == low.energy_j > 0 and fresh.charge_mah == low.charge_mah
    other = low.swapped(BatteryConfig(capacity_mah=2800.0, initial_soc=0.8))
    assert other.soc == 0.8 and other.config.capacity_mah == 2800.0


def test_the_world_swaps_and_the_controllers_read_the_new_pack(tmp_path):
    world = SimWorld(WorldConfig(bed_length_m=2.0, bed_width_m=1.0, start=(0.5, 0.5, 0.0),
                                 battery=BatteryConfig(initial_soc=0.1)), tmp_path)
    world.step(0.01)
    before = world.front.main_battery_v
    assert before < 11.0
    world.swap_battery()
    assert world.plant.soc == 1.0
    assert world.front.main_battery_v == world.back.main_battery_v == world.plant.battery_v
    assert world.front.main_battery_v > before + 1.5
    assert all(m.supply_v == world.plant.battery_v for m in world.front.motors)


def test_raptor_sim_swaps_the_battery_on_sigusr1(tmp_path):
    cfg = tmp_path / "sim.toml"
    cfg.write_text("[battery]\ninitial_soc = 0.2\n")
    proc = subprocess.Popen([*RAPTOR, "sim", "--out", str(tmp_path / "out"), "--bed", "2x2",
                             "--config", str(cfg)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env(),
                            start_new_session=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("ready"):
                break
        truth = tmp_path / "out" / "truth.jsonl"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (truth.exists() and truth.stat().st_size):
            time.sleep(0.1)                  # the old pack on record first
        proc.send_signal(signal.SIGUSR1)
        line = proc.stdout.readline()
        assert line.startswith("battery swapped ")
        assert float(line.split()[2]) == pytest.approx(12.6, abs=0.05)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and '"soc": 1.0' not in truth.read_text():
            time.sleep(0.1)                  # the new pack on record (flushed every 0.5 s)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    socs = [json.loads(x)["soc"] for x in (tmp_path / "out" / "truth.jsonl").read_text()
            .splitlines()]
    assert socs[0] == pytest.approx(0.2, abs=0.01) and socs[-1] == pytest.approx(1.0, abs=0.01)
