"""The runtime config: every key validated, errors name file and key, unknown keys rejected."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from raptor import config as config_mod
from raptor.cli import main
from raptor.config import Axle, Side, load_config, parse_config
from raptor.errors import ConfigError

EXAMPLE = Path(__file__).resolve().parents[1] / "systemd" / "raptor.toml"


@dataclasses.dataclass(frozen=True)
class FakeEkf:
    beacon_sigma_m: float = 0.02
    gate_sigma: float = 5.0
    use_imu_yaw: bool = True
    lever_arm_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.beacon_sigma_m <= 0:
            raise ValueError(f"beacon_sigma_m must be > 0, got {self.beacon_sigma_m}")


def _example_doc() -> dict:
    doc = tomllib.loads(EXAMPLE.read_text())
    doc["estimator"] = {}
    return doc


def _write(tmp_path: Path, doc: dict) -> Path:
    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, list | tuple):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {fmt(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines: list[str] = []

    def emit(prefix: str, table: dict) -> None:
        scalars = {k: v for k, v in table.items()
                   if not (isinstance(v, dict) and k not in ("m1", "m2"))}
        lines.append(f"[{prefix}]")
        lines.extend(f"{k} = {fmt(v)}" for k, v in scalars.items())
        for k, v in table.items():
            if isinstance(v, dict) and k not in ("m1", "m2"):
                emit(f"{prefix}.{k}", v)

    for name, table in doc.items():
        emit(name, table)
    path = tmp_path / "raptor.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _error(doc: dict, **kw) -> str:
    with pytest.raises(ConfigError) as info:
        parse_config(doc, "cfg.toml", FakeEkf, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_example_config_parses_to_frozen_dataclasses():
    cfg = parse_config(_example_doc(), str(EXAMPLE), FakeEkf)
    assert cfg.robot_name == "raptor-1"
    front, back = cfg.devices.roboclaws
    assert (front.axle, back.axle) == (Axle.FRONT, Axle.BACK)
    assert front.m1.side is Side.LEFT and front.m2.sign == -1
    assert front.address == 0x80 and front.serial_timeout_s == 0.5
    assert cfg.control.rate_hz == 50.0
    assert cfg.limits.battery_cutoff_v == 10.5
    assert cfg.link.enabled and cfg.link.listen == ("tcp/127.0.0.1:7447",)
    assert cfg.estimator == FakeEkf()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.control.rate_hz = 10.0  # type: ignore[misc]


def test_missing_key_is_named():
    doc = _example_doc()
    del doc["geometry"]["wheel_diameter_m"]
    msg = _error(doc)
    assert msg.startswith("cfg.toml: geometry.wheel_diameter_m: missing")


def test_missing_table_is_named():
    doc = _example_doc()
    del doc["devices"]["roboclaw_back"]
    assert "devices.roboclaw_back: missing table" in _error(doc)


def test_wrong_type_names_key_and_allowed_range():
    doc = _example_doc()
    doc["control"]["rate_hz"] = "fast"
    msg = _error(doc)
    assert "control.rate_hz" in msg and "[1, 500]" in msg and "'fast'" in msg


def test_bool_is_not_a_number():
    doc = _example_doc()
    doc["limits"]["max_speed_m_s"] = True
    assert "limits.max_speed_m_s: must be a number" in _error(doc)


def test_out_of_range_value():
    doc = _example_doc()
    doc["devices"]["roboclaw_front"]["address"] = 0x90
    assert "devices.roboclaw_front.address: must be in [128, 135], got 144" in _error(doc)


def test_unknown_key_is_rejected_with_the_allowed_keys():
    doc = _example_doc()
    doc["control"]["rate_hzz"] = 50
    msg = _error(doc)
    assert "control.rate_hzz: unknown key" in msg and "rate_hz" in msg


def test_unknown_top_level_table_is_rejected():
    doc = _example_doc()
    doc["controll"] = {}
    assert "cfg.toml: controll: unknown table [controll]" in _error(doc)


def test_a_misspelt_required_table_is_named_as_unknown_not_as_the_missing_one(tmp_path):
    text = EXAMPLE.read_text().replace("[control]", "[controll]")
    assert "[controll]" in text
    path = tmp_path / "raptor.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: controll: unknown table [controll]"), msg
    assert "control" in msg.split("allowed here:")[1] and "missing" not in msg


def test_an_unknown_nested_table_is_named_as_a_table():
    doc = _example_doc()
    doc["devices"]["roboclaw_middle"] = {"path": "/dev/x"}
    assert "devices.roboclaw_middle: unknown table [devices.roboclaw_middle]" in _error(doc)


def test_enum_and_sign_and_side_checks():
    doc = _example_doc()
    doc["devices"]["roboclaw_front"]["m1"]["side"] = "up"
    assert "devices.roboclaw_front.m1.side: must be one of 'left', 'right'" in _error(doc)
    doc = _example_doc()
    doc["devices"]["roboclaw_front"]["m2"]["sign"] = 0
    assert "devices.roboclaw_front.m2.sign" in _error(doc)
    doc = _example_doc()
    doc["devices"]["roboclaw_back"]["m2"]["side"] = "left"
    assert "devices.roboclaw_back.m2.side" in _error(doc)


def test_baudrate_must_be_standard():
    doc = _example_doc()
    doc["devices"]["roboclaw_back"]["baudrate"] = 40000
    assert "devices.roboclaw_back.baudrate: must be one of" in _error(doc)


def test_speeds_must_not_exceed_the_limit():
    doc = _example_doc()
    doc["control"]["row_speed_m_s"] = 0.5
    assert "control.row_speed_m_s: must not exceed limits.max_speed_m_s" in _error(doc)


def test_link_endpoint_and_mode_checks():
    doc = _example_doc()
    doc["link"]["listen"] = ["127.0.0.1:7447"]
    assert "link.listen" in _error(doc)
    doc = _example_doc()
    doc["link"]["mode"] = "client"
    assert "link.connect: client mode needs" in _error(doc)


def test_estimator_keys_follow_the_estimator_dataclass():
    doc = _example_doc()
    doc["estimator"] = {"beacon_sigma_m": 0.03, "lever_arm_m": [0.1, 0.0], "use_imu_yaw": False}
    cfg = parse_config(doc, "cfg.toml", FakeEkf)
    assert cfg.estimator == FakeEkf(0.03, 5.0, False, (0.1, 0.0))
    doc["estimator"] = {"beacon_sigma": 0.03}
    assert "estimator.beacon_sigma: unknown key" in _error(doc)
    doc["estimator"] = {"gate_sigma": "5"}
    assert "estimator.gate_sigma: must be a number" in _error(doc)
    doc["estimator"] = {"beacon_sigma_m": -1.0}
    assert "cfg.toml: estimator: beacon_sigma_m must be > 0" in _error(doc)


def test_nonexistent_device_is_named(tmp_path):
    doc = _example_doc()
    doc["devices"]["hedgehog"]["path"] = str(tmp_path / "nope")
    path = _write(tmp_path, doc)
    load_config(path, ekf_config_class=FakeEkf)  # fine without the device check
    with pytest.raises(ConfigError) as info:
        load_config(path, check_devices=True, ekf_config_class=FakeEkf)
    assert str(info.value).startswith(f"{path}: devices.roboclaw_front.path: no such device")


def test_a_regular_file_is_not_a_device(tmp_path):
    doc = _example_doc()
    for name in ("roboclaw_front", "roboclaw_back"):
        doc["devices"][name]["path"] = "/dev/null" if name == "roboclaw_front" else "/dev/zero"
    doc["devices"]["hedgehog"]["path"] = str(tmp_path)
    path = _write(tmp_path, doc)
    with pytest.raises(ConfigError, match=r"devices\.hedgehog\.path: .* is not a character device"):
        load_config(path, check_devices=True, ekf_config_class=FakeEkf)


def test_bad_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\nname = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad, ekf_config_class=FakeEkf)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml", ekf_config_class=FakeEkf)


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["geometry"].pop("track_m"), "geometry.track_m"),
    (lambda d: d["limits"].__setitem__("max_overrun_s", "1"), "limits.max_overrun_s"),
    (lambda d: d["mission"].__setitem__("auto_resumee", True), "mission.auto_resumee"),
    (lambda d: d["devices"]["roboclaw_front"].__setitem__("path", "/dev/raptor-nope"),
     "devices.roboclaw_front.path"),
])
def test_config_check_cli_one_line_exit_2(tmp_path, monkeypatch, capsys, mutate, key):
    monkeypatch.setattr(config_mod, "_ekf_config_class", lambda: FakeEkf)
    doc = _example_doc()
    for name in ("roboclaw_front", "roboclaw_back", "hedgehog"):
        doc["devices"][name]["path"] = {"roboclaw_front": "/dev/null",
                                        "roboclaw_back": "/dev/zero"}.get(name, "/dev/full")
    mutate(doc)
    path = _write(tmp_path, doc)
    assert main(["config", "check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{path}: {key}:" in err
    assert "Traceback" not in err


def test_config_check_cli_ok(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(config_mod, "_ekf_config_class", lambda: FakeEkf)
    doc = _example_doc()
    path = _write(tmp_path, doc)
    assert main(["config", "check", "--no-devices", str(path)]) == 0
    assert "ok" in capsys.readouterr().out


@pytest.mark.skipif(importlib.util.find_spec("raptor.estimation") is None,
                    reason="the estimator is not merged yet")
def test_example_config_checks_with_the_real_estimator():
    out = subprocess.run([sys.executable, "-m", "raptor", "config", "check", "--no-devices",
                          str(EXAMPLE)], capture_output=True, text=True,
                         env=os.environ | {"PYTHONPATH": str(EXAMPLE.parents[1])})
    assert out.returncode == 0, out.stderr


def test_link_auth_forms():
    doc = _example_doc()
    doc["link"]["auth"] = {"user": "r1", "password_file": "/etc/raptor/pw"}
    cfg = parse_config(doc, "cfg.toml", FakeEkf)
    assert cfg.link.auth.user == "r1" and cfg.link.auth.dictionary_file is None
    doc["link"]["auth"] = {"dictionary_file": "/etc/raptor/users"}
    assert parse_config(doc, "cfg.toml", FakeEkf).link.auth.user is None
    doc["link"]["auth"] = {"user": "r1"}
    assert "link.auth.password_file: user and password_file go together" in _error(doc)
    doc["link"]["auth"] = {}
    assert "link.auth.dictionary_file" in _error(doc)
    doc["link"]["auth"] = {"usr": "r1"}
    assert "link.auth.usr: unknown key" in _error(doc)
    doc["link"].pop("auth")
    doc["link"]["tls"] = {"ca_path": "ca.pem", "cert_path": "c.pem", "key_path": "k.pem",
                          "mutual": True}
    doc["link"]["robots"] = ["r2"]
    cfg = parse_config(doc, "cfg.toml", FakeEkf)
    assert cfg.link.tls.mutual and cfg.link.robots == ("r2",)


def test_a_beacon_latency_beyond_the_estimator_history_is_refused():
    from raptor.estimation import EkfConfig

    doc = _example_doc()
    doc["devices"]["hedgehog"]["latency_s"] = 0.6
    with pytest.raises(ConfigError) as info:
        parse_config(doc, "cfg.toml", EkfConfig)
    msg = str(info.value)
    assert msg.startswith("cfg.toml: devices.hedgehog.latency_s: 0.6 s plus one control period")
    assert "estimator.history_s (0.5 s)" in msg and "at least 0.62 s" in msg
    doc["estimator"] = {"history_s": 0.7}
    assert parse_config(doc, "cfg.toml", EkfConfig).estimator.history_s == 0.7
