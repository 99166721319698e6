"""``raptor capture`` without Foxglove: decoded channels, RoboClaw replies, plots; and the
errors it used to raise as tracebacks (subprocess tests where exit codes and pipes matter)."""

import csv
import io
import subprocess
import sys
from pathlib import Path

import pytest

from raptor.capture.reader import read_capture
from raptor.cli import main

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "tests" / "captures" / "mission-2x2.mcap"
HEDGEHOG_BIN = ROOT / "tests/drivers/marvelmind/data/hedgehog-2016-stationary.bin"


def raptor(*args, **kw):
    return subprocess.run([sys.executable, "-m", "raptor", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, **kw)


def test_dump_topic_csv_is_one_row_per_record_with_flattened_columns(capsys):
    assert main(["capture", "dump", str(MISSION), "--topic", "/pose", "--csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    cap = read_capture(MISSION)
    poses = [j.obj for j in cap.json if j.topic == "/pose"]
    assert len(rows) == len(poses) > 100
    assert list(rows[0])[:4] == ["time_s", "t_s", "x_m", "y_m"]
    assert float(rows[7]["x_m"]) == poses[7]["x_m"]  # exact: repr of the float
    assert main(["capture", "dump", str(MISSION), "--topic", "/tick", "--csv",
                 "--from", "5", "--to", "6"]) == 0
    ticks = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert 45 <= len(ticks) <= 51 and {"pose.0", "pose.1", "pose.2", "v_m_s"} <= set(ticks[0])


def test_dump_topic_lines_are_key_value(capsys):
    assert main(["capture", "dump", str(MISSION), "--topic", "/mission/state"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len([j for j in read_capture(MISSION).json
                              if j.topic == "/mission/state"]) >= 5
    assert "state=aligning" in lines[0] and "previous=idle" in lines[0]


def test_roboclaw_replies_are_decoded_and_paired_with_their_requests(capsys):
    assert main(["capture", "dump", str(MISSION), "--port", "roboclaw_back", "--decode",
                 "--from", "10", "--to", "10.2"]) == 0
    out = capsys.readouterr().out
    assert "= -> READ_ENCODERS (78)" in out
    assert "= <- READ_ENCODERS (78): Encoders(m1_counts=" in out
    assert "= <- SPEED_ACCEL_M1M2 (40): ack" in out
    assert "no reply" not in out and "stray" not in out


def test_port_names_accept_the_device_file_spelling(tmp_path, capsys):
    """docs/capture.md's `extract --port roboclaw-front` failed: the capture says roboclaw_front."""
    out = tmp_path / "front-tx.bin"
    assert main(["capture", "extract", str(MISSION), "--port", "roboclaw-front",
                 "--direction", "tx", "-o", str(out)]) == 0
    cap = read_capture(MISSION)
    assert out.read_bytes() == b"".join(r.data for r in cap.port_records("roboclaw_front")
                                        if r.kind.value == "tx")
    assert "roboclaw_front" in capsys.readouterr().out


def test_plot_writes_the_three_figures(tmp_path):
    assert main(["capture", "plot", str(MISSION), "-o", str(tmp_path / "plots")]) == 0
    for name in ("trajectory.png", "speeds.png", "health.png"):
        data = (tmp_path / "plots" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


@pytest.mark.parametrize("command", [["capture", "dump"], ["replay"]])
def test_output_into_a_closed_pipe_is_not_a_traceback(command):
    """`raptor capture dump FILE | head` and `raptor replay FILE | head` raised
    BrokenPipeError (any command: raptor.cli handles it)."""
    proc = subprocess.Popen([sys.executable, "-m", "raptor", *command, str(MISSION)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_extract_to_a_missing_folder_or_a_folder_is_one_line_exit_2(tmp_path):
    for target, words in ((tmp_path / "nodir" / "x.bin", "does not exist"),
                          (tmp_path, "is a folder")):
        proc = raptor("capture", "extract", str(MISSION), "--port", "hedgehog", "-o",
                      str(target))
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and words in proc.stderr, proc.stderr
    assert not (tmp_path / "nodir").exists()


def test_import_does_not_create_missing_folders(tmp_path):
    """`import -o /nonexistent/x.mcap` silently created /nonexistent/."""
    target = tmp_path / "missing" / "x.mcap"
    proc = raptor("capture", "import", "--marvelmind", str(HEDGEHOG_BIN), "-o", str(target))
    assert proc.returncode == 2 and "does not exist" in proc.stderr, proc.stderr
    assert proc.stderr.count("\n") == 1
    assert not target.parent.exists()


def test_csv_needs_exactly_one_topic():
    proc = raptor("capture", "dump", str(MISSION), "--csv")
    assert proc.returncode == 2 and "--topic" in proc.stderr and "Traceback" not in proc.stderr
