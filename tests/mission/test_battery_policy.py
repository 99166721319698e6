"""Battery-aware missions: the start refusal with both figures, the stop after the row at a
pose clear of openings, and the resume from the journaled cursor after a swap and a restart."""

import pytest

from raptor.bed import bed_from_json
from raptor.energy import predict
from raptor.estimation.battery import DEFAULT_PACK
from raptor.mission.battery_policy import (
    BatteryPolicy,
    BatteryPolicyConfig,
    check_start,
    energy_left_j,
)
from raptor.mission.journal import Journal, JournalEntry
from raptor.mission.machine import MissionMachine, State
from raptor.plan import plan_hash
from tests.mission.test_cells import two_cell_plan
from tests.mission.util import KinematicPose, example_config

CFG = example_config()

#: 4 × 1 m with a hatch just past the end of row 0 (row 0 ends at (1.3, 0.3))
HATCH_BED = bed_from_json({
    "schema": "raptor.bed/1", "units": "m", "name": "hatch-test",
    "outline": {"type": "Polygon",
                "coordinates": [[[0, 0], [4, 0], [4, 1], [0, 1], [0, 0]]]},
    "features": [{"geometry": {"type": "Polygon", "coordinates": [
        [[1.6, 0.1], [1.9, 0.1], [1.9, 0.35], [1.6, 0.35], [1.6, 0.1]]]},
        "properties": {"kind": "hatch"}}]})


def test_start_is_refused_with_both_figures_and_what_would_fit():
    plan = two_cell_plan()
    predicted = predict(plan).energy_j
    ok = check_start(plan, predicted * 1.25 + 1.0)
    assert ok.ok and "needs" in ok.reason
    short = check_start(plan, predicted * 0.6)
    assert not short.ok
    assert short.need_j == pytest.approx(predicted * 1.25)
    assert short.have_j == pytest.approx(predicted * 0.6)
    assert 0 < short.fits_rows < 4 and short.fits_cells <= 1 and short.n_cells == 2
    assert f"of 4 rows, {short.fits_cells} of 2 cells would fit" in short.reason
    assert f"{short.need_j:.0f} J" in short.reason and f"{short.have_j:.0f} J" in short.reason
    # resuming in cell 1 needs only its rest
    later = check_start(plan, predicted * 0.6, start_index=7)
    assert later.ok and later.predicted_j < predicted / 2 + 1


def test_safe_stops_keep_clear_of_the_hatch():
    policy = BatteryPolicy(two_cell_plan(), HATCH_BED)
    # the end of row 0 and its turn are 4 cm from the hatch: the first safe stop is the end
    # of the transition, (1.3, 0.7)
    assert policy.safe_stop(0) == 2 and policy.safe_stop(1) == 2
    assert policy.safe_stop(4) == 4
    assert BatteryPolicy(two_cell_plan()).safe_stop(0) == 0     # no bed: every end is safe


def _drive(m, pose, t, cond, policy=None, have=lambda: 1e9, journal=None):
    while not cond():
        t += 0.02
        pose.apply(m.step(t, pose), 0.02)
        p = m.progress()
        if policy is not None and m.state in (State.ROW, State.TRANSITION, State.TURNING,
                                              State.ALIGNING):
            d = policy.decide(p.motion_index, p.distance_along_row_m, have())
            if d is not None and m.pause_requested is None and m.state is not State.PAUSED:
                m.pause_after(d.stop_after, d.reason)
        if journal is not None:
            journal.write(JournalEntry.from_progress(p, t, (pose.x_m, pose.y_m, pose.yaw_rad)))
        assert t < 300, m.state
    return t


def test_low_battery_ends_the_row_stops_clear_of_the_hatch_and_resumes_after_a_swap(tmp_path):
    plan = two_cell_plan()
    policy = BatteryPolicy(plan, HATCH_BED, BatteryPolicyConfig(margin=0.25))
    # just too little to do row 1 after row 0 and reach the hatch
    have = policy.need_j(0, 0.5) * 1.25 - 1.0
    j = Journal(tmp_path / "journal.json", fsync=False)
    m = MissionMachine(CFG.control, CFG.limits)
    pose = KinematicPose(0.3, 0.3, 0.0)
    t = 0.0
    m.step(t, pose)
    m.start(plan, t)
    t = _drive(m, pose, t, lambda: m.state is State.PAUSED, policy, lambda: have, j)
    d = policy.decision
    assert d is not None and d.stop_after == 2
    assert "ending row 0" in d.reason and "stopping after motion 2" in d.reason
    assert m.rows_completed == [0] and m.motion_index == 3
    assert "battery" in m.reason
    assert (pose.x_m, pose.y_m) == pytest.approx((1.3, 0.7), abs=0.05)
    assert HATCH_BED.openings.distance(__import__("shapely").Point(pose.x_m, pose.y_m)) > 0.35
    ticks = iter(range(250))
    t = _drive(m, pose, t, lambda: next(ticks, None) is None, policy, lambda: have, j)
    assert m.state is State.PAUSED                                    # it waits, 5 s
    entry = j.load(plan_hash(plan))
    assert entry is not None and entry.resume_index == 3 and entry.state == "paused"
    assert entry.next_row == 1

    # battery swapped, `raptor run` restarted: a new machine resumes at the cursor
    policy.rearm()
    m2 = MissionMachine(CFG.control, CFG.limits)
    m2.step(t, pose)
    m2.start(plan, t, resume_index=entry.resume_index, rows_completed=entry.rows_completed)
    _drive(m2, pose, t, lambda: m2.state is State.DONE, policy, lambda: 1e9)
    assert m2.rows_completed == [0, 1, 2, 3]
    assert policy.decision is None


def test_below_the_cutoff_the_row_is_ended_whatever_the_energy():
    policy = BatteryPolicy(two_cell_plan(), None, BatteryPolicyConfig(cutoff_soc=0.1))
    assert policy.decide(0, 0.2, 1e9, soc=0.5) is None
    d = policy.decide(0, 0.2, 1e9, soc=0.08)
    assert d is not None and d.stop_after == 0 and "below the cutoff 10%" in d.reason
    assert policy.decide(5, 0.0, 1e9, soc=0.9) is d      # latched until rearm


def test_energy_left_stops_at_the_policy_cutoff():
    cfg = BatteryPolicyConfig(cutoff_soc=0.10)
    assert energy_left_j(DEFAULT_PACK, 0.10, cfg) == 0.0
    assert energy_left_j(DEFAULT_PACK, 0.5, cfg) == pytest.approx(DEFAULT_PACK.energy_j(0.5, 0.1))
    assert energy_left_j(DEFAULT_PACK, 0.5, BatteryPolicyConfig(cutoff_soc=0.0)) == \
        pytest.approx(DEFAULT_PACK.remaining_j(0.5))          # never below the pack's own


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="detour_factor"):
        BatteryPolicyConfig(detour_factor=0.5)
