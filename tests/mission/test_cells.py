"""Multi-cell plans: roles in the plan's order, progress by cell, a cursor that resumes at the
right row of the right cell, and the pause a battery stop asks for."""

import json
import math

import pytest

from raptor.mission.journal import Journal, JournalEntry
from raptor.mission.machine import MissionMachine, MissionStateError, State
from raptor.plan import MotionRole, Plan, plan_from_json, plan_hash
from tests.mission.test_machine import Run
from tests.mission.util import KinematicPose, example_config, two_row_plan

CFG = example_config()


def two_cell_plan() -> Plan:
    """Cell 0: row 0, turn, transition, turn, row 1, end scan; a connector east; cell 1: turn,
    row 2, turn, transition, turn, row 3."""
    return plan_from_json({
        "schema": "raptor.plan/1",
        "bed": {"length_m": 4.0, "width_m": 1.0},
        "start": {"x_m": 0.3, "y_m": 0.3, "yaw_rad": 0.0},
        "motions": [
            {"kind": "straight", "from_m": [0.3, 0.3], "to_m": [1.3, 0.3], "row": 0, "cell": 0},
            {"kind": "rotate", "at_m": [1.3, 0.3], "heading_rad": math.pi / 2, "cell": 0},
            {"kind": "straight", "from_m": [1.3, 0.3], "to_m": [1.3, 0.7], "row": None,
             "cell": 0},
            {"kind": "rotate", "at_m": [1.3, 0.7], "heading_rad": math.pi, "cell": 0},
            {"kind": "straight", "from_m": [1.3, 0.7], "to_m": [0.3, 0.7], "row": 1, "cell": 0},
            {"kind": "rotate", "at_m": [0.3, 0.7], "heading_rad": 0.0, "cell": 0,
             "role": "scan"},
            {"kind": "straight", "from_m": [0.3, 0.7], "to_m": [2.3, 0.7], "row": None,
             "role": "connector"},
            {"kind": "rotate", "at_m": [2.3, 0.7], "heading_rad": -math.pi / 2, "cell": 1},
            {"kind": "straight", "from_m": [2.3, 0.7], "to_m": [2.3, 0.3], "row": None,
             "cell": 1},
            {"kind": "rotate", "at_m": [2.3, 0.3], "heading_rad": 0.0, "cell": 1},
            {"kind": "straight", "from_m": [2.3, 0.3], "to_m": [3.3, 0.3], "row": 2, "cell": 1},
            {"kind": "rotate", "at_m": [3.3, 0.3], "heading_rad": math.pi / 2, "cell": 1},
            {"kind": "straight", "from_m": [3.3, 0.3], "to_m": [3.3, 0.7], "row": None,
             "cell": 1},
            {"kind": "rotate", "at_m": [3.3, 0.7], "heading_rad": math.pi, "cell": 1},
            {"kind": "straight", "from_m": [3.3, 0.7], "to_m": [2.3, 0.7], "row": 3, "cell": 1},
        ],
    })


def test_runs_a_two_cell_plan_in_order_with_progress_by_cell():
    plan = two_cell_plan()
    assert plan.motions[6].role is MotionRole.CONNECTOR and plan.motions[5].role is MotionRole.SCAN
    r = Run()
    r.m.start(plan, r.t)
    seen: list[tuple[int, int | None, str]] = []
    while r.m.state is not State.DONE:
        r.steps(1)
        p = r.m.progress()
        if not seen or seen[-1][0] != p.motion_index:
            seen.append((p.motion_index, p.cell, p.state.value))
        assert r.t < 300
    assert [i for i, _, _ in seen] == list(range(16))
    assert [c for _, c, _ in seen[:15]] == [m.cell for m in plan.motions]
    assert r.m.rows_completed == [0, 1, 2, 3]
    p = r.m.progress()
    assert (p.n_cells, p.cells_completed, p.resume_index, p.cell) == (2, (0, 1), 15, None)
    states = r.states()
    assert states.count("row") == 4 and "aligning" not in states


def _run_until(m: MissionMachine, pose: KinematicPose, t: float, cond, journal=None):
    while not cond():
        t += 0.02
        pose.apply(m.step(t, pose), 0.02)
        if journal is not None:
            journal.write(JournalEntry.from_progress(m.progress(), t,
                                                     (pose.x_m, pose.y_m, pose.yaw_rad)))
        assert t < 300, m.state
    return t


def test_the_cursor_passes_scans_and_connectors_and_a_restart_resumes_in_the_right_cell(
        tmp_path):
    plan = two_cell_plan()
    j = Journal(tmp_path / "journal.json", fsync=False)
    m = MissionMachine(CFG.control, CFG.limits)
    pose = KinematicPose(0.3, 0.3, 0.0)
    t = 0.0
    m.step(t, pose)
    m.start(plan, t)
    # killed in the middle of cell 1's first transition (after the connector)
    t = _run_until(m, pose, t, lambda: m.motion_index == 8 and pose.y_m < 0.5, j)
    entry = j.load(plan_hash(plan))
    assert entry is not None
    assert entry.resume_index == 8        # past the scan, the connector and cell 1's turn
    assert entry.rows_completed == (0, 1)
    assert (entry.cell, entry.n_cells, entry.cells_completed) == (1, 2, (0,))
    assert (entry.resume_cell, entry.next_row) == (1, 2)
    raw = json.loads(j.path.read_text())
    assert raw["resume_cell"] == 1 and raw["next_row"] == 2

    m2 = MissionMachine(CFG.control, CFG.limits)
    m2.step(t, pose)
    m2.start(plan_from_json(plan.to_json()), t, resume_index=entry.resume_index,
             rows_completed=entry.rows_completed)
    assert m2.progress().cell == 1
    xs: list[float] = []
    _run_until(m2, pose, t, lambda: xs.append(pose.x_m) or m2.state is State.DONE)
    assert m2.rows_completed == [0, 1, 2, 3]
    assert min(xs) > 2.2      # never drove back across the connector into cell 0


def test_a_row_ended_short_holds_the_cursor_at_that_row():
    plan = two_cell_plan()
    r = Run()
    r.m.start(plan, r.t)
    r.until(lambda: r.m.state is State.ROW and r.pose.x_m > 0.6)
    r.pose.x_m += 0.5          # the estimate jumps ahead: not coverage
    r.until(lambda: r.m.motion_index >= 3)
    p = r.m.progress()
    assert p.rows_completed == () and p.resume_index == 0 and p.next_row == 0


def test_plan_without_cells_keeps_its_cursor_and_its_journal_bytes(tmp_path):
    r = Run()
    plan = two_row_plan()
    r.m.start(plan, r.t)
    r.until(lambda: r.m.motion_index == 3)
    p = r.m.progress()
    assert p.resume_index == 1           # the motion after row 0, not after the turn
    assert (p.cell, p.n_cells, p.cells_completed, p.resume_cell, p.next_row) == \
        (None, 0, (), None, None)
    e = JournalEntry.from_progress(p, 1.0, (0.0, 0.0, 0.0))
    assert set(e.to_json()) == {"schema", "plan_id", "state", "resume_index", "rows_completed",
                                "motion_index", "row", "distance_along_row_m", "t_s", "pose"}


def test_an_old_journal_reads_as_a_plan_without_cells(tmp_path):
    path = tmp_path / "journal.json"
    path.write_text(json.dumps({
        "schema": "raptor.journal/1", "plan_id": "abc", "state": "row", "resume_index": 1,
        "rows_completed": [0], "motion_index": 4, "row": 1, "distance_along_row_m": 0.5,
        "t_s": 3.0, "pose": [1.0, 0.7, 3.14]}))
    e = Journal(path, fsync=False).load("abc")
    assert e is not None and e.n_cells == 0 and e.cell is None and e.resume_cell is None


def test_pause_after_ends_the_row_then_waits_for_the_operator():
    plan = two_cell_plan()
    r = Run()
    r.m.start(plan, r.t)
    r.until(lambda: r.m.state is State.ROW and r.pose.x_m > 0.6)
    r.m.pause_after(0, "battery low: stopping after row 0")
    assert r.m.pause_requested == (0, "battery low: stopping after row 0")
    r.until(lambda: r.m.state is State.PAUSED)
    assert r.m.rows_completed == [0] and r.m.motion_index == 1
    assert "battery low" in r.m.reason and r.m.progress().resume_index == 1
    r.m.set_hold("x", "something", r.t)
    r.m.set_hold("x", None, r.t)
    r.steps(100)
    assert r.m.state is State.PAUSED      # not auto-resumed: the operator resumes
    r.m.resume(r.t)
    assert r.m.state is State.TURNING
    r.until(lambda: r.m.state is State.DONE)
    assert r.m.rows_completed == [0, 1, 2, 3]


def test_pause_after_rejects_motions_behind_or_outside():
    r = Run()
    r.m.start(two_cell_plan(), r.t)
    r.until(lambda: r.m.motion_index == 2)
    with pytest.raises(MissionStateError):
        r.m.pause_after(1, "x")
    with pytest.raises(MissionStateError):
        r.m.pause_after(15, "x")
