"""`raptor energy fit` recovers C_rr and μ_lat from a synthetic capture whose RoboClaw replies
(commands 24/48/49, real frames with CRCs) carry the currents a known model draws."""

import math
import random
import struct
import tomllib

import pytest

from drivers.roboclaw.crc import crc16
from drivers.transport import TapEvent
from raptor.capture.recorder import Recorder, RecorderConfig
from raptor.cli import main
from raptor.energy import EnergyModel
from raptor.energy_fit import fit, measure

TRUE = EnergyModel(mass_kg=2.5, c_rr=0.05, mu_lat=0.45, efficiency=0.25)
BASE_TOML = "[energy]\nmass_kg = 2.5\nefficiency = 0.25\n"
VOLTS, DUTY = 12.0, 0.3
PORTS = ("roboclaw_front", "roboclaw_back")

#: (state, forward speed m/s, yaw rate rad/s, seconds)
MISSION = [("row", 0.2, 0.0, 10.0), ("turning", 0.0, 1.0, 1.571),
           ("transition", 0.2, 0.0, 2.5), ("turning", 0.0, 1.0, 1.571),
           ("row", 0.2, 0.0, 8.0), ("turning", 0.0, -1.0, 3.142),
           ("transition", 0.15, 0.0, 4.0), ("turning", 0.0, 0.8, 0.9),
           ("row", 0.2, 0.0, 6.0), ("aligning", 0.1, 0.0, 3.0)]


def _reply(cmd: int, payload: bytes) -> bytes:
    return payload + struct.pack(">H", crc16(bytes([0x80, cmd]) + payload))


def write_capture(directory, seed: int = 1, pose_noise_m: float = 0.0,
                  yaw_noise_rad: float = 0.0) -> None:
    """50 Hz ticks through MISSION; each tick one controller reads its currents and the other
    its duty (so each reads currents at 25 Hz), both read the battery once a second. The four
    motors share the battery-side power k_d·|v| + k_θ·|ω| equally; currents are quantised to
    10 mA with ±1.5-unit noise. The recorded pose estimate carries white noise of
    ``pose_noise_m`` on x and y and ``yaw_noise_rad`` on the heading."""
    rng, pose_rng = random.Random(seed), random.Random(seed + 1000)

    def estimate(x: float, y: float, yaw: float) -> list[float]:
        if not (pose_noise_m or yaw_noise_rad):
            return [x, y, yaw]
        return [x + pose_rng.gauss(0, pose_noise_m), y + pose_rng.gauss(0, pose_noise_m),
                yaw + pose_rng.gauss(0, yaw_noise_rad)]

    rec = Recorder(RecorderConfig(directory), runtime_config={"robot": "synthetic"})
    t0 = 100.0
    rec.start(t_s=t0)
    for port in PORTS:
        rec.on_event(port, TapEvent.OPEN, "", t0)
    t, x, y, yaw, n = t0, 0.5, 0.5, 0.0, 0
    rec.log_json("/tick", {"t_s": t, "state": "idle", "pose": [x, y, yaw]}, t)
    for state, v, w, dur in MISSION:
        for _ in range(round(dur / 0.02)):
            t += 0.02
            n += 1
            yaw += w * 0.02
            x += v * math.cos(yaw) * 0.02
            y += v * math.sin(yaw) * 0.02
            power = TRUE.straight_j_per_m * abs(v) + TRUE.turn_j_per_rad * abs(w)
            amps = power / (4 * VOLTS * DUTY)
            for k, port in enumerate(PORTS):
                ts = t + 0.002 + 0.004 * k
                if (n + k) % 2 == 0:
                    units = [round(amps * 100 + rng.gauss(0, 1.5)) for _ in range(2)]
                    rec.on_tx(port, bytes([0x80, 49]), ts)
                    rec.on_rx(port, _reply(49, struct.pack(">hh", *units)), ts + 0.001)
                else:
                    duty = round(DUTY * 32767)
                    rec.on_tx(port, bytes([0x80, 48]), ts)
                    rec.on_rx(port, _reply(48, struct.pack(">hh", duty, duty)), ts + 0.001)
                if n % 50 == 1:
                    rec.on_tx(port, bytes([0x80, 24]), ts + 0.002)
                    rec.on_rx(port, _reply(24, struct.pack(">H", round(VOLTS * 10))),
                              ts + 0.003)
            rec.log_json("/tick", {"t_s": t, "state": state, "pose": estimate(x, y, yaw)}, t)
    t += 0.02
    rec.log_json("/tick", {"t_s": t, "state": "done", "pose": [x, y, yaw]}, t)
    rec.close()


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    d = tmp_path_factory.mktemp("fit")
    write_capture(d)
    return d


def test_segments_and_their_measured_energy(capture):
    segs = measure(capture)
    assert [s.role.value for s in segs] == ["row", "turn", "transition", "turn", "row", "turn",
                                             "transition", "turn", "row", "connector"]
    assert segs[0].distance_m == pytest.approx(2.0, abs=0.01)
    assert segs[1].turn_rad == pytest.approx(1.571, abs=0.01)
    expected = TRUE.straight_j_per_m * segs[0].distance_m
    assert segs[0].motor_j == pytest.approx(expected, rel=0.03)
    assert all(s.measured for s in segs)


def test_fit_recovers_the_friction_coefficients(capture):
    result = fit(measure(capture), EnergyModel(mass_kg=2.5, efficiency=0.25))
    assert result.model.c_rr == pytest.approx(0.05, rel=0.03)
    assert result.model.mu_lat == pytest.approx(0.45, rel=0.03)
    assert result.relative < 0.03
    assert result.model.p0_w == EnergyModel().p0_w       # fixed, not fitted


def test_the_pose_estimates_jitter_is_not_counted_as_motion(tmp_path):
    """A real demo capture's estimate jitters by about 0.5 mrad and 0.3 mm a tick: summed tick
    by tick that made its 3.3 m rows turn 0.4–0.9 rad and its turns drive 4–16 cm, and the fit
    came out C_rr 34 % low and μ_lat 28 % high. Twice that jitter here: rows still turn ~0,
    turns still drive ~0, and the fit recovers the coefficients."""
    write_capture(tmp_path, pose_noise_m=0.0006, yaw_noise_rad=0.001)
    segs = measure(tmp_path)
    rows = [s for s in segs if s.role.value == "row"]
    turns = [s for s in segs if s.role.value == "turn"]
    assert all(s.turn_rad < 0.03 for s in rows)
    assert all(s.distance_m < 0.03 for s in turns)
    assert rows[0].distance_m == pytest.approx(2.0, abs=0.02)
    assert turns[0].turn_rad == pytest.approx(1.571, abs=0.02)
    result = fit(segs, EnergyModel(mass_kg=2.5, efficiency=0.25))
    assert result.model.c_rr == pytest.approx(0.05, rel=0.03)
    assert result.model.mu_lat == pytest.approx(0.45, rel=0.03)


def test_cli_writes_an_energy_table_the_config_takes(capture, tmp_path, capsys):
    base = tmp_path / "base.toml"
    base.write_text(BASE_TOML)
    out = tmp_path / "energy.toml"
    assert main(["energy", "fit", str(capture), "--config", str(base), "--out", str(out)]) == 0
    text = out.read_text()
    assert "# residuals: rms" in text and "# fixed: efficiency" in text
    table = tomllib.loads(text)["energy"]
    model = EnergyModel(**table)
    assert model.c_rr == pytest.approx(0.05, rel=0.03) and model.efficiency == 0.25
    assert "c_rr" in capsys.readouterr().err


def test_a_capture_without_currents_is_a_one_line_error(tmp_path, capsys):
    d = tmp_path / "nocurrents"
    rec = Recorder(RecorderConfig(d), runtime_config={})
    rec.start(t_s=1.0)
    rec.on_tx("roboclaw_front", bytes([0x80, 24]), 1.1)
    rec.on_rx("roboclaw_front", _reply(24, struct.pack(">H", 120)), 1.11)
    rec.log_json("/tick", {"t_s": 1.1, "state": "row", "pose": [0.0, 0.0, 0.0]}, 1.1)
    rec.close()
    assert main(["energy", "fit", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "no motor currents (command 49) replies" in err


def test_bad_options_and_files(tmp_path, capsys, capture):
    assert main(["energy", "fit", str(capture), "--min-segment-s", "-1"]) == 2
    assert "--min-segment-s" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[energy]\nfriction = 1\n")
    assert main(["energy", "fit", str(capture), "--config", str(bad)]) == 2
    assert "unknown key 'friction'" in capsys.readouterr().err
