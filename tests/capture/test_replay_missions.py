"""`raptor replay` on the recorded missions in tests/captures/ (see its README).

Each fixture was recorded by `raptor run` against the simulated world
(`tools/make_capture_fixtures.py`); here the real runtime runs on it again, on the virtual clock,
and must do exactly what it did then: every byte sent, every tick's command, every pose. The
sidecar `<name>.json` holds what the simulator knew (ground truth, injected faults), which the
replay cannot see, so the outcome is checked against the world too.
"""

import asyncio
import dataclasses
import json
import math
from pathlib import Path

import pytest

from raptor.cli import main

ROOT = Path(__file__).resolve().parents[2]
CAPTURES = ROOT / "tests" / "captures"
MISSIONS = ("mission-2x2", "beacon-faults", "roboclaw-replug")


def replay(capsys, name: str, *options: str) -> tuple[int, dict]:
    code = main(["replay", str(CAPTURES / f"{name}.mcap"), "--json", *options])
    return code, json.loads(capsys.readouterr().out)


def facts(name: str) -> dict:
    return json.loads((CAPTURES / f"{name}.json").read_text())


_replays: dict[str, tuple[int, dict]] = {}


@pytest.fixture
def replayed(capsys):
    """The replay of a fixture (once per test session: each takes a few seconds)."""
    def get(name: str) -> tuple[int, dict]:
        if name not in _replays:
            _replays[name] = replay(capsys, name)
        return _replays[name]
    return get


def assert_reproduced(code: int, r: dict) -> None:
    """Byte-exact: every recorded tx byte sent again in order, every rx byte served, every
    tick's state and command, every recorded pose estimate — and nothing more."""
    assert r["divergence"] is None, r["divergence"]
    for port, p in r["ports"].items():
        assert p["tx_bytes_matched"] == p["tx_bytes_recorded"], port
        # what arrived while the recorded run was stopping, after its last tick and command,
        # is not read by the replay (the stopping takes no time on the virtual loop)
        assert p["rx_bytes_served"] + p["rx_bytes_after_shutdown"] == p["rx_bytes_recorded"]
        assert p["rx_bytes_after_shutdown"] <= 200, port
        assert p["complete"], port
    assert r["ticks"]["replayed"] == r["ticks"]["recorded"] > 500
    assert r["ticks"]["differing"] == 0, r["ticks"]["first_differing"]
    tr = r["trajectory"]
    assert tr["compared"] == tr["recorded_poses"] == tr["poses"] > 100
    assert tr["max_diff_from_recorded_m"] == 0.0
    assert r["mission_states"]["replayed"] == r["mission_states"]["recorded"]
    assert r["commands"]["mismatches"] == []
    assert r["reproduced"] is True
    assert code == 0


def assert_done_where_the_world_is(r: dict, f: dict, tolerance_m: float = 0.05) -> None:
    assert r["mission_state"] == "done"
    assert r["progress"]["rows_completed"] == list(range(f["plan"]["n_rows"]))
    assert r["progress"]["motion_index"] == r["progress"]["n_motions"]
    x, y, _ = r["trajectory"]["last"]
    tx, ty, _ = f["truth"]["final_pose"]
    assert math.hypot(x - tx, y - ty) < tolerance_m, (r["trajectory"]["last"], f["truth"])
    length_m, width_m = (float(v) for v in f["bed"].split("x"))
    x0, y0, x1, y1 = r["trajectory"]["bounds_m"]
    assert x0 > 0 and y0 > 0 and x1 < length_m and y1 < width_m
    assert f["truth"]["collisions"] == 0


def test_fixtures_are_small():
    # 450 kB until the runtime polled duty and currents at 25 Hz while moving (issue 15's
    # energy meter): the two-row missions grew by ≈5 %
    for name in MISSIONS:
        assert (CAPTURES / f"{name}.mcap").stat().st_size < 500_000, name


@pytest.mark.parametrize("name", MISSIONS)
def test_mission_replays_byte_exact(replayed, name):
    assert_reproduced(*replayed(name))


def test_2x2_mission_is_done_where_the_world_says_without_errors(replayed):
    _, r = replayed("mission-2x2")
    assert_done_where_the_world_is(r, facts("mission-2x2"))
    c = r["counters"]
    for rc in ("roboclaw_front", "roboclaw_back"):
        assert c[rc]["ok"] == c[rc]["transactions"] > 1000
        assert c[rc]["failed"] == c[rc]["crc_errors"] == c[rc]["port_lost"] == 0
        # a reply late on the loaded recording machine is retried, never lost
        assert c[rc]["timeouts"] <= c[rc]["retries"]
        assert c[rc]["connects"] == 1
    h = c["hedgehog"]
    assert h["crc_errors"] == h["bytes_skipped"] == h["port_lost"] == 0
    assert h["invalid_fixes"] == 0 and h["fixes"] > 200
    assert c["estimator"]["health"] == "ok"


def test_beacon_faults_are_counted_and_the_mission_still_done(replayed):
    f = facts("beacon-faults")
    _, r = replayed("beacon-faults")
    assert_done_where_the_world_is(r, f)
    c = r["counters"]
    h = c["hedgehog"]
    assert h["invalid_fixes"] > 0  # the "no fix" outage
    assert h["crc_errors"] + h["bytes_skipped"] > 0  # the garbage bursts
    assert c["estimator"]["beacon"]["gated"] > 0  # the outliers, rejected
    for rc in ("roboclaw_front", "roboclaw_back"):
        assert c[rc]["failed"] == c[rc]["crc_errors"] == c[rc]["port_lost"] == 0


def test_roboclaw_replug_is_replayed_and_the_mission_resumes(replayed):
    f = facts("roboclaw-replug")
    assert [e for e in f["faults"]["events"] if "unplug" in e]
    _, r = replayed("roboclaw-replug")
    assert_done_where_the_world_is(r, f)
    front = r["counters"]["roboclaw_front"]
    assert front["connects"] == 2 and front["port_lost"] >= 1 and front["reconnects"] >= 1
    assert r["counters"]["roboclaw_back"]["connects"] == 1
    port = r["ports"]["roboclaw_front"]
    assert port["losses_replayed"] >= 1 and port["opens"] >= 2
    states = r["mission_states"]["replayed"]
    assert "paused" in states and states[-1] == "done"


def test_two_replays_give_identical_results(capsys, replayed):
    first = replayed("mission-2x2")
    assert replay(capsys, "mission-2x2") == first


def test_a_changed_gain_is_reported_as_a_divergence(capsys, monkeypatch):
    """The check can fail: 10 % more heading gain in the line follower changes a command."""
    import raptor.mission.machine as machine

    original = machine.follow_line

    def follow_line(err, speed_m_s, control, limits):
        control = dataclasses.replace(control, heading_gain=control.heading_gain * 1.1)
        return original(err, speed_m_s, control, limits)

    monkeypatch.setattr(machine, "follow_line", follow_line)
    code, r = replay(capsys, "mission-2x2", "--stop-on-divergence")
    assert code == 1
    d = r["divergence"]
    assert d is not None and d.startswith("roboclaw_") and "tx bytes differ at t=" in d
    assert "expected [80 28" in d  # the first set-point command with the new gain


@pytest.mark.slow
def test_the_text_report_fits_a_screen_and_names_the_first_difference(capsys, tmp_path):
    """The text report printed every command reply twice in full (94 KB for a demo); now a
    verdict, counts and the first difference of each kind with its values, details in --json."""
    from raptor.capture.reader import read_capture

    capture = CAPTURES / "mission-2x2.mcap"
    assert main(["replay", str(capture)]) == 0
    out = capsys.readouterr().out.splitlines()
    ticks = [j.obj for j in read_capture([str(capture)]).json if j.topic == "/tick"]
    n_ticks = len(ticks)
    assert n_ticks > 1000   # the recording's own count
    assert out[0].startswith(f"replay:     reproduced: every tx byte, {n_ticks} ticks")
    assert len(out) <= 12
    # 2 % less acceleration: every set-point's acceleration field, and later the rate limiter
    text = read_capture([str(capture)]).config_text
    changed = tmp_path / "changed.toml"
    changed.write_text(text.replace("max_accel_m_s2 = 0.5", "max_accel_m_s2 = 0.49"))
    assert main(["replay", str(capture), "--config", str(changed)]) == 1
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].startswith("replay:     NOT reproduced: tx bytes, ticks differ")
    assert len(lines) <= 25 and len(out) < 3000, out
    assert ("expected -> SPEED_ACCEL_M1M2 (40) 13398, 0, 0, "
            "got -> SPEED_ACCEL_M1M2 (40) 13257") in out
    first_move = next(t["n"] for t in ticks if t["v_m_s"])  # the first limited acceleration
    assert f"first differing tick: n={first_move} at " in out and "v_m_s: replayed" in out
    assert main(["replay", str(capture), "--config", str(changed), "--json"]) == 1
    r = json.loads(capsys.readouterr().out)
    assert r["ticks"]["first_differing"]["differences"]["v_m_s"][1] == 0.01
    assert r["divergence_detail"]["expected_decoded"][0].startswith("-> SPEED_ACCEL_M1M2")


def test_the_real_hedgehog_capture_replays_through_the_runtimes_hedgehog_and_the_ekf():
    """tests/captures/hedgehog-2016-stationary.mcap: `raptor capture import --marvelmind` of a
    real hedgehog's bytes, through the runtime's hedgehog device (reader + clock aligners)
    into the EKF."""
    from drivers.marvelmind import MarvelmindReader
    from raptor.capture.replay import ReplaySession
    from raptor.config import HedgehogConfig
    from raptor.estimation import DeviceClockAligner, EkfConfig, PoseEstimator
    from raptor.runtime.devices import HedgehogDevice
    from raptor.runtime.measurements import BeaconFix

    session = ReplaySession(CAPTURES / "hedgehog-2016-stationary.mcap")
    device = HedgehogDevice(HedgehogConfig(path="hedgehog", baudrate=115200, latency_s=0.0),
                            MarvelmindReader(session.transport("hedgehog")),
                            DeviceClockAligner(latency_s=0.0), DeviceClockAligner(latency_s=0.0))

    async def run() -> tuple:
        loop = asyncio.get_running_loop()
        task = asyncio.create_task(device.run())
        ekf = None
        t = session.start_s
        while t < session.end_s + 0.5:
            t += 0.02
            await asyncio.sleep(t - loop.time())
            for m in device.take(t):
                if not isinstance(m, BeaconFix):
                    continue
                if ekf is None:
                    ekf = PoseEstimator(EkfConfig(), m.t_s, (m.x_m, m.y_m, 0.0))
                else:
                    ekf.on_beacon(m.t_s, m.x_m, m.y_m)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        return ekf, ekf.estimate(t)

    with asyncio.Runner(loop_factory=session.virtual_loop) as runner:
        ekf, est = runner.run(run())
    stats = device.reader.stats
    assert (stats["crc_errors"], stats["bytes_skipped"], stats["malformed"]) == (0, 0, 0)
    assert device.fixes == 142 and device.invalid_fixes == 0
    assert session.report().ok
    assert ekf.stats["beacon"]["accepted"] > 100 and ekf.stats["health"] != "lost"
    assert math.isfinite(est.x_m) and math.isfinite(est.y_m)


def test_virtual_time_stands_still_while_a_thread_works():
    """The runtime writes its journal in a worker thread; on the replay's virtual loop that
    must take no virtual time, or the replay's timing would depend on the thread's speed."""
    import time

    from raptor import clock

    async def main_() -> tuple[float, bool]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        timer = asyncio.create_task(asyncio.sleep(10.0))  # a timer the clock could jump to
        await asyncio.to_thread(time.sleep, 0.05)
        elapsed = loop.time() - t0
        done = timer.done()
        timer.cancel()
        return elapsed, done

    assert clock.run(main_(), clock.ClockSpec(clock.ClockKind.VIRTUAL)) == (0.0, False)
