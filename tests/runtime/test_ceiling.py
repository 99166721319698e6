"""The runtime on a real ceiling (issue 15 §1): the robot's bed from its config, the plan checks
at upload and start, and the per-tick geofence that faults before the body reaches the outline.

The core is ticked by hand (``tests.runtime.test_core.Bench``: a bookkeeping robot that drives
straight on whatever it is told), so every decision is deterministic whatever the load.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from raptor.bed import bed_from_json, rectangle
from raptor.errors import ConfigError
from raptor.link.watch import render_status
from raptor.mission.journal import Journal
from raptor.mission.machine import State
from raptor.plan import BedRef, plan_from_json
from raptor.runtime.api import CommandError, ErrorCode
from raptor.runtime.core import ControlCore
from raptor.runtime.telemetry import state_dict
from tests.mission.util import two_row_plan
from tests.runtime.harness import make_config
from tests.runtime.test_core import Bench

#: the 2 × 1 m test plan's bed grown by 10 cm all round (its turns keep 5 cm), with the plan
#: shifted by 10 cm to match, and a void beyond its second row
OUTLINE = [[0.0, 0.0], [2.2, 0.0], [2.2, 1.6], [0.0, 1.6], [0.0, 0.0]]
SHIFT_M = 0.1


def plan(doc_edit=None):
    """The two-row test plan moved by SHIFT_M on both axes (for the grown bed)."""
    doc = two_row_plan().to_json()
    doc["bed"] = {"length_m": 2.2, "width_m": 1.2}
    doc["start"]["x_m"] += SHIFT_M
    doc["start"]["y_m"] += SHIFT_M
    for m in doc["motions"]:
        for key in ("from_m", "to_m", "at_m"):
            if key in m:
                m[key] = [m[key][0] + SHIFT_M, m[key][1] + SHIFT_M]
    if doc_edit is not None:
        doc_edit(doc)
    return plan_from_json(doc)


def bed_doc(void: list[list[float]] | None = None) -> dict:
    void = void or [[0.9, 1.25], [1.3, 1.25], [1.3, 1.45], [0.9, 1.45], [0.9, 1.25]]
    return {"schema": "raptor.bed/1", "units": "m", "name": "test-void",
            "outline": {"type": "Polygon", "coordinates": [OUTLINE]},
            "features": [{"type": "Feature", "properties": {"kind": "void", "name": "duct"},
                          "geometry": {"type": "Polygon", "coordinates": [void]}}]}


def write_bed(tmp_path: Path, doc: dict | None = None) -> Path:
    path = tmp_path / "ceiling.json"
    path.write_text(json.dumps(doc or bed_doc()))
    return path


def bench_on_bed(tmp_path: Path, bed_path: Path) -> Bench:
    b = Bench(tmp_path, true_yaw=0.0, start_xy=(0.3 + SHIFT_M, 0.3 + SHIFT_M))
    b.cfg = make_config(tmp_path, tmp_path / "dev", {"mission": {
        "bed_file": str(bed_path), "bed_length_m": 2.2, "bed_width_m": 1.6}})
    b.core = ControlCore(b.cfg, Journal(tmp_path / "journal.json", fsync=False), plan=plan())
    tick = b.core.tick

    def keep(*args, **kwargs):
        b.last = tick(*args, **kwargs)
        return b.last

    b.core.tick = keep
    return b


def test_without_a_bed_file_the_bed_is_the_configured_rectangle(tmp_path):
    cfg = make_config(tmp_path, tmp_path / "dev")
    assert cfg.mission.bed_file == ""
    assert cfg.bed.hash == rectangle(cfg.mission.bed_length_m, cfg.mission.bed_width_m).hash
    core = ControlCore(cfg, Journal(tmp_path / "j.json", fsync=False))
    assert not core.ceiling.exact(two_row_plan())   # an old plan: checked as before


def test_the_bed_file_is_parsed_at_config_time_and_a_bad_one_names_the_key(tmp_path):
    cfg = make_config(tmp_path, tmp_path / "dev", {"mission": {"bed_file": "b3-l-shape"}})
    assert cfg.bed.name == "b3-l-shape"
    bad = bed_doc()
    bad["features"][0]["properties"]["kind"] = "trapdoor"
    path = write_bed(tmp_path, bad)
    with pytest.raises(ConfigError) as err:
        make_config(tmp_path, tmp_path / "dev", {"mission": {"bed_file": str(path)}})
    text = str(err.value)
    assert "mission.bed_file" in text and "unknown kind 'trapdoor'" in text
    assert "\n" not in text
    with pytest.raises(ConfigError, match=r"mission\.bed_file: .*no such file"):
        make_config(tmp_path, tmp_path / "dev", {"mission": {"bed_file": "no-such-bed"}})


def test_a_plan_for_another_bed_or_over_a_void_is_refused_at_upload(tmp_path):
    b = bench_on_bed(tmp_path, write_bed(tmp_path))
    b.run(0.3)
    other = dataclasses.replace(plan(), bed_ref=BedRef.of(rectangle(2.2, 1.2)))
    with pytest.raises(CommandError) as err:
        b.command("plan", {"plan": other.to_json()})
    assert err.value.code is ErrorCode.BAD_REQUEST
    text = str(err.value)
    assert "made for bed '2.2x1.2'" in text and "not for bed 'test-void'" in text
    # the connector between the rows (x = 1.8) crosses a void put on it
    over = bed_doc([[1.7, 0.55], [1.9, 0.55], [1.9, 0.65], [1.7, 0.65], [1.7, 0.55]])
    (tmp_path / "b2").mkdir()
    b2 = bench_on_bed(tmp_path / "b2", write_bed(tmp_path / "b2", over))
    with pytest.raises(CommandError, match=r"does not fit bed 'test-void'.*void"):
        b2.command("plan", {"plan": plan().to_json()})
    # the plan keeps clear of the void: accepted, and started
    reply = b.command("start", {"plan": plan().to_json()})
    assert reply["state"] in ("row", "aligning")


def test_the_geofence_faults_before_the_body_reaches_the_outline(tmp_path):
    """The bookkeeping robot does not obey: it drives on straight past the end of row 0, toward
    the outline at x = 2.2. The guard refuses the first command whose stopping sweep would come
    within 1 cm of it and faults the mission with the reason (published as a transition; the
    journal's entry records the fault at the cursor); the motors are cut that tick and the
    body's front never reaches the wall."""
    b = bench_on_bed(tmp_path, write_bed(tmp_path))
    b.run(0.3)
    b.command("start", {})
    b.moving = True
    entries, events = [], []
    for _ in range(round(12.0 / 0.02)):
        b.tick()
        out = b.last
        if out.journal is not None:
            entries.append(out.journal)
        events += out.events
        if b.core.mission.state is State.FAULT:
            break
    m = b.core.mission
    assert m.state is State.FAULT, m.state
    assert m.reason.startswith("geofence: the commanded motion at (")
    assert "outline" in m.reason and "stopped" in m.reason
    assert out.cut
    x_front = b.core.estimate.x_m + 0.195
    assert x_front < 2.2 - 0.01
    assert entries[-1].state is State.FAULT
    assert events[-1].transition.state is State.FAULT


def test_state_publishes_the_cell_only_for_a_plan_with_cells(tmp_path):
    b = Bench(tmp_path, true_yaw=0.0)
    b.run(0.3)
    b.command("start", {})
    s = state_dict(b.core, b.t)
    assert "cell" not in s and "n_cells" not in s
    doc = two_row_plan().to_json()
    for i, m in enumerate(doc["motions"]):
        m["cell"] = 0 if i < 2 else 1
    b.command("stop", {})
    b.run(0.5)
    b.command("start", {"plan": plan_from_json(doc).to_json()})
    s = state_dict(b.core, b.t)
    assert s["cell"] == 0 and s["n_cells"] == 2 and s["cells_completed"] == []
    assert ", cell 0 (2 cells)" in b.core.status_text()
    assert "cell 0/2" in render_status("r1", s)              # `raptor ctl status`
    assert math.isfinite(s["t_s"])


def test_a_restart_does_not_resume_into_an_approach_over_the_void(tmp_path):
    """The journal says: resume at motion 2 (the connector). The robot was put down at (1.0,
    1.05): turning there to face the connector would sweep its corners over the void — the
    automatic resume is refused with the guard's reason and nothing moves."""
    from raptor.mission.journal import JournalEntry
    from raptor.plan import plan_hash

    b = bench_on_bed(tmp_path, write_bed(tmp_path))
    b.core.journal.write(JournalEntry(plan_hash(plan()), State.PAUSED, 2, (0,), 2, None, 0.0,
                                      1.0))
    b.start_xy = (1.0, 1.05)
    b.run(0.5)
    m = b.core.mission
    assert m.state is State.FAULT
    assert m.reason.startswith("not started: geofence: the approach to motion 2")
    assert "feature 0 (void) 'duct'" in m.reason
    assert b.last.cut


def test_an_upload_carrying_its_bed_is_parsed_and_checked_once_in_the_worker(tmp_path):
    """A plan that carries its bed (``bed_file``) parses that bed too: the shell's worker
    thread parses and checks it (``prepare_upload``), the command takes that very plan."""
    b = bench_on_bed(tmp_path, write_bed(tmp_path))
    doc = dataclasses.replace(plan(), bed_width_m=1.6, bed_ref=BedRef.of(b.cfg.bed)).to_json()
    assert "bed_file" in doc
    ceiling = b.core.ceiling
    ceiling.prepare_upload(doc)
    parsed = ceiling.parse(doc)
    assert parsed.bed_ref.hash == b.cfg.bed.hash and ceiling.exact(parsed)
    assert ceiling.parse(doc) is not parsed            # handed over once, then parsed anew
    ceiling.prepare_upload({"schema": "nonsense"})     # left to the command's own error
    b.run(0.3)
    with pytest.raises(CommandError, match="schema"):
        b.command("plan", {"plan": {"schema": "nonsense"}})
    assert b.command("plan", {"plan": doc})["n_rows"] == 2


def test_set_pose_takes_the_bed_files_bounds(tmp_path):
    """The bed file's bounding box, not the (smaller) rectangle keys left in the config."""
    b = bench_on_bed(tmp_path, write_bed(tmp_path))
    b.cfg = make_config(tmp_path, tmp_path / "dev", {"mission": {
        "bed_file": str(tmp_path / "ceiling.json"), "bed_length_m": 2.0, "bed_width_m": 1.0}})
    b.core = ControlCore(b.cfg, Journal(tmp_path / "journal.json", fsync=False), plan=plan())
    b.start_xy = (2.1, 0.4)
    b.run(0.3)
    with pytest.raises(CommandError, match=r"\(2.3, 0.4\) m is outside the 2.2 x 1.6 m bed"):
        b.command("set-pose", {"x_m": 2.3, "y_m": 0.4, "yaw_rad": 0.0})
    assert b.command("set-pose", {"x_m": 2.1, "y_m": 0.4, "yaw_rad": 0.0})["state"] == "idle"


def test_a_rectangle_robot_takes_a_plan_for_the_equivalent_bed_file(tmp_path):
    """``--bed LxB`` is the rectangle's bed file: a robot configured with the rectangle (no
    ``bed_file``) holds a plan made for any file of that rectangle — whatever its name — to the
    exact geofence, and refuses a plan made for another rectangle."""
    b = Bench(tmp_path, true_yaw=0.0, start_xy=(0.3 + SHIFT_M, 0.3 + SHIFT_M))
    b.cfg = make_config(tmp_path, tmp_path / "dev", {"mission": {
        "bed_length_m": 2.2, "bed_width_m": 1.6}})
    b.core = ControlCore(b.cfg, Journal(tmp_path / "journal.json", fsync=False))
    room = rectangle(2.2, 1.6).to_json()
    room["name"] = "my-room"
    renamed = BedRef.of(bed_from_json(room, "my-room"))
    ours = dataclasses.replace(plan(lambda d: d["bed"].update(width_m=1.6)), bed_ref=renamed)
    assert b.core.ceiling.exact(ours)
    b.command("plan", {"plan": ours.to_json()})            # accepted: no CommandError
    other = dataclasses.replace(plan(lambda d: d["bed"].update(width_m=1.7)),
                                bed_ref=BedRef.of(rectangle(2.2, 1.7)))
    with pytest.raises(CommandError, match=r"made for bed '2\.2x1\.7'"):
        b.command("plan", {"plan": other.to_json()})
