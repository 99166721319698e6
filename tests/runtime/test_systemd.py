"""The systemd unit, the udev rules and the installer."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "raptor.service"
RULES = ROOT / "systemd" / "99-raptor-serial.rules"
INSTALL = ROOT / "tools" / "install-robot.sh"


def _unit_keys() -> dict[str, list[str]]:
    keys: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if "=" in line and not line.startswith("#"):
            k, v = line.split("=", 1)
            keys.setdefault(k.strip(), []).append(v.strip())
    return keys


def test_unit_is_notify_non_root_restarting_with_a_watchdog():
    k = _unit_keys()
    assert k["Type"] == ["notify"]
    assert k["User"] == ["raptor"] and "dialout" in k["SupplementaryGroups"][0]
    assert k["Restart"] == ["on-failure"]
    assert int(k["StartLimitBurst"][0]) > 0 and k["StartLimitIntervalSec"]
    assert k["WatchdogSec"] and k["ExecStart"][0].endswith("run --config /etc/raptor/raptor.toml")
    # hardening that keeps the serial devices reachable
    assert "PrivateDevices" not in k
    assert k["DevicePolicy"] == ["closed"]
    assert {"char-ttyACM rw", "char-ttyUSB rw"} <= set(k["DeviceAllow"])
    assert k["ProtectSystem"] == ["strict"] and k["NoNewPrivileges"] == ["yes"]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_analyze_verify(tmp_path):
    unit = tmp_path / "raptor.service"
    # verify checks that ExecStart exists: point it at this interpreter's raptor (or python)
    exe = Path(sys.executable).with_name("raptor")
    exe = exe if exe.exists() else Path(sys.executable)
    unit.write_text(UNIT.read_text().replace("/opt/raptor/venv/bin/raptor", str(exe)))
    out = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                         text=True, timeout=60)
    problems = [line for line in (out.stdout + out.stderr).splitlines() if str(unit) in line]
    assert out.returncode == 0 and not problems, problems
    # the check can fail: a misspelt key is reported
    unit.write_text(unit.read_text().replace("NoNewPrivileges=", "NoNewPrivilege="))
    out = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                         text=True, timeout=60)
    assert "NoNewPrivilege" in out.stdout + out.stderr


def test_udev_rules_match_vendor_product_serial_with_safe_mode():
    rules = [line for line in RULES.read_text().splitlines()
             if line and not line.startswith("#")]
    names = set()
    for rule in rules:
        assert 'SUBSYSTEM=="tty"' in rule
        for attr in ("idVendor", "idProduct", "serial"):
            assert re.search(rf'ATTRS{{{attr}}}=="[^"]+"', rule), (attr, rule)
        assert 'MODE="0660"' in rule and 'GROUP="dialout"' in rule
        assert "0666" not in rule and "0777" not in rule
        names.add(re.search(r'SYMLINK\+="([^"]+)"', rule).group(1))
    assert names == {"raptor/roboclaw-front", "raptor/roboclaw-back", "raptor/hedgehog"}


def test_installer_stages_files_with_serials(tmp_path):
    out = subprocess.run(["bash", str(INSTALL), "--root", str(tmp_path), "--front-serial",
                          "F123", "--back-serial", "B456", "--hedgehog-serial", "H789"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rules = (tmp_path / "etc/udev/rules.d/99-raptor-serial.rules").read_text()
    assert 'ATTRS{serial}=="F123"' in rules and 'ATTRS{serial}=="B456"' in rules
    assert 'ATTRS{serial}=="H789"' in rules
    assert (tmp_path / "etc/systemd/system/raptor.service").read_text() == UNIT.read_text()
    config = tmp_path / "etc/raptor/raptor.toml"
    assert config.read_text() == (ROOT / "systemd/raptor.toml").read_text()
    config.write_text("# mine\n")
    subprocess.run(["bash", str(INSTALL), "--root", str(tmp_path)], check=True,
                   capture_output=True, timeout=60)
    assert config.read_text() == "# mine\n"  # an existing config is kept


def test_installer_refuses_bad_input(tmp_path):
    out = subprocess.run(["bash", str(INSTALL), "--root", str(tmp_path), "--front-serial",
                          'x"; rm -rf /'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "serial number" in out.stderr
    out = subprocess.run(["bash", str(INSTALL), "--bogus"], capture_output=True, text=True)
    assert out.returncode == 2 and "--bogus" in out.stderr


def test_unit_waits_for_the_udev_names_without_binding_to_them():
    k = _unit_keys()
    wants = " ".join(k["Wants"])
    for dev in ("roboclaw\\x2dfront", "roboclaw\\x2dback", "hedgehog"):
        assert f"dev-raptor-{dev}.device" in wants and f"dev-raptor-{dev}.device" in k["After"][0]
    assert "BindsTo" not in k and "Requires" not in k
