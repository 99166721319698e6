"""`raptor sim --bed-file`: options and configuration checked before anything starts."""

import signal
import subprocess
import sys

import pytest

from raptor.config import load_config
from raptor.errors import ConfigError
from raptor.sim.config import parse_world_config


def _sim(tmp_path, *args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "raptor", "sim", "--out", str(tmp_path / "o"),
                           *args], capture_output=True, text=True, timeout=timeout_s)


def test_bed_and_bed_file_together_is_a_usage_error(tmp_path):
    r = _sim(tmp_path, "--bed", "2x2", "--bed-file", "b3-l-shape")
    assert r.returncode == 2
    assert "--bed-file" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_load_parameters_are_checked_like_any_config_key():
    with pytest.raises(ConfigError, match=r"body.*motor_efficiency"):
        parse_world_config({"body": {"motor_efficiency": 0.0}})
    with pytest.raises(ConfigError, match=r"battery.*initial_soc"):
        parse_world_config({"battery": {"initial_soc": 1.5}})
    with pytest.raises(ConfigError, match=r"hedgehog.*shadow_drop_rate"):
        parse_world_config({"hedgehog": {"shadow_drop_rate": 1.5}})
    cfg = parse_world_config({"body": {"mu_lat": 0.5}, "battery": {"electronics_w": 4.0}})
    assert cfg.body.mu_lat == 0.5 and cfg.battery.electronics_w == 4.0


def test_an_unknown_bed_is_a_one_line_error(tmp_path):
    r = _sim(tmp_path, "--bed-file", "no-such-bed")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "no-such-bed" in r.stderr and "b3-l-shape" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_start_pose_against_a_rod_names_the_rod(tmp_path):
    r = _sim(tmp_path, "--bed-file", "b1-rods-4x2", "--start", "1.3,1.0,0")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--start" in r.stderr and "feature 0 (rod)" in r.stderr


def test_raptor_sim_serves_a_shipped_bed_with_its_bounding_box(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "raptor", "sim", "--out", str(tmp_path), "--speed", "5",
         "--bed-file", "b3-l-shape", "--start", "0.6,0.6,0", "--no-link"],
        stdout=subprocess.PIPE, text=True)
    lines = {}
    try:
        for line in proc.stdout:
            name, _, value = line.strip().partition(" ")
            lines[name] = value
            if name == "ready":
                break
        cfg = load_config(lines["config"], check_devices=True)
        assert (cfg.mission.bed_length_m, cfg.mission.bed_width_m) == (10.0, 8.0)
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 130  # stopped by a signal, as Ctrl-C
    assert (tmp_path / "truth.jsonl").exists()


def test_raptor_sim_reports_a_fall_and_exits_1(tmp_path):
    """Drive the simulated robot (through the real client, as raptor run would) over a hatch:
    the simulator prints the fall as JSON and ends with exit code 1."""
    import asyncio
    import json
    import math

    from drivers.roboclaw.client import RoboclawClient
    from drivers.transport import SerialTransport

    bed = {"schema": "raptor.bed/1", "name": "hatch-ahead",
           "outline": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 2], [0, 2],
                                                            [0, 0]]]},
           "features": [{"type": "Feature", "properties": {"kind": "hatch"},
                         "geometry": {"type": "Polygon", "coordinates": [[
                             [1.6, 0.7], [2.2, 0.7], [2.2, 1.3], [1.6, 1.3], [1.6, 0.7]]]}}]}
    bed_file = tmp_path / "hatch-ahead.json"
    bed_file.write_text(json.dumps(bed))
    proc = subprocess.Popen(
        [sys.executable, "-m", "raptor", "sim", "--out", str(tmp_path / "o"), "--speed", "5",
         "--bed-file", str(bed_file), "--start", "1.0,1.0,0", "--no-link"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = {}
        for line in proc.stdout:
            name, _, value = line.strip().partition(" ")
            lines[name] = value
            if name == "ready":
                break

        async def drive() -> None:
            qpps = round(0.2 / (math.pi * 0.065) * 1920)
            for name in ("roboclaw-front", "roboclaw-back"):
                client = RoboclawClient(SerialTransport(lines[name], 38400))
                await client.open()
                await client.set_speeds(qpps, -qpps)
                await client.close()

        asyncio.run(drive())
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, err
    fall_lines = [line for line in out.splitlines() if line.startswith("fall ")]
    event = json.loads(fall_lines[0].removeprefix("fall "))
    assert (event["event"], event["feature"], event["kind"]) == ("fall", 0, "hatch")
    assert event["wheel"] in ("front-left", "front-right")
    assert "fall: the front" in err and "feature 0 (hatch)" in err
