import json

from raptor.mission.journal import Journal, JournalEntry
from raptor.mission.machine import MissionMachine, State
from raptor.plan import plan_from_json, plan_hash
from tests.mission.util import KinematicPose, example_config, two_row_plan

CFG = example_config()


def _entry(plan_id: str, state: State = State.ROW, resume_index: int = 1) -> JournalEntry:
    return JournalEntry(plan_id, state, resume_index, (0,), 2, None, 0.0, 12.5)


def test_write_read_roundtrip_and_atomic_replace(tmp_path):
    j = Journal(tmp_path / "state" / "journal.json")
    assert j.read() is None
    e = _entry("abc")
    j.write(e)
    assert j.read() == e
    assert not (tmp_path / "state" / "journal.json.tmp").exists()
    assert json.loads((tmp_path / "state" / "journal.json").read_text())["schema"] == \
        "raptor.journal/1"


def test_load_discards_a_journal_of_another_plan(tmp_path):
    j = Journal(tmp_path / "journal.json", fsync=False)
    j.write(_entry("old-plan"))
    assert j.load("new-plan") is None
    assert not j.path.exists()


def test_load_discards_a_corrupt_journal(tmp_path):
    j = Journal(tmp_path / "journal.json", fsync=False)
    j.path.write_text('{"schema": "raptor.journal/1", "plan_id": "x"')
    assert j.load("x") is None
    assert not j.path.exists()
    j.path.write_text('{"schema": "raptor.journal/1", "plan_id": "x"}')
    assert j.load("x") is None
    good = _entry("x").to_json()
    j.path.write_text(json.dumps(good | {"state": "rowing"}))  # no such state
    assert j.load("x") is None
    assert not j.path.exists()


def test_a_completed_run_is_not_resumed(tmp_path):
    j = Journal(tmp_path / "journal.json", fsync=False)
    j.write(_entry("p", state=State.DONE, resume_index=5))
    assert j.load("p") is None


def test_resume_after_restart_from_the_last_completed_row(tmp_path):
    """A mission killed mid row 1 resumes at the motion after row 0, and counts row 1 only
    once it has been driven end to end."""
    plan = two_row_plan()
    j = Journal(tmp_path / "journal.json", fsync=False)
    m = MissionMachine(CFG.control, CFG.limits)
    pose = KinematicPose(0.3, 0.3, 0.0)
    t = 0.0
    m.step(t, pose)
    m.start(plan, t)
    while not (m.state is State.ROW and m.motion_index == 4 and pose.x_m < 1.0):
        t += 0.02
        pose.apply(m.step(t, pose), 0.02)
        j.write(JournalEntry.from_progress(m.progress(), t))
    on_disk = j.load(plan_hash(plan))
    assert on_disk is not None
    assert on_disk.rows_completed == (0,) and on_disk.resume_index == 1
    assert on_disk.row == 1 and on_disk.distance_along_row_m > 0.5

    # "restart": a new machine, the robot where it was (mid row 1, with its heading)
    m2 = MissionMachine(CFG.control, CFG.limits)
    m2.step(t, pose)
    m2.start(plan_from_json(plan.to_json()), t, resume_index=on_disk.resume_index,
             rows_completed=on_disk.rows_completed)
    assert m2.state is State.ALIGNING  # back to the end of row 0 first
    while m2.state is not State.DONE:
        t += 0.02
        pose.apply(m2.step(t, pose), 0.02)
        assert t < 300
    assert m2.rows_completed == [0, 1]
