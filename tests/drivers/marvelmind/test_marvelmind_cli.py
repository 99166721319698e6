"""``python -m drivers.marvelmind decode`` on the real capture, on stdin, and on bad input."""

import json
import subprocess
import sys
from pathlib import Path

CAPTURE = Path(__file__).parent / "data" / "hedgehog-2016-stationary.bin"


def decode(*args, stdin=None):
    return subprocess.run([sys.executable, "-m", "drivers.marvelmind", "decode", *args],
                          input=stdin, capture_output=True, timeout=60)


def test_decode_capture_file():
    proc = decode(str(CAPTURE))
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(line) for line in proc.stdout.decode().splitlines()]
    assert len(lines) == 144
    *frames, counters = lines
    assert counters == {"type": "counters", "frames": 143, "crc_errors": 0, "bytes_skipped": 0,
                        "unknown_codes": 0, "malformed": 0}
    assert sum(f["code"] == "0x0001" and f["type"] == "HedgehogPosition" for f in frames) == 142
    assert frames[95] == {"code": "0x0002", "type": "BeaconPositions", "packet_type": "0x47",
                          "beacons": []}
    first = frames[0]
    assert (first["timestamp_raw"], first["x_m"], first["y_m"], first["z_m"]) == (
        5542, 0.07, -0.16, 1.56)
    assert first["timestamp_kind"] == "local_1/64s" and first["position_valid"] is True
    assert first["device_time_s"] == 5542 / 64


def test_decode_stdin_with_garbage_and_a_truncated_tail():
    raw = CAPTURE.read_bytes()
    data = b"\x00\xff\x47junk" + raw + raw[:10]
    proc = decode("-", stdin=data)
    assert proc.returncode == 0
    *frames, counters = [json.loads(line) for line in proc.stdout.decode().splitlines()]
    assert len(frames) == 143
    assert counters["bytes_skipped"] == 7 + 10 and counters["frames"] == 143


def test_missing_file_is_one_line_exit_2(tmp_path):
    proc = decode(str(tmp_path / "nope.bin"))
    assert proc.returncode == 2
    assert proc.stderr.decode().count("\n") == 1 and "nope.bin" in proc.stderr.decode()
    assert b"Traceback" not in proc.stderr


def test_sim_cli_bad_option_is_one_line_exit_2():
    proc = subprocess.run([sys.executable, "-m", "drivers.marvelmind.sim", "--rate", "0"],
                          capture_output=True, timeout=60, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "--rate" in proc.stderr and "(0, 100]" in proc.stderr


def test_an_mcap_capture_is_named_as_the_wrong_kind_of_file():
    """A Raptor capture handed to decode was read as bytes: a page of CRC errors, exit 0."""
    mcap = Path(__file__).parents[2] / "captures" / "hedgehog-2016-stationary.mcap"
    for proc in (decode(str(mcap)), decode("-", stdin=mcap.read_bytes())):
        err = proc.stderr.decode()
        assert proc.returncode == 2, err
        assert err.count("\n") == 1 and "MCAP" in err and "raptor capture extract" in err, err
        assert proc.stdout == b""
