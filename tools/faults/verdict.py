"""What a user cares about after a mission with a fault, measured from what the run left.

Every scenario ends with the same checks, each a named pass/fail with the figure behind it:

* **crash** — the runtime exited 0 on SIGTERM (a clean stop), its log holds no traceback and no
  ``CRITICAL``, and the simulator did not fail;
* **motors** — the simulated controllers' wheels never turned for longer than a braking grace
  while the runtime said it was in a state that must not move (paused, fault, estop, idle,
  done), and were at rest with zero set-points after the runtime stopped;
* **pose** — the fused pose in the capture (``/pose``) against the simulator's ground truth
  (``truth.jsonl``), max and RMS, within the scenario's bound;
* **capture** — every capture file reads back (:func:`raptor.capture.reader.read_capture`) with
  the three ports and the decoded channels, problems only where the scenario allows them (a
  ``kill -9`` leaves a torn tail);
* **journal** — the mission journal reads back, belongs to the plan, and its state agrees with
  the mission's last state.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from raptor.capture.reader import Capture, CaptureError, read_capture
from raptor.mission.journal import Journal
from raptor.plan import plan_hash
from raptor.sim import report as rep
from tools.faults.bed import Bed


@dataclass
class Check:
    name: str
    ok: bool
    detail: str = ""


@dataclass
class Result:
    """One row of the campaign's table."""

    id: str
    group: str
    fault: str
    outcome: str = ""
    figure: str = ""
    checks: list[Check] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    error: str = ""

    @property
    def passed(self) -> bool:
        return not self.error and all(c.ok for c in self.checks)

    def check(self, name: str, ok: bool, detail: str = "") -> bool:
        self.checks.append(Check(name, bool(ok), detail))
        return bool(ok)

    def failures(self) -> list[str]:
        out = [f"{c.name}: {c.detail}" for c in self.checks if not c.ok]
        if self.error:
            out.insert(0, self.error)
        return out

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "group": self.group, "fault": self.fault,
                "outcome": self.outcome, "figure": self.figure, "passed": self.passed,
                "error": self.error, "wall_s": round(self.wall_s, 2),
                "checks": [{"name": c.name, "ok": c.ok, "detail": c.detail}
                           for c in self.checks],
                "metrics": self.metrics}


_TRACE = re.compile(r"^Traceback|^CRITICAL|\bCRITICAL\b", re.M)


def load_capture(bed: Bed) -> tuple[Capture | None, str]:
    try:
        return read_capture(bed.capture_dir), ""
    except CaptureError as exc:
        return None, str(exc)


def pose_errors(bed: Bed, capture: Capture | None,
                window: tuple[float, float] | None = None) -> np.ndarray:
    if capture is None or not bed.world.truth_path or not bed.world.truth_path.exists():
        return np.zeros(0)
    truth = rep.load_truth(bed.world.truth_path)
    fused = rep.fused_from_capture(capture)
    if window is not None:
        fused = fused.between(*window)
    return rep.position_errors(fused, truth)


def standard_checks(res: Result, bed: Bed, *, pose_bound_m: float = 0.10,
                    allow_capture_problems: bool = False, expect_clean_exit: bool = True,
                    motor_grace_s: float = 1.0, expect_journal: bool = True) -> Capture | None:
    """The checks every mission scenario ends with; adds figures to ``res.metrics``."""
    logs = "".join(r.log_text() for r in bed.runs)
    crashed = bool(_TRACE.search(logs))
    last = bed.runtime
    code_ok = last.code == 0 if expect_clean_exit else True
    res.check("crash", not crashed and code_ok and bed.world_error is None,
              "; ".join(filter(None, [
                  "traceback/CRITICAL in the runtime log" if crashed else "",
                  f"exit code {last.code} after SIGTERM" if not code_ok else "",
                  f"simulator failed: {bed.world_error!r}" if bed.world_error else ""])))
    moving = bed.moving_while_at_rest_state(motor_grace_s)
    final = bed.final_sample
    res.metrics["moving_while_stopped_s"] = round(moving, 3)
    res.check("motors", moving == 0.0 and final.commanded_zero
              and final.wheel_max_m_s < 0.003,
              f"wheels turned {moving:.2f} s in a stopped state" if moving else
              f"after exit: set-points zero {final.commanded_zero}, wheels "
              f"{final.wheel_max_m_s:.3f} m/s")
    capture, err = load_capture(bed)
    if capture is None:
        res.check("capture", False, err)
    else:
        topics = {j.topic for j in capture.json}
        missing = {"/tick", "/pose", "/mission/state"} - topics
        ports = {"roboclaw_front", "roboclaw_back", "hedgehog"} - set(capture.ports)
        problems = [str(p) for p in capture.problems]
        res.metrics["capture_files"] = len(capture.files)
        res.metrics["capture_problems"] = len(problems)
        res.metrics["overruns"] = sum(1 for j in capture.json
                                      if j.topic == "/tick" and j.obj.get("overrun"))
        res.metrics["ticks"] = sum(1 for j in capture.json if j.topic == "/tick")
        ok = not missing and not ports and (allow_capture_problems or not problems)
        res.check("capture", ok, "; ".join(filter(None, [
            f"missing channels {sorted(missing)}" if missing else "",
            f"missing ports {sorted(ports)}" if ports else "",
            f"problems: {problems[:2]}" if problems and not allow_capture_problems else ""])))
    errors = pose_errors(bed, capture)
    if len(errors):
        res.metrics["pose_max_m"] = round(float(errors.max()), 4)
        res.metrics["pose_rms_m"] = round(float(np.sqrt(np.mean(errors ** 2))), 4)
    max_err = res.metrics.get("pose_max_m", math.inf)
    res.check("pose", max_err <= pose_bound_m,
              f"max error {max_err:.3f} m > {pose_bound_m} m" if len(errors)
              else "no fused poses to compare")
    if expect_journal:
        try:
            entry = Journal(bed.state_dir / "journal.json").read()
        except ValueError as exc:
            res.check("journal", False, f"unreadable: {exc}")
        else:
            pid = plan_hash(bed.plan)
            ok = entry is not None and entry.plan_id == pid
            detail = "missing" if entry is None else (
                f"plan {entry.plan_id} != {pid}" if entry.plan_id != pid else "")
            res.metrics["journal_state"] = entry.state if entry else None
            res.metrics["rows_completed"] = list(entry.rows_completed) if entry else None
            if ok and bed.state == "done":
                rows = list(range(bed.spec.n_rows))
                ok = entry.state == "done" and list(entry.rows_completed) == rows
                detail = f"journal {entry.state} rows {list(entry.rows_completed)}, want {rows}"
            res.check("journal", ok, detail)
    res.metrics["watchdog_pings"] = bed.watchdog_pings
    collisions = res.metrics["collisions"] = bed.world.plant.collisions
    res.check("walls", collisions == 0, f"the body hit the bed's walls {collisions} times")
    return capture

