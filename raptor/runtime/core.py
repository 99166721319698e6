"""The control core: everything the robot decides, with no I/O and no clock of its own.

:class:`ControlCore` owns the estimator, the mission machine, the mixer, the safety monitors,
the plans and the journal's bookkeeping. The shell (:mod:`raptor.runtime.app`) owns the devices,
the event loop, the signals and the journal writer; at every nominal tick it reads what the
devices know (:class:`ControllerInput`, the hedgehog's :mod:`measurements
<raptor.runtime.measurements>`) and calls :meth:`ControlCore.tick`, which returns a
:class:`TickOutput`: the controllers' set-points or a cut, the tick's record, the journal entry
to write (if any), and the events the shell reports (mission transitions, "ready"). A replay
feeds the same core the same inputs and so gets the same outputs, bit for bit.

The tick computes with the nominal tick time ``t`` it is given, never a time it reads. Besides
the journal, the core writes one file itself: the obstacles a blocked robot marks
(:mod:`raptor.runtime.blocked_monitor`, ``obstacles.json``), synchronously on the tick that
marks one — a rare event, and a restart right after must keep it. A blocked robot's replan
is not the core's work: the tick emits the request (:attr:`TickOutput.replan`) and the shell
hands the result back as an input of a later tick (``replan_result``,
:mod:`raptor.runtime.blocked_replan`). The journal is the file
the core touches most (:class:`raptor.mission.journal.Journal`): it reads it to
start a plan (fresh or resumed, :meth:`ControlCore.start_plan` — the one way a plan starts) and
discards it on a fresh start; writing it is the shell's (a thread, off the loop). Plans the
operator uploads are kept on disk by :meth:`ControlCore.store_plan` (a command, not a tick).

On a real ceiling (issue 15) the core also holds the robot's bed and geofence
(:class:`raptor.runtime.ceiling.Ceiling`: plans are checked at start, each tick's command before
it is sent — a command that would bring the body too close to an opening, a part or the outline
faults the mission with the reason) and its energy (:class:`raptor.runtime.energy_watch.
EnergyWatch`: the meter fed by the controllers' duty, currents and voltage, the battery's state,
the start check and the battery policy's stop, handed to the machine's ``pause_after``).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.roboclaw.codec import Status
from raptor.bed import Bed
from raptor.config import Config
from raptor.energy_meter import CURRENT_A_PER_UNIT, MotionEnergy
from raptor.errors import PlanError
from raptor.estimation import Estimate, Health, PoseEstimator
from raptor.estimation.consensus import FixConsensus
from raptor.estimation.models import beacon_of_centre, centre_from_beacon
from raptor.mission.battery_policy import BatteryDecision
from raptor.mission.blocked import BlockedDetector
from raptor.mission.controller import STILL, Command
from raptor.mission.journal import Journal, JournalEntry
from raptor.mission.machine import (
    ACTIVE,
    AT_REST,
    MissionMachine,
    MissionStateError,
    State,
    Transition,
)
from raptor.mission.obstacles import ObstacleStore
from raptor.plan import Plan, Pose2D, plan_hash
from raptor.runtime.blocked_monitor import BlockedMonitor
from raptor.runtime.blocked_replan import (
    Replan,
    ReplanRequest,
    ReplanResult,
    Segment,
    driven_before,
    given_up_by,
)
from raptor.runtime.ceiling import Ceiling
from raptor.runtime.devices import WheelReading
from raptor.runtime.energy_watch import EnergySample, EnergyWatch, SampleKind
from raptor.runtime.measurements import BeaconFix, ImuHeading, ImuRate, Measurement
from raptor.runtime.mixing import Mixer
from raptor.runtime.safety import (
    BatteryMonitor,
    HeadingCheck,
    LoopTiming,
    OverrunMonitor,
    status_fault,
)

log = logging.getLogger("raptor.runtime")

#: a first beacon fix this close to the journal's last pose — beyond the distance the robot can
#: have coasted after the journal was written (until its controllers' serial timeout stopped
#: it) — means "the robot did not move"
RESTART_POSE_TOLERANCE_M = 0.15
#: a set-pose that puts the antenna farther than this many beacon sigmas from the latest fix
#: (the robot is at rest) is contradicted by the beacon
SET_POSE_BEACON_SIGMAS = 4.0
#: ... and never refused for less than this (the beacon's own systematic error on a real bed)
SET_POSE_MIN_TOLERANCE_M = 0.10


@dataclass(frozen=True)
class ControllerInput:
    """What one controller's task knows at the tick's nominal time ``t`` (read by the shell).

    ``ready``: configured by a reply received at or before ``t``; ``reading``: the newest
    encoder reading received at or before ``t``; ``silent_s``: since its last good reply."""

    name: str
    ready: bool
    reading: WheelReading | None
    silent_s: float
    last_error: str
    status: Status | None
    status_t_s: float
    battery_v: float | None
    battery_t_s: float | None
    energy: tuple[EnergySample, ...] = ()   # duty and currents replies since the last tick


@dataclass(frozen=True)
class TickRecord:
    """The ``/tick`` record of a capture (``end_s``, when the tick ended, is the shell's)."""

    n: int
    t_s: float
    start_s: float
    late_s: float
    pose: tuple[float, float, float] | None
    overrun: bool
    state: State
    v_m_s: float
    omega_rad_s: float
    cut: bool
    waited: bool

    def to_json(self, end_s: float) -> dict[str, Any]:
        return {"n": self.n, "nominal_s": self.t_s, "t_s": self.t_s, "start_s": self.start_s,
                "late_s": self.late_s, "pose": None if self.pose is None else list(self.pose),
                "end_s": end_s, "overrun": self.overrun, "state": self.state.value,
                "v_m_s": self.v_m_s, "omega_rad_s": self.omega_rad_s, "cut": self.cut,
                "waited": self.waited}


@dataclass(frozen=True)
class TransitionEvent:
    """A mission transition, with the status text and row as they were at that moment."""

    transition: Transition
    status_text: str
    row: int | None


@dataclass(frozen=True)
class TickOutput:
    """``setpoints``: (m1, m2) QPPS per controller in config order, or ``None`` when the motors
    are cut; ``command``: the body command after limiting (``STILL`` when cut); ``journal``: an
    entry to write, when the progress changed or is due; ``ready_status``: set on the tick the
    first pose exists (the status text for systemd's READY=1); ``energy``: the plan motions
    whose measured energy ended at this tick (the shell records them on ``/energy``);
    ``replan``: a replan for the shell to work out off the tick and hand back
    (:meth:`ControlCore.tick`'s ``replan_result``)."""

    setpoints: tuple[tuple[int, int], ...] | None
    command: Command
    estimate: Estimate | None
    record: TickRecord
    journal: JournalEntry | None
    ready_status: str | None
    events: tuple[TransitionEvent, ...]
    energy: tuple[MotionEnergy, ...] = ()
    replan: ReplanRequest | None = None

    @property
    def cut(self) -> bool:
        return self.setpoints is None


class ControlCore:
    """See the module docstring. ``plan``: the current plan (else none until one is stored);
    ``start_at_first_pose``: start it as soon as the first pose exists (a plan interrupted
    under way resumes by itself when ``resume_after_restart``)."""

    def __init__(self, config: Config, journal: Journal, *, plan: Plan | None = None,
                 start_at_first_pose: bool = False) -> None:
        self.cfg = config
        self.journal = journal
        self.state_dir = Path(config.mission.state_dir)
        self.start_at_first_pose = start_at_first_pose
        self.plans: dict[str, Plan] = {}
        self.plan: Plan | None = plan
        if plan is not None:
            self.plans[plan_hash(plan)] = plan
        self.period_s = 1.0 / config.control.rate_hz
        self.mixer = Mixer(config.geometry, config.limits)
        self.timing = LoopTiming(self.period_s)
        self.overrun = OverrunMonitor(self.period_s, config.limits.max_overrun_s)
        self.batteries = {rc.name: BatteryMonitor(config.limits.battery_cutoff_v,
                                                  config.limits.battery_cutoff_delay_s)
                          for rc in config.devices.roboclaws}
        self.heading_check = HeadingCheck()
        self._events: list[TransitionEvent] = []
        self.mission = MissionMachine(config.control, config.limits,
                                      auto_resume=config.mission.auto_resume,
                                      on_transition=self._on_transition)
        self.estimator: PoseEstimator | None = None
        self.estimate: Estimate | None = None
        self.now_s = 0.0
        self.tick_no = 0
        self.last_fix_rx_s = -math.inf
        self.last_fix: BeaconFix | None = None
        est_cfg = config.estimator
        self._start_fixes = FixConsensus(est_cfg.consensus_fixes, est_cfg.consensus_window,
                                         est_cfg.consensus_m)
        self.start_fix: BeaconFix | None = None
        self._last_wheel_t = -math.inf
        self._journal_key: tuple[object, ...] | None = None
        self._journal_t = -math.inf
        self.ceiling = Ceiling(config)
        self.energy = EnergyWatch(config)
        self.battery_stop: BatteryDecision | None = None
        self._ended: tuple[MotionEnergy, ...] = ()
        self.blocked = self._blocked_monitor(
            self.ceiling.bed)
        #: the replan handed to the shell and not answered yet (the robot holds still)
        self.replan_waiting: ReplanRequest | None = None
        #: the straights driven on the plans replaced by a replan this run (the coverage so
        #: far a replan request carries, with the current plan's: ``driven_before``)
        self.driven_before_replans: tuple[Segment, ...] = ()
        self._replan_ids = 1

    def _blocked_monitor(self, bed: Bed) -> BlockedMonitor:
        """The blocked-robot monitor on ``bed`` (its obstacles from the state dir)."""
        cfg, geo = self.cfg, self.cfg.geometry
        detector = BlockedDetector(
            cfg.blocked,
            metres_per_count=math.pi * geo.wheel_diameter_m / geo.encoder_counts_per_rev,
            track_eff_m=geo.track_m * cfg.estimator.track_slip_factor,
            lever_arm_m=cfg.estimator.beacon_lever_arm_m, half_length_m=geo.body_length_m / 2)
        store = ObstacleStore(self.state_dir, bed, fsync=self.journal.fsync)
        return BlockedMonitor(cfg.blocked, detector, store)

    # ---- the tick -------------------------------------------------------------------------

    def tick(self, t: float, *, late_s: float, dt_s: float, wake_s: float,
             measurements: Sequence[Measurement],
             controllers: Sequence[ControllerInput], waited: bool = True,
             shutting_down: bool = False,
             replan_result: ReplanResult | None = None) -> TickOutput:
        """One control tick at nominal time ``t``: ``late_s`` behind its schedule, ``dt_s``
        since the previous one (for the rate limiters), woken at ``wake_s`` (``waited``: the
        loop slept for it, as recorded); ``measurements``: the hedgehog's, taken and received at
        or before ``t``;
        ``shutting_down``: cut the motors whatever the mission says; ``replan_result``: the
        shell's answer to a :class:`~raptor.runtime.blocked_replan.ReplanRequest` of an
        earlier tick (:attr:`TickOutput.replan`)."""
        self.now_s = t
        self.tick_no += 1
        self._feed(t, measurements, controllers)
        self._feed_energy(t, controllers)
        ready_status = None
        if self.estimator is None:
            ready_status = self._maybe_first_pose(t, controllers)
        est = self.estimate = self.estimator.estimate(t) if self.estimator else None
        self._update_holds(t, est, controllers)
        self._update_faults(t, late_s, wake_s, controllers)
        cmd = self.mission.step(t, est) if est is not None else STILL
        if est is not None and self.blocked.step(t, (est.x_m, est.y_m, est.yaw_rad),
                                                 self.mission):
            self.mixer.reset()   # stop pushing now: no deceleration ramp into it
            cmd = STILL
            self._reseat_on_detection(t, est)
        replan = self._replan_due(t, est) if self.blocked.pending_replan is not None else None
        if replan_result is not None:
            self._apply_replan(t, replan_result)
        cmd = self._geofence(t, est, cmd)
        self._battery_step(t)
        silent = [c for c in controllers if not self._answering(c)]
        cut = self.mission.motors_cut or shutting_down or bool(silent)
        return self._output(t, late_s, wake_s, waited, dt_s, cmd, est, cut, ready_status,
                            replan)

    def _output(self, t: float, late_s: float, wake_s: float, waited: bool, dt_s: float,
                cmd: Command, est: Estimate | None, cut: bool,
                ready_status: str | None, replan: ReplanRequest | None) -> TickOutput:
        setpoints: tuple[tuple[int, int], ...] | None
        if cut:
            self.mixer.reset()
            setpoints, out = None, STILL
        else:
            out = self.mixer.limit(cmd, dt_s)
            wheels = self.mixer.wheels(out)
            setpoints = tuple(self.mixer.qpps(wheels, rc) for rc in self.cfg.devices.roboclaws)
        journal = self._journal_progress(t)
        record = TickRecord(
            self.tick_no, t, wake_s, late_s,
            None if est is None else (est.x_m, est.y_m, est.yaw_rad), late_s > self.period_s,
            self.mission.state, out.v_m_s, out.omega_rad_s, cut, waited)
        ended, self._ended = self._ended, ()
        return TickOutput(setpoints, out, est, record, journal, ready_status, self.take_events(),
                          ended, replan)

    def take_events(self) -> tuple[TransitionEvent, ...]:
        """The transitions since the last call (a tick's, or a command's)."""
        events, self._events = tuple(self._events), []
        return events

    def _answering(self, c: ControllerInput) -> bool:
        return c.ready and c.silent_s <= self.cfg.limits.device_timeout_s

    def _feed(self, t: float, taken: Sequence[Measurement],
              controllers: Sequence[ControllerInput]) -> None:
        """Every measurement stamped at or before ``t``, in time order, to the estimator."""
        items: list[Measurement | _Wheels] = list(taken)
        fixes = [m for m in taken if isinstance(m, BeaconFix)]
        if fixes:
            self.last_fix_rx_s = max(self.last_fix_rx_s, *(m.rx_t_s for m in fixes))
            self.last_fix = fixes[-1]
        readings = [c.reading for c in controllers]
        if all(r is not None for r in readings) and all(c.ready for c in controllers):
            front, back = (r for r in readings if r is not None)
            t_w = max(front.t_s, back.t_s)
            if self._last_wheel_t < t_w <= t:
                items.append(_Wheels(t_w, (front.left_counts, front.right_counts,
                                           back.left_counts, back.right_counts)))
                self._last_wheel_t = t_w
        if self.estimator is None:
            self._agree_on_start(fixes)
            return
        items.sort(key=lambda i: i.t_s)
        self._feed_blocked(items)
        headings = {m.device_time_s: m.yaw_rad for m in items if isinstance(m, ImuHeading)}
        for m in items:
            if isinstance(m, _Wheels):
                self.estimator.on_wheels(m.t_s, m.counts)
            elif isinstance(m, ImuRate):
                # the fused heading of the same IMU sample (same device time), when used
                self.estimator.on_imu(m.t_s, m.yaw_rate_rad_s, headings.get(m.device_time_s))
            elif isinstance(m, BeaconFix) and self.estimator.on_beacon(m.t_s, m.x_m, m.y_m):
                self.heading_check.on_fix(m.x_m, m.y_m)  # fused: not an outlier
        self.estimator.advance(t)  # timeouts are counted at the tick, also with all sensors silent

    def _feed_blocked(self, items: Sequence[Measurement | _Wheels]) -> None:
        """The blocked detector sees what the estimator sees, with the heading as estimated."""
        det = self.blocked.detector
        e = self.estimate
        yaw = e.yaw_rad if e is not None else self.cfg.mission.initial_yaw_rad
        for m in items:
            if isinstance(m, _Wheels):
                det.on_wheels(m.t_s, m.counts, yaw)
            elif isinstance(m, ImuRate):
                det.on_gyro(m.t_s, m.yaw_rate_rad_s)
            elif isinstance(m, BeaconFix):
                det.on_fix(m.t_s, m.x_m, m.y_m, yaw)

    def _agree_on_start(self, fixes: Sequence[BeaconFix]) -> None:
        """Before the estimator runs, fixes only vote on where it starts: the position several
        recent fixes agree on (:mod:`raptor.estimation.consensus`), never one fix — the latest
        agreement, so that a robot moved while its controllers were not yet ready starts where
        it stands, and none while the latest fixes disagree (the robot carried)."""
        for f in fixes:
            agreed = self._start_fixes.add(f.x_m, f.y_m)
            if agreed is None:
                if self.start_fix is not None:
                    log.info("start position withdrawn: the latest fixes no longer agree")
                self.start_fix = None
                continue
            if self.start_fix is None:
                log.info("start position (%.3f, %.3f) agreed by %d of the last %d fixes",
                         agreed.x_m, agreed.y_m, agreed.support, len(self._start_fixes))
            self.start_fix = BeaconFix(f.t_s, agreed.x_m, agreed.y_m, f.rx_t_s)

    def _maybe_first_pose(self, t: float, controllers: Sequence[ControllerInput]) -> str | None:
        """Once both controllers answered and the beacon fixes agree on a position: start the
        estimator there and resume or start the mission if asked to. Returns the status text
        when it did."""
        fix = self.start_fix
        if fix is None or not all(c.ready for c in controllers):
            return None
        yaw = self._restart_yaw(fix)
        if yaw is None:
            yaw = self.cfg.mission.initial_yaw_rad
        lx, ly = self.cfg.estimator.beacon_lever_arm_m
        x, y = centre_from_beacon(fix.x_m, fix.y_m, yaw, lx, ly)
        self.estimator = PoseEstimator(self.cfg.estimator, t, (x, y, yaw))
        log.info("first pose (%.3f, %.3f, %.3f rad); ready", x, y, yaw)
        status = self.status_text()
        self._auto_start(t)
        return status

    def _restart_yaw(self, fix: BeaconFix) -> float | None:
        """The journal's heading when the robot is still where the journal saw it (a restart
        of the process, not a robot carried elsewhere)."""
        try:
            entry = self.journal.read()
        except ValueError:
            return None
        if entry is None or entry.pose is None or entry.complete:
            return None
        coast_m = self.cfg.limits.max_speed_m_s * (self.cfg.mission.journal_period_s + max(
            rc.serial_timeout_s for rc in self.cfg.devices.roboclaws))
        if math.dist(entry.pose[:2], (fix.x_m, fix.y_m)) > RESTART_POSE_TOLERANCE_M + coast_m:
            return None
        log.info("heading %.3f rad from the journal (robot where it was left)", entry.pose[2])
        return entry.pose[2]

    def _auto_start(self, t: float) -> None:
        if self.plan is None:
            return
        try:
            if self.cfg.mission.resume_after_restart:
                entry = self.journal.load(plan_hash(self.plan))
                if entry is not None and entry.state in ACTIVE | {State.PAUSED}:
                    self.start_plan(self.plan, t, resume_from=entry)
                    return
            if self.start_at_first_pose:
                self.start_plan(self.plan, t, resume_from=None)
        except (MissionStateError, PlanError) as exc:
            # nothing moves; the reason is published (state, STATUS=) until an operator acts
            log.error("not starting the plan: %s", exc)
            self.mission.fault(t, f"not started: {exc}")

    def _update_holds(self, t: float, est: Estimate | None,
                      controllers: Sequence[ControllerInput]) -> None:
        m = self.mission
        if est is not None:
            lost = est.health is Health.LOST
            m.set_hold("estimator", f"estimator lost (position sigma {est.position_sigma_m:.2f}"
                       " m)" if lost else None, t)
            if not lost:
                self.heading_check.on_estimate(est.yaw_rad, est.v_m_s, est.omega_rad_s)
            if (reason := self.heading_check.disagreement) is not None:
                m.set_hold("heading", reason, t)
        age = t - self.last_fix_rx_s
        m.set_hold("beacon", f"no beacon fix for {age:.1f} s"
                   if age > self.cfg.mission.beacon_timeout_s else None, t)
        for c in controllers:
            reason = None if self._answering(c) else \
                f"{c.name} not answering ({c.last_error or 'not connected'})"
            m.set_hold(f"device:{c.name}", reason, t)

    def _update_faults(self, t: float, late_s: float, wake_s: float,
                       controllers: Sequence[ControllerInput]) -> None:
        reasons = []
        # a late loop loses control only of a mission under way: before it starts and after
        # it is done the motors are commanded to zero (overruns are still counted)
        if ((r := self.overrun.update(wake_s, late_s)) is not None
                and self.mission.state not in (State.IDLE, State.DONE)):
            reasons.append(r)
        for c in controllers:
            if (c.status is not None and c.status_t_s <= t
                    and (r := status_fault(c.name, c.status))):
                reasons.append(r)
            if c.battery_t_s is not None and c.battery_v is not None and c.battery_t_s <= t:
                r = self.batteries[c.name].update(c.battery_t_s, c.battery_v)
                if r is not None:
                    reasons.append(f"{c.name}: {r}")
        if reasons and self.mission.state not in (State.FAULT, State.ESTOP):
            log.error("fault: %s", "; ".join(reasons))
            self.mission.fault(t, reasons[0])

    # ---- mission events and the journal ---------------------------------------------------

    def _on_transition(self, tr: Transition) -> None:
        self._events.append(TransitionEvent(tr, self.status_text(), self.mission.progress().row))

    def status_text(self) -> str:
        p = self.mission.progress()
        row = f", row {p.row}/{p.n_rows}" if p.row is not None else ""
        if p.cell is not None:
            row += f", cell {p.cell} ({p.n_cells} cells)"
        return f"{p.state.value}{row}: {p.reason}"

    def _pose(self) -> tuple[float, float, float] | None:
        e = self.estimate
        return None if e is None else (e.x_m, e.y_m, e.yaw_rad)

    def _journal_progress(self, t: float) -> JournalEntry | None:
        m = self.mission
        if m.plan_id is None:
            return None
        # the progress's own fields, without building it every tick
        key = (m.state, m.motion_index, tuple(m.rows_completed), m.resume_index)
        moving = m.state in ACTIVE
        if key != self._journal_key or (
                moving and t - self._journal_t >= self.cfg.mission.journal_period_s):
            self._journal_key, self._journal_t = key, t
            return JournalEntry.from_progress(m.progress(), t, self._pose())
        return None

    def final_journal_entry(self) -> JournalEntry | None:
        """The last progress and pose (at shutdown), so a restart resumes from exactly here."""
        p = self.mission.progress()
        if p.plan_id is None:
            return None
        return JournalEntry.from_progress(p, self.now_s, self._pose())

    # ---- plans, the pose --------------------------------------------------------------------

    def store_plan(self, plan: Plan) -> str:
        """Keep ``plan`` as the current one, also on disk for a restart; returns its id."""
        pid = plan_hash(plan)
        self.plans[pid] = self.plan = plan
        self.state_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.state_dir / "plan.json.tmp"
        tmp.write_text(json.dumps(plan.to_json()))
        tmp.replace(self.state_dir / "plan.json")
        return pid

    def resumable_entry(self, plan: Plan) -> JournalEntry | None:
        """The journal's progress on ``plan`` when it has some not yet complete."""
        return self.journal.load(plan_hash(plan))

    def start_plan(self, plan: Plan, t_s: float, *, resume_from: JournalEntry | None) -> None:
        """The one way a plan starts: resumed after ``resume_from``'s last completed row, or
        fresh (``None``: the journal is discarded). Raises
        :class:`raptor.mission.machine.MissionStateError` when the mission cannot start."""
        self._check_start(plan, 0 if resume_from is None else resume_from.resume_index)
        self.energy.start(plan, self.ceiling.bed if self.ceiling.exact(plan) else None,
                          resumed=resume_from is not None)
        self.battery_stop = None
        if resume_from is not None:
            log.info("resuming plan %s at motion %d (rows done: %s)", plan_hash(plan),
                     resume_from.resume_index, list(resume_from.rows_completed))
            self.mission.start(plan, t_s, resume_index=resume_from.resume_index,
                               rows_completed=resume_from.rows_completed)
        else:
            self.journal.discard()
            self.mission.start(plan, t_s)

    def resume(self, t_s: float) -> None:
        """The operator's resume (MissionStateError when not allowed); after a battery stop
        it is the swap: the battery is read afresh and the policy re-armed."""
        if self.battery_stop is not None and self.mission.state is State.PAUSED:
            self.energy.rearm()
            self.battery_stop = None
        self.mission.resume(t_s)

    def estop(self, t_s: float, reason: str) -> None:
        """Cut at once (the shell tells the controllers, without waiting for a tick)."""
        self.mixer.reset()
        self.mission.estop(t_s, reason)

    def set_pose_refusal(self, x_m: float, y_m: float, yaw_rad: float) -> str | None:
        """Why the beacon contradicts the pose (x, y, yaw), or ``None``: the antenna there would
        be farther from the latest fix than the beacon's uncertainty allows."""
        fix = self.last_fix
        if fix is None or self.now_s - fix.rx_t_s > self.cfg.mission.beacon_timeout_s:
            return None
        lx, ly = self.cfg.estimator.beacon_lever_arm_m
        bx, by = beacon_of_centre(x_m, y_m, yaw_rad, lx, ly)
        off_m = math.dist((bx, by), (fix.x_m, fix.y_m))
        tol_m = max(SET_POSE_MIN_TOLERANCE_M,
                    SET_POSE_BEACON_SIGMAS * self.cfg.estimator.beacon_sigma_m)
        if off_m <= tol_m:
            return None
        return (f"the beacon sees the robot at ({fix.x_m - (bx - x_m):.2f}, "
                f"{fix.y_m - (by - y_m):.2f}) m, {off_m:.2f} m from ({x_m:g}, {y_m:g}) "
                f"(tolerance {tol_m:.2f} m)")

    def set_pose(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Reset the estimator to the pose (the caller checked it); the heading check starts
        over and its hold clears."""
        assert self.estimator is not None
        self.estimator.set_pose(t_s, x_m, y_m, yaw_rad)
        self.heading_check.reset()
        self.mission.set_hold("heading", None, t_s)

    @property
    def at_rest(self) -> bool:
        return self.mission.state in AT_REST

    # ---- the real ceiling: geofence, energy, battery (issue 15) -----------------------------

    def _check_start(self, plan: Plan, index: int) -> None:
        """Refuse (PlanError, MissionStateError) a plan that does not fit the robot's bed, an
        approach from here that would not, or a battery that cannot finish the plan."""
        self.ceiling.check_plan(plan)
        e = self.estimate
        if e is None and self.estimator is not None:   # the first pose's tick (a restart)
            e = self.estimator.estimate(self.now_s)
        if e is not None:
            v = self.ceiling.check_approach(plan, index, Pose2D(e.x_m, e.y_m, e.yaw_rad))
            if not v.ok:
                raise MissionStateError(v.reason or "geofence: the approach is refused")
        check = self.energy.check_start(plan, index)
        if check is not None:
            log.info("%s", check.reason)
            if not check.ok:
                raise MissionStateError(check.reason)

    # ---- blocked: the replan after the back-off, off the tick (issue 16) --------------------

    def _replan_due(self, t: float, est: Estimate | None) -> ReplanRequest | None:
        """Once the back-off has ended in its pause (no hold): the request for the rest of the
        plan around the keep-out, for the shell to work out off the tick
        (:mod:`raptor.runtime.blocked_replan`); the robot holds still until the result comes
        back (:meth:`_apply_replan`). Stopped, faulted or driving again meanwhile: none."""
        m, b = self.mission, self.blocked
        if m.state is State.BACKING or (m.state is State.PAUSED and m.holds):
            return None
        index, b.pending_replan = b.pending_replan, None
        if m.state is not State.PAUSED or m.plan is None or est is None or index is None:
            return None
        service = self.cfg.blocked.replan == "service"
        pose = Pose2D(est.x_m, est.y_m, est.yaw_rad)
        req = ReplanRequest(self._replan_ids, t, m.plan, index, pose, b.bed,
                            tuple(m.rows_completed),
                            b.store.obstacles[-1].index if b.store.obstacles else None,
                            service, self.cfg.blocked.replan_timeout_s,
                            self.driven_before_replans + driven_before(m.plan, index, pose))
        self._replan_ids += 1
        self.replan_waiting = req
        log.info("blocked: replanning around keep-out %s from (%.2f, %.2f) m (%s)",
                 req.obstacle, req.pose.x_m, req.pose.y_m,
                 "planner service, then local" if service else "local")
        return req

    def _apply_replan(self, t: float, res: ReplanResult) -> None:
        """The shell's result of the request waiting: checked as any plan at start
        (:meth:`_check_start`: the robot's bed, the geofence, the approach, the battery); kept
        on disk (``plan.json``: the journal follows it) and driven on with the rows completed
        kept. No plan, or a refused one: the pause stays, its reason says why, for an operator.
        A result for no request waiting, or once the robot is no longer paused at rest where
        it asked (an operator acted), is dropped."""
        m, b, req = self.mission, self.blocked, self.replan_waiting
        if req is None or res.request_id != req.id:
            log.warning("blocked: replan result %d dropped (no such request waiting)",
                        res.request_id)
            return
        self.replan_waiting = None
        if m.state is not State.PAUSED or m.holds or m.plan is not req.plan:
            log.warning("blocked: replan result dropped: the mission is %s now", m.state.value)
            return
        pose, plan, new = req.pose, req.plan, res.plan
        how = "local replan" if res.source != "service" else "planner service"
        refused = None if new is not None else (
            f"no admissible way on around it from ({pose.x_m:.2f}, {pose.y_m:.2f}) m "
            f"(local replan{'; ' + res.note if res.note else ''})")
        if new is not None:
            try:
                self._check_start(new, 0)
            except (PlanError, MissionStateError) as exc:
                refused = f"the {how}'s plan is refused: {exc}"
        if new is None or refused is not None:
            reason = f"{m.reason}; {refused}: an operator must clear it or change the plan"
            log.error("blocked: %s", reason)
            b.replans.append(Replan(t, req.blocked_index, req.obstacle, None, None, (), 0.0,
                                    None, reason, res.source))
            m.pause(t, reason)
            self._events.append(TransitionEvent(Transition(t, m.state, m.state, reason),
                                                self.status_text(), m.progress().row))
            return
        rows, row_m, area = given_up_by(plan, req.blocked_index, pose, new)
        if res.source == "service":
            where = f" by the planner service ({len(new.motions)} motions)"
        else:
            where = f": on at motion {res.resumes_at}" + ("" if res.waypoint is None else
                    f" via ({res.waypoint[0]:.2f}, {res.waypoint[1]:.2f}) m")
        reason = (f"replanned around keep-out {req.obstacle}{where}, rows given up "
                  f"{list(rows)} ({row_m:.2f} m" + ("" if area is None else f", {area:.2f} m²")
                  + ")" + (f" [{res.note}]" if res.note else ""))
        log.warning("blocked: %s", reason)
        b.replans.append(Replan(t, req.blocked_index, req.obstacle, res.resumes_at,
                                res.waypoint, rows, row_m, area, reason, res.source))
        self.store_plan(new)
        self.energy.start(new, self.ceiling.bed if self.ceiling.exact(new) else None,
                          resumed=True, replanned=True)
        self.driven_before_replans = req.driven
        m.replan(new, t, reason)

    def _reseat_on_detection(self, t: float, est: Estimate) -> None:
        """On a new mark (a local replan due): the wheels spun against the obstacle, so the
        odometry ran ahead of the body; the detector's pose (beacon-referenced) is where the
        body stands, and the back-off is measured from there (:meth:`set_pose`)."""
        b = self.blocked
        if b.pending_replan is None or not b.events or b.events[-1].action == "fault" \
                or b.events[-1].detection.t_s != t:
            return
        d = b.events[-1].detection
        log.info("blocked: pose re-seated on the detector's (%.3f, %.3f) m, was (%.3f, %.3f) m",
                 d.x_m, d.y_m, est.x_m, est.y_m)
        self.set_pose(t, d.x_m, d.y_m, est.yaw_rad)

    def _feed_energy(self, t: float, controllers: Sequence[ControllerInput]) -> None:
        """The energy meter, and the blocked detector's second witness (its currents)."""
        det = self.blocked.detector
        for c in controllers:
            self.energy.feed(c.name, c.energy, c.battery_v, c.battery_t_s, t)
            for s in c.energy:
                if s.kind is SampleKind.CURRENTS:
                    det.on_currents(s.t_s, c.name, (s.m1 * CURRENT_A_PER_UNIT,
                                                    s.m2 * CURRENT_A_PER_UNIT))

    def _geofence(self, t: float, est: Estimate | None, cmd: Command) -> Command:
        """The mission's command against the bed, before it is sent: a refusal faults the
        mission (motors cut this tick) with the guard's reason."""
        plan = self.mission.plan
        if est is None or plan is None or cmd == STILL or self.mission.state not in ACTIVE:
            return cmd
        v = self.ceiling.check_command(plan, self.mission.motion_index,
                                       Pose2D(est.x_m, est.y_m, est.yaw_rad),
                                       cmd.v_m_s, cmd.omega_rad_s)
        if v.ok:
            return cmd
        log.error("%s", v.reason)
        self.mission.fault(t, v.reason or "geofence: stopped")
        return STILL

    def _battery_step(self, t: float) -> None:
        """Energy to the motion under way; the battery policy's stop to the machine."""
        m = self.mission
        held = m.state in HELD_STATES
        ended = self.energy.motion(t, m.motion_index if m.state in ACTIVE or held else None,
                                   held=held)
        if ended is not None:
            self._ended = (*self._ended, ended)
        if m.state not in ACTIVE or self.battery_stop is not None:
            return
        row, along_m = m.row_progress()
        decision = self.energy.decide(m.motion_index, along_m)
        if decision is None:
            return
        log.warning("%s", decision.reason)
        self.battery_stop = decision
        m.pause_after(max(decision.stop_after, m.motion_index), decision.reason)
        # published (state topic, STATUS=, the capture) as an event that keeps the state
        self._events.append(TransitionEvent(
            Transition(t, m.state, m.state, decision.reason),
            f"{m.state.value}: {decision.reason}", row))


#: a mission under way that drives no plan motion: its energy is the mission's, no motion's
HELD_STATES = frozenset({State.PAUSED, State.BACKING, State.STOPPING})


@dataclass(frozen=True)
class _Wheels:
    """Both controllers' continuous counts (front left, front right, back left, back right)."""

    t_s: float
    counts: tuple[int, int, int, int]
