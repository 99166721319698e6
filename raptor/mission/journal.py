"""The mission journal: progress written atomically so a restart resumes honestly.

One small JSON file (schema ``raptor.journal/1``): the plan's hash (:func:`raptor.plan.plan_hash`),
the motion after the last completed row (``resume_index``: where a restarted mission continues),
the rows completed, the pose estimate when it was written (a restarted runtime takes its heading
from it — a beacon fix gives no heading — when the first fix finds the robot where it was), and —
for people and telemetry — the current motion, row and distance driven along it. Writes go to a
temporary file in the same directory, are fsynced, and replace the journal with ``os.replace``
(then the directory is fsynced), so after ``kill -9`` or a power cut the journal is the old one
or the new one, never a torn mix.

Plans with cells add the cursor's cell bookkeeping — ``cell`` (the current motion's),
``n_cells``, ``cells_completed``, ``resume_cell`` and ``next_row`` — written only when the plan
has cells, so the journal of a plan without cells is byte for byte what it was. Both ways
readable: an older runtime ignores the extra keys, and a journal without them reads as a plan
without cells.

:meth:`Journal.load` returns nothing for another plan (the journal is discarded: a plan that
changed must start from its beginning) and reports a corrupt journal instead of trusting it.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from raptor.mission.machine import Progress, State

SCHEMA = "raptor.journal/1"
log = logging.getLogger("raptor.mission.journal")


@dataclass(frozen=True)
class JournalEntry:
    plan_id: str
    state: State
    resume_index: int
    rows_completed: tuple[int, ...]
    motion_index: int
    row: int | None
    distance_along_row_m: float
    t_s: float
    pose: tuple[float, float, float] | None = None  # (x_m, y_m, yaw_rad) when written
    cell: int | None = None
    n_cells: int = 0
    cells_completed: tuple[int, ...] = ()
    resume_cell: int | None = None
    next_row: int | None = None

    @property
    def complete(self) -> bool:
        return self.state is State.DONE

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "schema": SCHEMA, "plan_id": self.plan_id, "state": self.state.value,
            "resume_index": self.resume_index, "rows_completed": list(self.rows_completed),
            "motion_index": self.motion_index, "row": self.row,
            "distance_along_row_m": self.distance_along_row_m, "t_s": self.t_s,
            "pose": None if self.pose is None else list(self.pose)}
        if self.n_cells:
            doc.update({"cell": self.cell, "n_cells": self.n_cells,
                        "cells_completed": list(self.cells_completed),
                        "resume_cell": self.resume_cell, "next_row": self.next_row})
        return doc

    @classmethod
    def from_progress(cls, progress: Progress, t_s: float,
                      pose: tuple[float, float, float] | None = None) -> JournalEntry:
        assert progress.plan_id is not None
        return cls(progress.plan_id, progress.state, progress.resume_index,
                   progress.rows_completed, progress.motion_index, progress.row,
                   progress.distance_along_row_m, t_s, pose, progress.cell, progress.n_cells,
                   progress.cells_completed, progress.resume_cell, progress.next_row)


class JournalCorrupt(ValueError):
    """The journal file exists but cannot be trusted."""


def _pose(value: Any) -> tuple[float, float, float]:
    x, y, yaw = (float(v) for v in value)
    return x, y, yaw


def _opt_int(value: Any) -> int | None:
    return None if value is None else int(value)


def _parse(doc: Any) -> JournalEntry:
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise JournalCorrupt(f"schema is not {SCHEMA!r}")
    try:
        entry = JournalEntry(
            plan_id=str(doc["plan_id"]), state=State(doc["state"]),
            resume_index=int(doc["resume_index"]),
            rows_completed=tuple(int(r) for r in doc["rows_completed"]),
            motion_index=int(doc["motion_index"]),
            row=None if doc["row"] is None else int(doc["row"]),
            distance_along_row_m=float(doc["distance_along_row_m"]), t_s=float(doc["t_s"]),
            pose=None if doc.get("pose") is None else _pose(doc["pose"]),
            cell=_opt_int(doc.get("cell")), n_cells=int(doc.get("n_cells", 0)),
            cells_completed=tuple(int(c) for c in doc.get("cells_completed", ())),
            resume_cell=_opt_int(doc.get("resume_cell")),
            next_row=_opt_int(doc.get("next_row")))
    except (KeyError, TypeError, ValueError) as exc:
        raise JournalCorrupt(f"bad field: {exc}") from exc
    if entry.resume_index < 0:
        raise JournalCorrupt("resume_index is negative")
    return entry


class Journal:
    """The journal file at ``path``; ``fsync=False`` only for tests on tmpfs."""

    def __init__(self, path: str | os.PathLike[str], *, fsync: bool = True) -> None:
        self.path = Path(path)
        self.fsync = fsync
        self.writes = 0
        self.last: JournalEntry | None = None

    def write(self, entry: JournalEntry) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        data = json.dumps(entry.to_json(), separators=(",", ":")).encode()
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.write(fd, data)
            if self.fsync:
                os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)
        if self.fsync:
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        self.writes += 1
        self.last = entry

    def read(self) -> JournalEntry | None:
        """The entry on disk, ``None`` if there is none; JournalCorrupt if unreadable."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None
        try:
            return _parse(json.loads(text))
        except json.JSONDecodeError as exc:
            raise JournalCorrupt(f"not JSON: {exc}") from exc

    def load(self, plan_id: str) -> JournalEntry | None:
        """The entry to resume ``plan_id`` from, or ``None`` (no journal, another plan — which
        discards it — a completed run, or a corrupt file, which is logged and discarded)."""
        try:
            entry = self.read()
        except JournalCorrupt as exc:
            log.warning("journal %s is corrupt (%s): discarded", self.path, exc)
            self.discard()
            return None
        if entry is None:
            return None
        if entry.plan_id != plan_id:
            log.info("journal %s is for plan %s, not %s: discarded", self.path,
                     entry.plan_id, plan_id)
            self.discard()
            return None
        return None if entry.complete else entry

    def discard(self) -> None:
        self.path.unlink(missing_ok=True)
        self.last = None
