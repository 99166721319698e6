"""The simulated world and the real runtime in lockstep on a paced virtual clock."""

import dataclasses
import time

import pytest

from raptor.capture.reader import read_capture
from raptor.capture.replay import ReplaySession
from raptor.sim.lockstep import LockstepSetup, run_lockstep
from raptor.sim.world import WorldConfig
from tests.mission.util import two_row_plan

WORLD = WorldConfig(bed_length_m=2.0, bed_width_m=1.0, start=(0.3, 0.3, 0.0))


def test_host_stalls_slow_the_run_down_but_never_fault_it(tmp_path):
    """Each state change stalls the whole process for 0.4 s of wall time — at x5 on a scaled
    clock 2 s of loop time, ten times what the overrun fault allows. In lockstep nothing is
    late: the mission is done, no tick overran, and the pace says how much slower it ran."""
    stalls = []

    def stall(status, t_s):
        stalls.append(t_s)
        time.sleep(0.4)

    setup = LockstepSetup(WORLD, tmp_path, link_enabled=False)
    r = run_lockstep(setup, two_row_plan(), 5.0, on_state=stall)
    assert r.stop_reason == "mission done" and r.exit_code == 0
    assert r.state["state"] == "done" and r.state["rows_completed"] == [0, 1]
    assert r.telemetry["loop"]["overruns"] == 0
    assert len(stalls) >= 5
    assert r.pace.behind_s >= 0.3 * len(stalls)
    assert r.achieved_speed < 5.0
    assert r.sim_s == pytest.approx(23.0, abs=3.0)
    assert not r.interrupted


def test_a_finished_run_reports_telemetry_published_after_the_end(tmp_path):
    """The report's energy is the last telemetry's: published once a second, the one before
    ``done`` misses up to a second of the mission (5 J of the electronics alone)."""
    done_t: list[float] = []

    def on_state(status, t_s):
        if status["state"] == "done" and not done_t:
            done_t.append(status["t_s"])

    setup = LockstepSetup(WORLD, tmp_path, link_enabled=False)
    r = run_lockstep(setup, two_row_plan(), 50.0, on_state=on_state)
    assert r.stop_reason == "mission done" and done_t
    assert r.telemetry["t_s"] > done_t[0]


def test_lockstep_capture_holds_the_real_bytes_and_replays_exactly(tmp_path):
    setup = LockstepSetup(WORLD, tmp_path, link_enabled=False)
    r = run_lockstep(setup, two_row_plan(), 50.0)
    assert r.state["state"] == "done"
    cap = read_capture(tmp_path / "captures")
    assert not cap.problems
    assert set(cap.ports) == {"roboclaw_front", "roboclaw_back", "hedgehog"}
    assert sum(len(s.data) for s in cap.serial if s.port == "hedgehog") > 50_000
    from raptor.capture.replay_cli import run_runtime

    session = ReplaySession(cap)
    args = type("A", (), {"config": None, "plan": None, "start": False, "paced": False,
                          "speed": 1.0, "stop_on_divergence": False})()
    outcome = run_runtime(session, args)
    report = session.report()
    assert report.divergence is None, report.divergence
    assert all(p.tx_bytes_matched == p.tx_bytes_recorded for p in report.ports.values())
    assert outcome.mission_state == "done"


def test_the_generated_config_keeps_the_real_robots_timing_limits(tmp_path):
    from raptor.config import load_config
    from raptor.sim.lockstep import write_runtime_config

    cfg = load_config(write_runtime_config(LockstepSetup(WORLD, tmp_path)))
    # not widened by the speed factor, as the scaled-clock config is: nothing here is late
    assert cfg.limits.max_overrun_s == pytest.approx(0.2)
    assert cfg.limits.device_timeout_s == pytest.approx(0.25)
    assert cfg.devices.hedgehog.path == "nullmodem:hedgehog"
    assert dataclasses.asdict(cfg.mission)["state_dir"] == str(tmp_path.resolve() / "state")
