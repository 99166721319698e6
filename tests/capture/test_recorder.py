import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.reader import make_reader

from drivers.transport import TapEvent
from raptor.capture import format as fmt
from raptor.capture.reader import CaptureError, read_capture
from raptor.capture.recorder import Recorder, RecorderConfig, open_recorder

ROOT = Path(__file__).resolve().parents[2]


def record(directory, batches, *, per_batch=50, **cfg):
    """Record ``batches`` batches of a tx/rx exchange, each flushed as its own chunk."""
    rec = Recorder(RecorderConfig(directory, flush_period_s=0.01, **cfg),
                   runtime_config={"robot": {"track_m": 0.3}})
    rec.start(t_s=100.0)
    rec.on_event("front", TapEvent.OPEN, "", 100.0)
    t = 100.0
    for b in range(batches):
        for i in range(per_batch):
            t += 0.01
            rec.on_tx("front", bytes([0x80, 0x10, b % 256, i]), t)
            rec.on_rx("front", bytes([b % 256, i]) * 4, t + 0.002)
        rec.log_json("/tick", {"tick": b, "t_s": t}, t)
        _wait_written(rec, expected=1 + (b + 1) * (2 * per_batch + 1))
    rec.close()
    return rec


def _wait_written(rec, expected, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while rec.stats().records_written < expected and rec.stats().recording:
        assert time.monotonic() < deadline, rec.stats()
        time.sleep(0.002)


def test_round_trip_keeps_every_record_header_config_and_device_info(tmp_path):
    rec = Recorder(RecorderConfig(tmp_path), runtime_config={"ports": {"front": "/dev/rc0"}},
                   software_version="1.2.3+abc")
    rec.start(t_s=5.0)
    rec.on_event("front", TapEvent.OPEN, "", 5.0)
    rec.on_tx("front", b"\x80\x15", 5.001)
    rec.on_rx("front", b"USB Roboclaw\n\x00\x12\x34", 5.0025)
    rec.set_device_info("front", firmware="USB Roboclaw 2x15a v4.1.34")
    rec.on_rx("hedgehog", b"\xff\x47\x01\x00", 5.003)
    rec.on_event("front", TapEvent.ERROR, "front: end of file", 5.5)
    rec.on_event("front", TapEvent.OPEN, "", 6.0)
    rec.log_json("/pose", {"x_m": 1.5, "y_m": -0.25, "yaw_rad": 3.0}, 5.01)
    rec.log_json("/bad", {"x": float("nan")}, 5.02)
    rec.close()
    st = rec.stats()
    assert (st.records_written, st.encode_errors, st.disk_errors) == (7, 1, 0)

    cap = read_capture(tmp_path)
    assert cap.problems == []
    assert cap.header.software_version == "1.2.3+abc"
    assert cap.header.loop_start_ns == 5_000_000_000
    assert cap.header.wall_start_ns > 1.7e18
    assert cap.config == {"ports": {"front": "/dev/rc0"}}
    assert cap.devices == {"front": {"firmware": "USB Roboclaw 2x15a v4.1.34"}}
    front = cap.port_records("front")
    assert [(r.kind, r.data, r.seq) for r in front] == [
        (fmt.Kind.OPEN, b"", 0), (fmt.Kind.TX, b"\x80\x15", 1),
        (fmt.Kind.RX, b"USB Roboclaw\n\x00\x12\x34", 2), (fmt.Kind.ERROR, b"", 3),
        (fmt.Kind.RECONNECT, b"", 4)]
    assert front[1].t_ns == 5_001_000_000
    assert front[3].detail == "front: end of file"
    assert cap.ports == ["front", "hedgehog"]
    assert [(j.topic, j.obj) for j in cap.json] == [
        ("/pose", {"x_m": 1.5, "y_m": -0.25, "yaw_rad": 3.0})]

    # The finished file is standard MCAP: the official reader uses its summary and index.
    with open(cap.files[0], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 7
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/serial/front", "/serial/hedgehog", "/pose"}
        schemas = {s.name: s.encoding for s in summary.schemas.values()}
        assert schemas["raptor.SerialRecord"] == "jsonschema"
        log_times = [m.log_time for _, _, m in reader.iter_messages()]
        assert min(log_times) >= cap.header.wall_start_ns  # wall-clock dates in Foxglove


@pytest.mark.slow
def test_kill_9_loses_at_most_the_last_second(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "tests.capture.crash_writer", str(tmp_path)],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    last = None
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        line = proc.stdout.readline()
        assert line, "writer exited early"
        last = float(line)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()

    cap = read_capture(tmp_path)
    assert cap.config == {"test": "crash"}
    assert any("without a footer" in p.message or "truncated" in p.message
               for p in cap.problems), cap.problems
    recorded = cap.port_records("front")
    assert [r.seq for r in recorded] == list(range(len(recorded)))  # nothing lost in between
    assert recorded[-1].t_s >= last - 1.0, (recorded[-1].t_s, last)


def test_disk_error_stops_recording_and_the_loop_goes_on(tmp_path):
    out = subprocess.run([sys.executable, "-m", "tests.capture.crash_writer", str(tmp_path),
                          "30000"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "control loop still running" in out.stdout
    assert "recording=False disk_errors=1" in out.stdout
    assert "File too large" in out.stdout  # EFBIG, the real error the OS gave


def test_truncated_tail_is_reported_and_the_rest_read(tmp_path):
    record(tmp_path, batches=6)
    path = next(tmp_path.glob("*.mcap"))
    full = path.read_bytes()
    complete = read_capture(path).port_records("front")
    assert len(complete) == 1 + 6 * 100
    for cut in (len(full) - 10, len(full) // 2, 300):
        cut_path = tmp_path / f"cut{cut}.bin"
        cut_path.write_bytes(full[:cut])
        cap = read_capture(cut_path)
        assert cap.problems and cap.problems[-1].offset <= cut
        got = cap.port_records("front")
        assert got == complete[: len(got)]
    half = read_capture(tmp_path / f"cut{len(full) // 2}.bin")
    assert 100 < len(half.port_records("front")) < len(complete)


def test_corrupt_chunk_is_reported_and_the_chunks_around_it_read(tmp_path):
    record(tmp_path, batches=6)
    path = next(tmp_path.glob("*.mcap"))
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 8] = bytes(8)  # zero 8 bytes inside a chunk's compressed data
    path.write_bytes(bytes(data))
    cap = read_capture(path)
    assert any("corrupt" in p.message for p in cap.problems), cap.problems
    seqs = [r.seq for r in cap.port_records("front")]
    assert seqs[0] == 0 and seqs[-1] == 600  # first and last chunks survive
    assert len(seqs) < 601


def test_garbage_after_the_data_is_reported(tmp_path):
    record(tmp_path, batches=2)
    path = next(tmp_path.glob("*.mcap"))
    full = path.read_bytes()
    path.write_bytes(full[: len(full) // 2] + b"\xee" * 50)
    cap = read_capture(path)
    assert cap.port_records("front")
    assert any("corrupt data" in p.message or "truncated" in p.message for p in cap.problems)


def test_not_a_capture_is_a_clear_error(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world")
    with pytest.raises(CaptureError, match="not an MCAP capture"):
        read_capture(p)
    with pytest.raises(CaptureError, match="cannot read: No such file"):
        read_capture(tmp_path / "missing.mcap")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CaptureError, match="no capture files"):
        read_capture(tmp_path / "empty")


def test_rotation_by_size_keeps_sequence_numbers_across_files(tmp_path):
    record(tmp_path, batches=8, max_file_bytes=1500)
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) >= 4
    for f in files:
        assert read_capture(f).problems == []
        assert read_capture(f).config == {"robot": {"track_m": 0.3}}
    cap = read_capture(tmp_path)
    assert [r.seq for r in cap.port_records("front")] == list(range(1 + 8 * 100))
    assert [read_capture(f).header.file_index for f in files] == list(range(len(files)))


def test_rotation_by_time(tmp_path):
    record(tmp_path, batches=5, per_batch=100, max_file_s=1.5)  # 5 s of loop time
    files = sorted(tmp_path.glob("*.mcap"))
    assert 3 <= len(files) <= 5
    for f in files:
        c = read_capture(f)
        assert (c.end_ns - c.port_records("front")[0].t_ns) / 1e9 < 1.5 + 1.01


def test_retention_deletes_the_oldest_files(tmp_path):
    old = tmp_path / "raptor-20000101T000000.000000Z-0000.mcap"
    old.write_bytes(b"x" * 100)
    other = tmp_path / "notes.txt"
    other.write_text("keep me")
    record(tmp_path, batches=10, max_file_bytes=1500, max_files=3)
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 3
    assert not old.exists() and other.exists()
    assert read_capture(files[0]).header.file_index > 0
    seqs = [r.seq for r in read_capture(files).port_records("front")]
    assert seqs[-1] == 1000 and seqs == list(range(seqs[0], 1001))


def test_retention_by_total_bytes(tmp_path):
    record(tmp_path, batches=10, max_file_bytes=1500, max_total_bytes=6000)
    total = sum(f.stat().st_size for f in tmp_path.glob("*.mcap"))
    assert total <= 6000 + 1500 * 2


def test_queue_is_bounded_and_drops_are_counted(tmp_path):
    rec = Recorder(RecorderConfig(tmp_path, max_pending_records=10, flush_period_s=1.0))
    rec.start(t_s=0.0)
    for i in range(100):
        rec.on_rx("p", b"x", i * 1e-3)
    assert rec.stats().dropped_records >= 90
    rec.close()
    assert rec.stats().records_written + rec.stats().dropped_records == 100


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="flush_period_s"):
        RecorderConfig(Path("."), flush_period_s=2.0)
    with pytest.raises(ValueError, match="compression"):
        RecorderConfig(Path("."), compression="gzip")


def test_started_before_the_loop_the_capture_starts_at_the_first_record(tmp_path):
    rec = Recorder(RecorderConfig(tmp_path, flush_period_s=0.01))
    rec.start()  # no running loop: as `raptor run` does before the clock's loop exists
    rec.set_device_info("front", firmware="v1")
    rec.on_tx("front", b"\x80\x15", 42.5)
    rec.close()
    cap = read_capture(tmp_path)
    assert cap.header.loop_start_ns == 42_500_000_000
    assert cap.devices == {"front": {"firmware": "v1"}}


@dataclass(frozen=True)
class _CaptureSection:
    enabled: bool
    directory: str
    max_file_mb: float
    max_file_s: float
    retention_mb: float


@dataclass(frozen=True)
class _RuntimeConfig:
    path: str
    capture: _CaptureSection


def test_open_recorder_takes_the_runtime_config_section_and_file(tmp_path):
    toml = tmp_path / "raptor.toml"
    toml.write_text('[capture]\ndirectory = "caps"\n')
    cfg = _RuntimeConfig(str(toml), _CaptureSection(True, str(tmp_path / "caps"), 0.5, 60.0, 5.0))
    rec = open_recorder(cfg)
    assert rec.config.max_file_bytes == 500_000 and rec.config.max_total_bytes == 5_000_000
    rec.on_rx("hedgehog", b"\xff", 1.0)
    rec.close()
    cap = read_capture(tmp_path / "caps")
    assert cap.config_text == toml.read_text()
    assert cap.config["capture"]["max_file_s"] == 60.0
    assert cap.header.extra == {"config_path": str(toml)}
