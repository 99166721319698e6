"""The mission state machine: executes a plan's motions from the pose estimate and commands.

Pure and synchronous: ``step(t_s, pose)`` once per control tick returns the body command;
commands (``start``, ``pause``, ``resume``, ``stop``, ``estop``), faults and holds change the
state between ticks. Every change of state is a :class:`Transition` with its reason, logged and
handed to ``on_transition`` (the runtime turns it into STATUS=, a published state and a journal
write).

States: ``idle`` (no mission), ``aligning`` (getting onto the next motion: face its start
point, drive there if it is farther than the position tolerance — not counted as coverage —
then face its heading), ``row`` / ``transition`` (following a straight segment with or without
a row number), ``turning`` (rotating in place), ``paused`` (holding still; by an operator, or by
a *hold*), ``stopping`` (coming to rest, then ``idle``), ``backing`` (:meth:`back_off`: a
blocked robot's bounded move back), ``done``, ``fault`` and ``estop`` (motors cut, latched
until ``stop``).

Holds are named conditions that make moving unsafe for now (estimator lost, beacon gone, a
controller not answering). While any is active an active mission is paused with the hold as the
reason; when all clear it resumes by itself if ``auto_resume``, otherwise it waits for an
operator's ``resume``.

Multi-cell plans (motions carrying ``cell``, :class:`raptor.plan.MotionRole`) run in the plan's
order like any other: rows and transitions as ``row`` / ``transition``, connectors as
``transition``, scans and turns as ``turning``. Progress names the current cell, the cells whose
motions all lie behind the resume cursor (``cells_completed``) and where the cursor points
(``resume_cell``, ``next_row``). In a plan with cells the cursor advances past every motion
completed after the last completed row — scans, transitions, connectors — until a row ends
short (then it stays at that row, which a resume drives again), so a restart goes on from the
exact motion, never back across a connector. A plan without cells keeps today's cursor: the
motion after the last completed row.

:meth:`MissionMachine.pause_after` asks the machine to pause (as an operator would: no
automatic resume) once a given motion is complete — the battery policy's "end this row, stop at
a safe pose and wait"; ``resume`` then goes on with the next motion.

:meth:`MissionMachine.back_off` is the reverse primitive of a blocked robot
(:mod:`raptor.mission.blocked`): zero speed until the robot is at rest (at most
:data:`BACKOFF_SETTLE_S`), then straight back, opposite to the way it pushed, at a bounded speed
until it is ``distance_m`` (at most :data:`BACKOFF_MAX_M`) from where it stopped or the time for
twice that ran out; then paused as by an operator, with the reason given. The caller checked
the way back against the geofence. A hold during it pauses it; ``stop`` ends it.

Coverage is honest: a row's progress grows only with the distance the estimate moved along it
while the machine was driving that row, each tick capped by what the speed limit allows, so a
jump of the estimate or a resume further along counts nothing. A row is *completed* only when
that driven distance reaches its length (within the position tolerance).
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

from raptor.config import ControlConfig, LimitsConfig
from raptor.errors import RaptorError
from raptor.mission.blocked import BACKOFF_MAX_M
from raptor.mission.controller import (
    ARRIVE_M,
    STILL,
    Command,
    LineError,
    follow_line,
    heading_error,
    line_error,
    turn_in_place,
)
from raptor.plan import Plan, Rotate, Straight, plan_hash

log = logging.getLogger("raptor.mission")


class State(enum.StrEnum):
    IDLE = "idle"
    ALIGNING = "aligning"
    ROW = "row"
    TURNING = "turning"
    TRANSITION = "transition"
    PAUSED = "paused"
    DONE = "done"
    STOPPING = "stopping"
    BACKING = "backing"
    FAULT = "fault"
    ESTOP = "estop"


ACTIVE = frozenset({State.ALIGNING, State.ROW, State.TURNING, State.TRANSITION})
#: states in which the motors are cut (not merely commanded to zero speed)
CUT = frozenset({State.FAULT, State.ESTOP})
#: states in which nothing is commanded to move
AT_REST = frozenset({State.IDLE, State.PAUSED, State.DONE, State.FAULT, State.ESTOP})

_REST_SPEED_M_S = 0.01
_REST_OMEGA_RAD_S = 0.05
#: the reverse primitive's bounds (see the module docstring)
BACKOFF_SETTLE_S = 0.3


class MissionStateError(RaptorError):
    """A command that the current state does not allow."""


class Pose(Protocol):
    """What the mission reads of an estimate (read-only: an estimate is a frozen record)."""

    @property
    def x_m(self) -> float: ...

    @property
    def y_m(self) -> float: ...

    @property
    def yaw_rad(self) -> float: ...

    @property
    def v_m_s(self) -> float: ...

    @property
    def omega_rad_s(self) -> float: ...


@dataclass(frozen=True)
class Transition:
    t_s: float
    previous: State
    state: State
    reason: str


@dataclass(frozen=True)
class Progress:
    """What the journal records and the state topic publishes."""

    plan_id: str | None
    state: State
    reason: str
    motion_index: int
    n_motions: int
    row: int | None
    n_rows: int
    distance_along_row_m: float
    rows_completed: tuple[int, ...]
    resume_index: int  # where a restart resumes (see the module docstring)
    cell: int | None = None          # the current motion's cell (None: a plan without cells)
    n_cells: int = 0                 # distinct cells of the plan (0: a plan without cells)
    cells_completed: tuple[int, ...] = ()
    resume_cell: int | None = None   # the cell of the motion at resume_index
    next_row: int | None = None      # the first row at or after resume_index


@dataclass(frozen=True)
class _Backoff:
    t0_s: float
    distance_m: float
    v_m_s: float
    deadline_s: float
    then: str
    start: tuple[float, float] | None = None


class _Phase(enum.Enum):
    FACE_POINT = "face-point"
    DRIVE = "drive"
    FACE_HEADING = "face-heading"


class MissionMachine:
    """See the module docstring. ``step`` must be called with non-decreasing ``t_s``."""

    def __init__(self, control: ControlConfig, limits: LimitsConfig, *, auto_resume: bool = True,
                 on_transition: Callable[[Transition], None] | None = None) -> None:
        self.control, self.limits = control, limits
        self.auto_resume = auto_resume
        self.on_transition = on_transition
        self.state = State.IDLE
        self.reason = "started"
        self.plan: Plan | None = None
        self.plan_id: str | None = None
        self.motion_index = 0
        self.rows_completed: list[int] = []
        self.resume_index = 0
        self.holds: dict[str, str] = {}
        self.transitions: list[Transition] = []
        self._paused_by_operator = False
        self._paused_from = State.IDLE
        self._driven_m = 0.0
        self._last_along_m: float | None = None
        self._last_t_s: float | None = None
        self._target: tuple[float, float] = (0.0, 0.0)
        self._target_heading: float | None = None
        self._phase = _Phase.FACE_POINT
        self._drive_from: tuple[float, float] = (0.0, 0.0)
        self._pose: Pose | None = None
        self._cells: _CellIndex | None = None
        self._short_row = False
        self._pause_after: tuple[int, str] | None = None
        self._backoff: _Backoff | None = None
        #: the current Rotate's planned direction, computed once per motion (plan, index, dir)
        self._turn_direction: tuple[Plan, int, int] | None = None

    # ---- commands -------------------------------------------------------------------------

    def start(self, plan: Plan, t_s: float, *, resume_index: int = 0,
              rows_completed: tuple[int, ...] = ()) -> None:
        if self.state not in (State.IDLE, State.DONE):
            raise MissionStateError(f"cannot start in state {self.state.value} "
                                    "(stop first)")
        if not 0 <= resume_index <= len(plan.motions):
            raise MissionStateError(f"resume index {resume_index} outside the plan")
        self.plan, self.plan_id = plan, plan_hash(plan)
        self.motion_index = self.resume_index = resume_index
        self.rows_completed = list(rows_completed)
        self._cells = _CellIndex.of(plan)
        self._short_row = False
        self._pause_after = None
        reason = "start" if resume_index == 0 else f"start, resuming at motion {resume_index}"
        self._enter_motion(t_s, reason)

    def pause(self, t_s: float, reason: str = "operator pause") -> None:
        if self.state is State.PAUSED:
            self._paused_by_operator = True
            self.reason = reason
            return
        if self.state not in ACTIVE:
            raise MissionStateError(f"cannot pause in state {self.state.value}")
        self._paused_by_operator = True
        self._pause(t_s, reason)

    def resume(self, t_s: float) -> None:
        if self.state is not State.PAUSED:
            raise MissionStateError(f"cannot resume in state {self.state.value}")
        if self.holds:
            raise MissionStateError("cannot resume while held: " + "; ".join(self.holds.values()))
        self._paused_by_operator = False
        self._continue(t_s, "operator resume")

    def pause_after(self, motion_index: int, reason: str) -> None:
        """Pause, as an operator's pause (no automatic resume), as soon as motion
        ``motion_index`` is complete; a later call replaces an earlier one."""
        if self.plan is None or not 0 <= motion_index < len(self.plan.motions):
            raise MissionStateError(f"pause_after: motion {motion_index} outside the plan")
        if motion_index < self.motion_index:
            raise MissionStateError(f"pause_after: motion {motion_index} is already behind "
                                    f"the current motion {self.motion_index}")
        self._pause_after = (motion_index, reason)

    @property
    def pause_requested(self) -> tuple[int, str] | None:
        """The pending :meth:`pause_after` (motion index, reason), if any."""
        return self._pause_after

    def back_off(self, t_s: float, distance_m: float, speed_m_s: float, direction: int,
                 reason: str, then: str) -> None:
        """The reverse primitive (see the module docstring): ``direction`` is the way the
        robot pushed (+1 forward, −1 backward; 0: it was turning — only the stop); ``then``
        the reason of the pause that follows."""
        if self.state not in ACTIVE:
            raise MissionStateError(f"cannot back off in state {self.state.value}")
        if not 0 <= distance_m <= BACKOFF_MAX_M or speed_m_s <= 0:
            raise MissionStateError(f"back_off: distance {distance_m} m outside [0, "
                                    f"{BACKOFF_MAX_M}] or speed {speed_m_s} m/s not > 0")
        speed = min(speed_m_s, self.limits.max_speed_m_s)
        dist = distance_m if direction else 0.0
        self._paused_from = self.state
        self._backoff = _Backoff(t_s, dist, -math.copysign(speed, direction or 1),
                                 t_s + BACKOFF_SETTLE_S + 2 * dist / speed, then)
        self._go(t_s, State.BACKING, reason)

    def replan(self, plan: Plan, t_s: float, reason: str) -> None:
        """Carry on, from a pause, with ``plan`` instead of the current one (a replan around
        what the robot found): from its first motion, the rows completed so far kept (a
        replanned plan keeps the rows' numbers), no pending :meth:`pause_after`."""
        if self.state is not State.PAUSED:
            raise MissionStateError(f"cannot replan in state {self.state.value}")
        if self.holds:
            raise MissionStateError("cannot replan while held: " + "; ".join(self.holds.values()))
        self.plan, self.plan_id = plan, plan_hash(plan)
        self.motion_index = self.resume_index = 0
        self._cells = _CellIndex.of(plan)
        self._short_row = False
        self._pause_after = None
        self._paused_by_operator = False
        self._backoff = None
        self._enter_motion(t_s, reason)

    def stop(self, t_s: float, reason: str = "operator stop") -> None:
        if self.state in ACTIVE or self.state in (State.PAUSED, State.BACKING):
            self._go(t_s, State.STOPPING, reason)
        elif self.state in CUT:
            self._go(t_s, State.IDLE, f"{reason}: latch released")

    def estop(self, t_s: float, reason: str = "operator e-stop") -> None:
        if self.state is not State.ESTOP:
            self._go(t_s, State.ESTOP, reason)

    def fault(self, t_s: float, reason: str) -> None:
        if self.state not in CUT:
            self._go(t_s, State.FAULT, reason)

    def set_hold(self, name: str, reason: str | None, t_s: float) -> None:
        """Raise (``reason``) or clear (``None``) the hold ``name``; see the module docstring."""
        if reason is None:
            if self.holds.pop(name, None) is None:
                return
            if (not self.holds and self.state is State.PAUSED and not self._paused_by_operator
                    and self.auto_resume):
                self._continue(t_s, f"resumed: {name} cleared")
            return
        if name in self.holds:
            return
        self.holds[name] = reason
        if self.state in ACTIVE or self.state is State.BACKING:
            self._pause(t_s, reason)

    # ---- the tick -------------------------------------------------------------------------

    def step(self, t_s: float, pose: Pose) -> Command:
        """The body command for this tick."""
        dt = 0.0 if self._last_t_s is None else max(t_s - self._last_t_s, 0.0)
        self._last_t_s = t_s
        self._pose = pose
        if (self.state in ACTIVE or self.state is State.BACKING) and self.holds:
            self._pause(t_s, next(iter(self.holds.values())))
        if self.state is State.BACKING:
            return self._step_backing(t_s, pose)
        if (self.state in (State.PAUSED, State.STOPPING) and self._last_along_m is not None
                and isinstance(motion := self._motion(), Straight)):
            self._track(motion, pose, dt)  # still rolling along the row while coming to rest
        if self.state is State.ALIGNING:
            return self._step_aligning(t_s, pose)
        if self.state in (State.ROW, State.TRANSITION):
            return self._step_straight(t_s, pose, dt)
        if self.state is State.TURNING:
            motion = self._motion()
            assert isinstance(motion, Rotate)
            cmd = turn_in_place(pose.yaw_rad, motion.heading_rad, self.control, self.limits,
                                self._planned_turn_direction())
            if cmd == STILL:
                self._next_motion(t_s, "turn complete")
            return cmd
        if (self.state is State.STOPPING and abs(pose.v_m_s) < _REST_SPEED_M_S
                and abs(pose.omega_rad_s) < _REST_OMEGA_RAD_S):
            self._go(t_s, State.IDLE, "at rest")
        return STILL

    @property
    def motors_cut(self) -> bool:
        return self.state in CUT

    def row_progress(self) -> tuple[int | None, float]:
        """The row under way (None: not on a row) and the distance driven along it, as
        :meth:`progress` gives them, without building the rest (asked every tick)."""
        motion = self._motion() if self.plan is not None else None
        row = motion.row if isinstance(motion, Straight) and self.state in (
            State.ROW, State.PAUSED, State.ALIGNING, State.STOPPING) else None
        return row, round(self._driven_m, 4) if row is not None else 0.0

    def progress(self) -> Progress:
        motion = self._motion() if self.plan is not None else None
        row, along_m = self.row_progress()
        cells = self._cells
        return Progress(
            plan_id=self.plan_id, state=self.state, reason=self.reason,
            motion_index=self.motion_index,
            n_motions=len(self.plan.motions) if self.plan else 0,
            row=row, n_rows=self.plan.n_rows if self.plan else 0,
            distance_along_row_m=along_m,
            rows_completed=tuple(self.rows_completed), resume_index=self.resume_index,
            cell=None if motion is None else motion.cell,
            n_cells=0 if cells is None else cells.n_cells,
            cells_completed=() if cells is None else cells.completed(self.resume_index),
            resume_cell=None if cells is None else cells.cell_at(self.resume_index),
            next_row=None if cells is None else cells.next_row(self.resume_index),
        )

    # ---- internals ------------------------------------------------------------------------

    def _go(self, t_s: float, state: State, reason: str) -> None:
        tr = Transition(t_s, self.state, state, reason)
        self.state, self.reason = state, reason
        self.transitions.append(tr)
        log.info("mission %s -> %s: %s", tr.previous.value, tr.state.value, reason)
        if self.on_transition is not None:
            self.on_transition(tr)

    def _planned_turn_direction(self) -> int:
        """The way the current ``Rotate`` turns in the plan: the shorter way from the heading
        the plan had before it (the start's, a straight's direction, an earlier rotate's) —
        as the planner swept the camera (:func:`raptor.footprint.sweep.plan_moves`). Worked
        out once per motion, not every tick of the turn."""
        assert self.plan is not None
        cached = self._turn_direction
        if cached is not None and cached[0] is self.plan and cached[1] == self.motion_index:
            return cached[2]
        before = self.plan.start.yaw_rad
        for m in reversed(self.plan.motions[:self.motion_index]):
            if isinstance(m, Rotate):
                before = m.heading_rad
                break
            if m.length_m > 1e-9:
                before = m.heading_rad
                break
        motion = self.plan.motions[self.motion_index]
        assert isinstance(motion, Rotate)
        delta = heading_error(before, motion.heading_rad)
        direction = 0 if abs(delta) < math.pi / 2 else (1 if delta > 0 else -1)
        self._turn_direction = (self.plan, self.motion_index, direction)
        return direction

    def _motion(self) -> Straight | Rotate | None:
        assert self.plan is not None
        if self.motion_index >= len(self.plan.motions):
            return None
        return self.plan.motions[self.motion_index]

    def _pause(self, t_s: float, reason: str) -> None:
        if self.state is not State.BACKING:   # a pause while backing keeps the motion's
            self._paused_from = self.state
        self._go(t_s, State.PAUSED, reason)

    def _step_backing(self, t_s: float, pose: Pose) -> Command:
        b = self._backoff
        assert b is not None
        if b.start is None:
            at_rest = (abs(pose.v_m_s) < _REST_SPEED_M_S
                       and abs(pose.omega_rad_s) < _REST_OMEGA_RAD_S)
            if not at_rest and t_s < b.t0_s + BACKOFF_SETTLE_S:
                return STILL
            b = self._backoff = replace(b, start=(pose.x_m, pose.y_m),
                                        deadline_s=t_s + 2 * b.distance_m / abs(b.v_m_s))
        assert b.start is not None
        if (math.dist(b.start, (pose.x_m, pose.y_m)) >= b.distance_m
                or t_s >= b.deadline_s):
            self._backoff = None
            self._paused_by_operator = True
            self._last_along_m = None
            self._go(t_s, State.PAUSED, b.then)
            return STILL
        return Command(b.v_m_s, 0.0)

    def _continue(self, t_s: float, reason: str) -> None:
        motion = self._motion()
        if isinstance(motion, Straight) and self._paused_from in (State.ROW, State.TRANSITION):
            self._enter_motion(t_s, reason, keep_progress=True)
        else:
            self._enter_motion(t_s, reason)

    def _enter_motion(self, t_s: float, reason: str, keep_progress: bool = False) -> None:
        """Start (or continue) the current motion: directly if the robot is on it, else by
        aligning to it first."""
        motion = self._motion()
        if motion is None:
            self._go(t_s, State.DONE, reason)
            return
        if not keep_progress:
            self._driven_m = 0.0
            self._last_along_m = None
        pose = self._pose
        if isinstance(motion, Straight):
            along = 0.0
            if keep_progress and pose is not None:
                err = line_error(motion.from_m, motion.to_m, pose.x_m, pose.y_m, pose.yaw_rad)
                along = min(max(err.along_m, 0.0), err.length_m)
            ux = (motion.to_m[0] - motion.from_m[0]) / max(motion.length_m, 1e-12)
            uy = (motion.to_m[1] - motion.from_m[1]) / max(motion.length_m, 1e-12)
            self._target = (motion.from_m[0] + ux * along, motion.from_m[1] + uy * along)
            self._target_heading = motion.heading_rad
        else:
            self._target, self._target_heading = motion.at_m, None
        if pose is not None and self._on_target(pose):
            self._go(t_s, self._motion_state(motion), reason)
        else:
            self._last_along_m = None  # what aligning drives is not coverage
            self._phase = _Phase.FACE_POINT
            self._go(t_s, State.ALIGNING, reason)

    def _on_target(self, pose: Pose) -> bool:
        near = math.dist((pose.x_m, pose.y_m), self._target) <= self.control.position_tolerance_m
        if self._target_heading is None:
            return near
        return near and abs(heading_error(pose.yaw_rad, self._target_heading)) <= \
            self.control.align_tolerance_rad

    @staticmethod
    def _motion_state(motion: Straight | Rotate) -> State:
        if isinstance(motion, Rotate):
            return State.TURNING
        return State.ROW if motion.row is not None else State.TRANSITION

    def _step_aligning(self, t_s: float, pose: Pose) -> Command:
        if self._phase is _Phase.FACE_POINT:
            if math.dist((pose.x_m, pose.y_m), self._target) <= self.control.position_tolerance_m:
                self._phase = _Phase.FACE_HEADING
            else:
                bearing = math.atan2(self._target[1] - pose.y_m, self._target[0] - pose.x_m)
                if abs(heading_error(pose.yaw_rad, bearing)) <= self.control.align_tolerance_rad:
                    self._phase = _Phase.DRIVE
                    self._drive_from = (pose.x_m, pose.y_m)
                else:
                    return turn_in_place(pose.yaw_rad, bearing, self.control, self.limits)
        if self._phase is _Phase.DRIVE:
            err = line_error(self._drive_from, self._target, pose.x_m, pose.y_m, pose.yaw_rad)
            if err.remaining_m > ARRIVE_M:
                return follow_line(err, self.control.transition_speed_m_s, self.control,
                                   self.limits)
            self._phase = _Phase.FACE_HEADING
        if self._target_heading is not None:
            cmd = turn_in_place(pose.yaw_rad, self._target_heading, self.control, self.limits)
            if cmd != STILL:
                return cmd
        motion = self._motion()
        assert motion is not None
        self._go(t_s, self._motion_state(motion), "aligned")
        return STILL

    def _step_straight(self, t_s: float, pose: Pose, dt: float) -> Command:
        motion = self._motion()
        assert isinstance(motion, Straight)
        err = self._track(motion, pose, dt)
        if err.remaining_m <= ARRIVE_M:
            self._next_motion(t_s, "segment complete")
            return STILL
        speed = (self.control.row_speed_m_s if motion.row is not None
                 else self.control.transition_speed_m_s)
        return follow_line(err, speed, self.control, self.limits)

    def _track(self, motion: Straight, pose: Pose, dt: float) -> LineError:
        """Grow the driven distance along ``motion`` by this tick's progress (capped)."""
        err = line_error(motion.from_m, motion.to_m, pose.x_m, pose.y_m, pose.yaw_rad)
        along = min(max(err.along_m, 0.0), err.length_m)
        if self._last_along_m is not None:
            cap = self.limits.max_speed_m_s * 1.5 * dt + 1e-3
            self._driven_m += min(max(along - self._last_along_m, 0.0), cap)
        self._last_along_m = along
        return err

    def _row_ends_here(self, row: int) -> bool:
        """A row is completed once, by its last piece: a replan around a keep-out splits a row
        into pieces that keep its number, and progress must count rows, not pieces."""
        assert self.plan is not None
        later = self.plan.motions[self.motion_index + 1:]
        return row not in self.rows_completed and not any(
            isinstance(m, Straight) and m.row == row for m in later)

    def _next_motion(self, t_s: float, reason: str) -> None:
        motion = self._motion()
        if isinstance(motion, Straight) and motion.row is not None:
            if self._driven_m >= motion.length_m - self.control.position_tolerance_m:
                if self._row_ends_here(motion.row):
                    self.rows_completed.append(motion.row)
                self.resume_index = self.motion_index + 1
                self._short_row = False
                reason = f"row {motion.row} complete"
            else:
                reason = (f"row {motion.row} ended with only {self._driven_m:.3f} of "
                          f"{motion.length_m:.3f} m driven (not counted)")
                log.warning("mission: %s", reason)
                self._short_row = True
        elif self._cells is not None and not self._short_row:
            self.resume_index = self.motion_index + 1
        done = self.motion_index
        self.motion_index += 1
        self._driven_m = 0.0
        if self.motion_index >= len(self.plan.motions):  # type: ignore[union-attr]
            self.resume_index = self.motion_index
        if self._pause_after is not None and self._pause_after[0] <= done:
            why = self._pause_after[1]
            self._pause_after = None
            if self.motion_index < len(self.plan.motions):  # type: ignore[union-attr]
                self._paused_by_operator = True
                self._paused_from = State.IDLE   # the next motion is entered afresh
                self._last_along_m = None
                self._go(t_s, State.PAUSED, f"{reason}; {why}")
                return
        self._enter_motion(t_s, reason)


@dataclass(frozen=True)
class _CellIndex:
    """A plan's cells, for progress: each motion's cell, each cell's last motion, and the
    first row at or after each motion. Built once per start (None for a plan without cells)."""

    cells: tuple[int | None, ...]
    last_motion: dict[int, int]
    next_rows: tuple[int | None, ...]

    @classmethod
    def of(cls, plan: Plan) -> _CellIndex | None:
        cells = tuple(m.cell for m in plan.motions)
        if all(c is None for c in cells):
            return None
        last = {c: i for i, c in enumerate(cells) if c is not None}
        nxt: list[int | None] = [None] * (len(cells) + 1)
        for i in range(len(cells) - 1, -1, -1):
            m = plan.motions[i]
            nxt[i] = m.row if isinstance(m, Straight) and m.row is not None else nxt[i + 1]
        return cls(cells, last, tuple(nxt))

    @property
    def n_cells(self) -> int:
        return len(self.last_motion)

    def completed(self, resume_index: int) -> tuple[int, ...]:
        return tuple(sorted(c for c, i in self.last_motion.items() if i < resume_index))

    def cell_at(self, index: int) -> int | None:
        return self.cells[index] if index < len(self.cells) else None

    def next_row(self, index: int) -> int | None:
        return self.next_rows[min(index, len(self.next_rows) - 1)]
