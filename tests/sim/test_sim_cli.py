import os
import signal
import subprocess
import sys

import pytest

from raptor.config import load_config
from raptor.errors import ConfigError
from raptor.sim.config import parse_world_config


def test_raptor_sim_serves_devices_writes_a_valid_runtime_config_and_stops_on_sigterm(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "raptor", "sim", "--out", str(tmp_path), "--speed", "5",
         "--bed", "2x2", "--listen", "tcp/127.0.0.1:0"],
        stdout=subprocess.PIPE, text=True)
    lines = {}
    try:
        for line in proc.stdout:
            name, _, value = line.strip().partition(" ")
            lines[name] = value
            if name == "ready":
                break
        for dev in ("roboclaw-front", "roboclaw-back", "hedgehog"):
            assert os.path.realpath(lines[dev]).startswith("/dev/pts/")
        cfg = load_config(lines["config"], check_devices=True)
        assert cfg.mission.bed_length_m == 2.0
        assert cfg.devices.roboclaw_front.path == lines["roboclaw-front"]
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 130
    assert (tmp_path / "truth.jsonl").exists()
    assert not os.path.exists(lines["hedgehog"])


def test_sim_config_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"hedgehog\.noise_mm: unknown key"):
        parse_world_config({"hedgehog": {"noise_mm": 2}})
    with pytest.raises(ConfigError, match=r"world\.bed_length_m"):
        parse_world_config({"world": {"bed_length_m": "four"}})
    with pytest.raises(ConfigError, match=r"hedgehog\.outages"):
        parse_world_config({"hedgehog": {"outages": [[1.0]]}})
    cfg = parse_world_config({"hedgehog": {"outages": [[5, 2]], "outlier_rate": 0.05},
                              "faults": {"roboclaw_front": {"corrupt_rate": 0.01}}})
    assert cfg.hedgehog.outages[0].duration_s == 2.0
    assert cfg.front_faults.corrupt_rate == 0.01
