"""The robot link in its own process, driven by ``raptor ctl`` (real sessions on 127.0.0.1)."""

from __future__ import annotations

import json
import signal
import threading
import time

import pytest
import zenoh

from raptor.cli import main
from raptor.link.config import open_session
from tests.link.conftest import client_settings
from tests.link.mini_runtime import small_plan
from tests.link.procs import robot_process

PEER = {"mode": "peer", "listen": ["tcp/127.0.0.1:0"], "adminspace": True}


@pytest.fixture(scope="module")
def robot():
    with robot_process("r1", PEER) as (proc, locator):
        yield proc, locator


def ctl(locator: str, *argv: str) -> int:
    return main(["ctl", "--connect", locator, "--robot", "r1", *argv])


def test_status_is_readable(robot, capsys):
    assert ctl(robot[1], "status") == 0
    out = capsys.readouterr().out
    assert "robot   r1" in out and "state   idle" in out and "x 0.500 m" in out


def test_mission_through_ctl(robot, capsys, tmp_path):
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(small_plan()))
    assert ctl(robot[1], "upload", str(plan_file)) == 0
    out = capsys.readouterr().out
    plan_id = out.split("plan_id ")[1].split()[0]
    assert ctl(robot[1], "start", "--plan-id", plan_id) == 0
    assert "ok -> running" in capsys.readouterr().out
    assert ctl(robot[1], "pause", "--reason", "door open") == 0
    assert "paused (door open)" in capsys.readouterr().out
    assert ctl(robot[1], "estop") == 0
    assert ctl(robot[1], "resume") == 1
    assert "refused: invalid-state: resume: not allowed in state estop" in capsys.readouterr().err
    assert ctl(robot[1], "stop") == 0
    assert ctl(robot[1], "set-pose", "1", "1", "0.5") == 0
    capsys.readouterr()
    assert ctl(robot[1], "--json", "status") == 0
    status = json.loads(capsys.readouterr().out)
    assert status["state"] == "idle" and status["pose"]["yaw_rad"] == 0.5


def test_plan_outside_the_bed_is_refused_by_the_robot(robot, capsys, tmp_path):
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(small_plan(length_m=6.0)))
    assert ctl(robot[1], "upload", str(plan_file)) == 1
    assert "refused: bad-request: plan: plan: point" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "fragment"), [
    (["upload", "/nonexistent.json"], "FILE: cannot read"),
    (["--timeout", "0", "status"], "--timeout: must be in"),
    (["--robot", "r*", "status"], "--robot:"),
    (["--connect", "tcp/localhost", "status"], "--connect:"),
])
def test_usage_errors_exit_2_without_traceback(argv, fragment, capsys, tmp_path):
    assert main(["ctl", "--robot", "r1", *argv]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_not_a_plan_file_is_a_usage_error(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": "raptor.plan/1"}')
    assert main(["ctl", "--robot", "r1", "upload", str(bad)]) == 2
    assert "bed: missing" in capsys.readouterr().err


def test_robot_verbs_need_a_robot(capsys):
    assert main(["ctl", "--connect", "tcp/127.0.0.1:9", "estop"]) == 2
    assert "--robot: needed for estop" in capsys.readouterr().err


def test_status_without_a_robot_lists_the_robots_online(robot, capsys):
    assert main(["ctl", "--connect", robot[1], "status"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"robots seen via {robot[1]}: r1;")
    assert main(["ctl", "--connect", robot[1], "--json", "status"]) == 0
    assert json.loads(capsys.readouterr().out)["robots"] == ["r1"]


def test_nothing_listening_is_unreachable_in_one_line(capsys):
    assert main(["ctl", "--connect", "tcp/127.0.0.1:9", "--robot", "r1", "status"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("raptor ctl: robot 'r1' is not reachable: cannot connect to "
                          "tcp/127.0.0.1:9: nothing accepted the connection")
    assert ".rs:" not in err and "Single(" not in err


def test_unknown_robot_is_unreachable_within_the_timeout(robot, capsys):
    t0 = time.monotonic()
    assert main(["ctl", "--connect", robot[1], "--robot", "r9", "--timeout", "0.5",
                 "status"]) == 3
    assert time.monotonic() - t0 < 5
    assert "robot 'r9' is not reachable: no answer on raptor/r9/cmd/status within 0.5 s" \
        in capsys.readouterr().err


def test_watch_prints_json_lines(robot, capsys):
    assert ctl(robot[1], "--json", "watch", "--count", "6", "--duration", "10") == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert {"event": "online", "robot": "r1"} in lines
    poses = [x for x in lines if x.get("kind") == "pose"]
    assert poses and all(p["robot"] == "r1" and "x_m" in p for p in poses)


def test_liveliness_vanishes_when_the_robot_process_is_killed():
    with robot_process("r5", PEER) as (proc, locator):
        session = open_session(client_settings(locator))
        try:
            events: list[tuple[str, bool]] = []
            gone = threading.Event()

            def on_alive(sample):
                events.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))
                if sample.kind == zenoh.SampleKind.DELETE:
                    gone.set()
            sub = session.liveliness().declare_subscriber("raptor/*/alive", on_alive,
                                                          history=True)
            deadline = time.monotonic() + 5
            while not events and time.monotonic() < deadline:
                time.sleep(0.02)
            proc.send_signal(signal.SIGKILL)
            assert gone.wait(5), events
            assert events == [("raptor/r5/alive", True), ("raptor/r5/alive", False)]
            sub.undeclare()
        finally:
            session.close()


def test_watch_of_an_absent_robot_says_so_and_exits_3(robot, capsys):
    assert main(["ctl", "--connect", robot[1], "--robot", "r9", "--timeout", "0.3", "--json",
                 "watch", "--duration", "0.8"]) == 3
    assert "robot 'r9' not seen within 0.3 s; still waiting" in capsys.readouterr().err


def test_a_frozen_robot_vanishes_within_its_lease():
    """SIGSTOP keeps the socket open (like a dead Wi-Fi link): the 2 s lease ends it."""
    with robot_process("r6", PEER) as (proc, locator):
        session = open_session(client_settings(locator))
        try:
            seen, gone = threading.Event(), threading.Event()

            def on_alive(sample):
                (gone if sample.kind == zenoh.SampleKind.DELETE else seen).set()
            sub = session.liveliness().declare_subscriber("raptor/r6/alive", on_alive,
                                                          history=True)
            assert seen.wait(5)
            proc.send_signal(signal.SIGSTOP)
            t0 = time.monotonic()
            try:
                assert gone.wait(8)
                assert time.monotonic() - t0 >= 1.0      # the lease, not a closed socket
            finally:
                proc.send_signal(signal.SIGCONT)
            sub.undeclare()
        finally:
            session.close()


def test_options_may_follow_the_verb(robot, capsys):
    assert main(["ctl", "--connect", robot[1], "status", "--robot", "r1", "--json"]) == 0
    assert "state" in json.loads(capsys.readouterr().out)
