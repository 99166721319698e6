import asyncio
import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.marvelmind.codec import BeaconPositions, HedgehogPosition
from drivers.marvelmind.reader import MarvelmindReader
from drivers.transport import TapEvent
from raptor.capture.reader import read_capture
from raptor.capture.recorder import Recorder, RecorderConfig
from raptor.capture.replay import ReplaySession
from raptor.cli import main
from raptor.estimation import DeviceClockAligner, EkfConfig, PoseEstimator

ROOT = Path(__file__).resolve().parents[2]
#: The real hedgehog stream (MIT, see the README next to it), kept by the Marvelmind tests.
HEDGEHOG_BIN = ROOT / "tests/drivers/marvelmind/data/hedgehog-2016-stationary.bin"


@pytest.fixture(scope="module")
def hedgehog_capture(tmp_path_factory):
    out = tmp_path_factory.mktemp("import") / "hedgehog.mcap"
    assert main(["capture", "import", "--marvelmind", str(HEDGEHOG_BIN), "-o", str(out),
                 "--rate-hz", "16"]) == 0
    return out


@pytest.fixture(scope="module")
def two_port_capture(tmp_path_factory):
    d = tmp_path_factory.mktemp("two")
    rec = Recorder(RecorderConfig(d), runtime_config={"robot": "r1"})
    rec.start(t_s=10.0)
    rec.on_event("front", TapEvent.OPEN, "", 10.0)
    for k in range(10):
        t = 10.0 + 0.02 * (k + 1)
        rec.on_tx("front", bytes([0x80, 0x4E]), t)
        rec.on_rx("front", bytes([k]) * 10, t + 0.001)
        rec.log_json("/tick", {"tick": k, "t_s": t}, t)
    rec.on_event("front", TapEvent.ERROR, "front: end of file", 10.5)
    rec.set_device_info("front", firmware="USB Roboclaw 2x7a v4.2.8")
    rec.close()
    return d


def test_import_keeps_every_byte_and_stamps_frames_at_the_rate(hedgehog_capture, capsys):
    cap = read_capture(hedgehog_capture)
    assert cap.problems == [] and cap.ports == ["hedgehog"]
    rx = cap.port_records("hedgehog")
    assert len(rx) == 143  # one chunk per frame
    data = b"".join(r.data for r in rx)
    assert hashlib.sha256(data).hexdigest() == (
        "03b1bc2c6a67deb8ce01052c527242bf99ccfcf4b416118d3c26136511ee1aea")
    assert [r.t_ns for r in rx[:3]] == [0, 62_500_000, 125_000_000]
    assert cap.devices["hedgehog"]["device"] == "marvelmind"
    assert cap.config["import"]["marvelmind"]["rate_hz"] == 16.0


def test_info_counts_ports_bytes_frames_and_errors(hedgehog_capture, two_port_capture, capsys):
    assert main(["capture", "info", str(hedgehog_capture)]) == 0
    out = capsys.readouterr().out
    assert "duration:  8.875 s" in out
    assert "rx frames 143 (0 errors)" in out  # via drivers.marvelmind
    assert main(["capture", "info", "--json", str(two_port_capture)]) == 0
    s = json.loads(capsys.readouterr().out)
    front = s["ports"]["front"]
    assert (front["rx_chunks"], front["rx_bytes"], front["tx_chunks"], front["tx_bytes"]) == (
        10, 100, 10, 20)
    assert front["events"] == {"open": 1, "error": 1}
    assert front["errors"] == [{"t_s": 0.5, "detail": "front: end of file"}]
    assert front["frames"]["tx"] == {"frames": 10, "errors": 0}  # via drivers.roboclaw
    assert front["device_info"] == {"firmware": "USB Roboclaw 2x7a v4.2.8"}
    assert s["topics"] == {"/tick": 10} and s["duration_s"] == 0.5
    assert s["problems"] == []


def test_dump_filters_by_port_and_time_and_decodes(hedgehog_capture, capsys):
    assert main(["capture", "dump", str(hedgehog_capture), "--port", "hedgehog",
                 "--from", "5.9", "--to", "6.01", "--decode"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:4] == ["5.937500", "hedgehog", "rx", "8"]
    assert lines[0].endswith("ff 47 02 00 01 00 a0 33")
    assert "BeaconPositions" in lines[1]
    assert lines[2].split()[0] == "6.000000" and "HedgehogPosition" in lines[3]
    assert "x_m=0.27" in lines[3]
    assert len(lines) == 4


def test_dump_shows_events_and_json(two_port_capture, capsys):
    assert main(["capture", "dump", str(two_port_capture), "--to", "0.03"]) == 0
    out = capsys.readouterr().out
    assert "front         open" in out and '/tick' in out and "80 4e" in out


def test_extract_writes_one_port_stream(hedgehog_capture, two_port_capture, tmp_path, capsys):
    out = tmp_path / "hh.bin"
    assert main(["capture", "extract", str(hedgehog_capture), "--port", "hedgehog",
                 "-o", str(out)]) == 0
    assert out.read_bytes() == HEDGEHOG_BIN.read_bytes()
    assert main(["capture", "extract", str(two_port_capture), "--port", "front",
                 "--direction", "tx", "-o", str(out)]) == 0
    assert out.read_bytes() == b"\x80\x4e" * 10


@pytest.mark.parametrize("argv, message", [
    (["dump", "{cap}", "--port", "nope"], "--port: no port 'nope' in the capture; it has front"),
    (["dump", "{cap}", "--from", "2", "--to", "1"], "--from: must not be after --to"),
    (["import", "--marvelmind", "{cap}", "-o", "x.mcap", "--rate-hz", "0"],
     "--rate-hz: must be in (0, 10000], got 0"),
    (["info", "/nonexistent.mcap"], "cannot read"),
])
def test_usage_errors_are_one_line_with_exit_code_2(two_port_capture, argv, message):
    argv = [a.replace("{cap}", str(two_port_capture)) for a in argv]
    r = subprocess.run([sys.executable, "-m", "raptor", "capture", *argv], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_damaged_capture_is_reported_by_info(two_port_capture, tmp_path, capsys):
    src = next(two_port_capture.glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src[: len(src) - 40])
    assert main(["capture", "info", str(cut)]) == 0
    assert "problem:" in capsys.readouterr().out


def test_real_hedgehog_capture_replays_through_the_reader_and_the_ekf(hedgehog_capture):
    session = ReplaySession(hedgehog_capture)
    aligner = DeviceClockAligner()
    ekf = PoseEstimator(EkfConfig(), t0_s=session.start_s)
    positions, others = [], []

    def on_frame(frame, rx_t_s):
        if isinstance(frame, HedgehogPosition):
            positions.append((frame.x_m, frame.y_m))
            ekf.on_beacon(aligner.to_host(frame.device_time_s, rx_t_s), frame.x_m, frame.y_m)
        else:
            others.append(frame)

    async def main_():
        reader = MarvelmindReader(session.transport("hedgehog"))
        task = asyncio.create_task(reader.run(on_frame))
        await asyncio.sleep(session.end_s - asyncio.get_running_loop().time() + 0.5)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return reader.stats, ekf.estimate(asyncio.get_running_loop().time())

    with asyncio.Runner(loop_factory=session.virtual_loop) as r:
        stats, est = r.run(main_())
    assert len(positions) == 142 and len(others) == 1 and isinstance(others[0], BeaconPositions)
    assert (stats["frames"], stats["crc_errors"], stats["bytes_skipped"]) == (143, 0, 0)
    assert session.report().ok
    assert math.isfinite(est.x_m) and math.isfinite(est.y_m)
    last_x = sum(x for x, _ in positions[-20:]) / 20
    last_y = sum(y for _, y in positions[-20:]) / 20
    assert math.hypot(est.x_m - last_x, est.y_m - last_y) < 0.3
    beacon = ekf.stats["beacon"]
    assert beacon["accepted"] > 50, beacon


def test_replay_command_says_clearly_when_the_runtime_is_missing(hedgehog_capture):
    import importlib.util

    r = subprocess.run([sys.executable, "-m", "raptor", "replay", str(hedgehog_capture)],
                       cwd=ROOT, capture_output=True, text=True)
    if importlib.util.find_spec("raptor.runtime.app") is None:
        assert r.returncode == 2
        assert "replay needs the robot runtime" in r.stderr and "Traceback" not in r.stderr
    else:  # with the runtime, a capture without a config is a one-line usage error
        assert r.returncode == 2 and "--config" in r.stderr
