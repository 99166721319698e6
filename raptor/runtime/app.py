"""The supervisor: one asyncio process that owns the robot.

Under one TaskGroup: an owner task per device (front and back RoboClaw, the hedgehog), the
fixed-rate control loop, the journal writer and the link. The control loop, at every nominal
tick ``t`` (``rate_hz``):

1. feeds the estimator every measurement stamped at or before ``t`` (encoders of both
   controllers, IMU, beacon fixes), in time order, and takes the estimate at ``t``;
2. raises or clears the mission's holds (estimator lost, beacon gone, a controller silent) and
   its faults (controller status, low battery, the loop itself losing its rate);
3. steps the mission, limits and mixes (v, ω) to QPPS and hands each controller its set-point
   — or cuts the motors (e-stop, fault, a controller gone, shutting down);
4. pings the systemd watchdog (only while every device task makes progress), publishes to the
   link's sink, hands progress to the journal, and logs the tick to the capture.

It computes with the nominal tick time, never the time it woke up, so a replay on a virtual
clock reproduces every command. Whatever ends the process — SIGTERM/SIGINT (exit 0), an
unhandled error (exit 1) — the motors are commanded to zero first; and should the process die
without that, the controllers' serial timeout (set at connection) stops them.
"""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import math
import os
import signal
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from raptor.config import Config
from raptor.mission.controller import STILL
from raptor.mission.journal import Journal, JournalEntry
from raptor.mission.machine import ACTIVE, MissionMachine, State, Transition
from raptor.plan import Plan, plan_hash
from raptor.runtime.api import NullSink, TelemetrySink
from raptor.runtime.devices import HedgehogDevice, RoboclawDevice
from raptor.runtime.mixing import Mixer
from raptor.runtime.notify import Notifier, WatchdogPacer
from raptor.runtime.safety import BatteryMonitor, LoopTiming, OverrunMonitor, status_fault

log = logging.getLogger("raptor.runtime")

#: a device task that has not gone round its loop for this long (loop seconds) is wedged
DEVICE_STALL_S = 2.0
SHUTDOWN_STOP_TIMEOUT_S = 0.5
#: a first beacon fix this close to the journal's last pose — beyond the distance the robot can
#: have coasted after the journal was written (until its controllers' serial timeout stopped
#: it) — means "the robot did not move"
RESTART_POSE_TOLERANCE_M = 0.15


class _Shutdown(Exception):
    """Raised inside the TaskGroup to end it on SIGTERM/SIGINT."""


class Runtime:
    """``await Runtime(config, ...).run()`` → exit code. See the module docstring.

    ``plan``: the current plan at start-up (else the last uploaded one from the state
    directory); ``start``: start it as soon as the first pose exists. ``recorder`` (optional):
    a started capture recorder, a :class:`drivers.transport.Tap` with ``log_json(topic, obj,
    t_s)`` and ``set_device_info`` (``request_flush`` is used when it has one); its owner
    closes it.
    ``link``: a :class:`raptor.runtime.api.RobotLink`, or ``None`` to build one from the
    config (none when ``[link] enabled = false``).

    For replay: ``transport_factory(port, path, baudrate)`` gives each device's transport
    (ports ``roboclaw_front``, ``roboclaw_back``, ``hedgehog``) instead of opening ``path``, and
    ``tick_times`` are the ticks to run (the recorded ``/tick`` ``nominal_s``, or
    ``(nominal_s, start_s - nominal_s[, waited])`` to replay when each ran, overruns too); after
    the last one no tick runs, and the caller requests the shutdown when the recorded one acted.
    """

    def __init__(self, config: Config, *, notifier: Notifier | None = None,
                 plan: Plan | None = None, start: bool = False, recorder: Any = None,
                 link: Any = None, journal_fsync: bool = True,
                 transport_factory: Callable[[str, str, int], Any] | None = None,
                 tick_times: Sequence[float | tuple[float, float]] | None = None) -> None:
        self.cfg = config
        self.transport_factory = transport_factory
        self.tick_times = tick_times
        self.notifier = notifier or Notifier()
        self.recorder = recorder
        self.link = link
        self.sink: TelemetrySink = NullSink()
        self.start_at_first_pose = start
        self.state_dir = Path(config.mission.state_dir)
        self.journal = Journal(self.state_dir / "journal.json", fsync=journal_fsync)
        self.plans: dict[str, Plan] = {}
        self.plan: Plan | None = plan or self._stored_plan()
        if self.plan is not None:
            self.plans[plan_hash(self.plan)] = self.plan
        self.mixer = Mixer(config.geometry, config.limits)
        self.period_s = 1.0 / config.control.rate_hz
        self.timing = LoopTiming(self.period_s)
        self.overrun = OverrunMonitor(self.period_s, config.limits.max_overrun_s)
        self.batteries = {rc.name: BatteryMonitor(config.limits.battery_cutoff_v,
                                                  config.limits.battery_cutoff_delay_s)
                          for rc in config.devices.roboclaws}
        self.mission = MissionMachine(config.control, config.limits,
                                      auto_resume=config.mission.auto_resume,
                                      on_transition=self._on_transition)
        self.estimator: Any = None
        self.estimate: Any = None
        self.roboclaws: list[RoboclawDevice] = []
        self._device_tasks: list[asyncio.Task] = []
        self.hedgehog: HedgehogDevice = self._build_devices()
        self.ready_sent = False
        self.shutting_down = False
        self.exit_reason = ""
        self.watchdog = WatchdogPacer(self.notifier.watchdog_s)
        self.watchdog_pings = 0
        self._shutdown = asyncio.Event()
        self._journal_wake = asyncio.Event()
        self._journal_pending: JournalEntry | None = None
        self.journal_errors = 0
        self._journal_lock = asyncio.Lock()
        self._journal_key: tuple | None = None
        self._journal_t = -math.inf
        self._published: dict[str, float] = {}
        self._state_dirty = True
        self._last_wheel_t = -math.inf
        self._last_fix_rx_s = -math.inf
        self._now = 0.0
        self._tick_no = 0
        self._tick_waited = True

    # ---- building -------------------------------------------------------------------------

    def _stored_plan(self) -> Plan | None:
        from raptor.errors import PlanError
        from raptor.plan import load_plan

        path = self.cfg.mission.plan_path or str(self.state_dir / "plan.json")
        if not os.path.exists(path):
            return None
        try:
            return load_plan(path)
        except PlanError as exc:
            log.warning("ignoring the stored plan: %s", exc)
            return None

    def _transport(self, path: str, baudrate: int, name: str) -> Any:
        from drivers.transport import TappedTransport, open_transport

        if self.transport_factory is not None:
            transport = self.transport_factory(name, path, baudrate)
        else:
            transport = open_transport(path, baudrate, name=name)
        if self.recorder is not None:
            transport = TappedTransport(transport, self.recorder, port=name)
        return transport

    def _build_devices(self) -> HedgehogDevice:
        from drivers.marvelmind import MarvelmindReader
        from drivers.roboclaw import RoboclawClient
        from raptor.estimation import DeviceClockAligner

        for rc in self.cfg.devices.roboclaws:
            client = RoboclawClient(self._transport(rc.path, rc.baudrate, rc.name),
                                    address=rc.address, baudrate=rc.baudrate,
                                    retries=rc.retries, margin_s=rc.reply_margin_s, name=rc.name)
            dev = RoboclawDevice(rc, client, self.mixer, self.cfg.control.status_period_s,
                                 self.cfg.limits.device_timeout_s, self.period_s)
            if self.recorder is not None:
                dev.on_configured = self._record_device_info
            self.roboclaws.append(dev)
        hh = self.cfg.devices.hedgehog
        reader = MarvelmindReader(self._transport(hh.path, hh.baudrate, "hedgehog"),
                                  name="hedgehog")
        heading_mode = getattr(self.cfg.estimator, "heading_mode", None)
        return HedgehogDevice(hh, reader, DeviceClockAligner(latency_s=hh.latency_s),
                              DeviceClockAligner(latency_s=0.0),
                              use_heading=getattr(heading_mode, "value", "off") != "off")

    def _record_device_info(self, dev: RoboclawDevice) -> None:
        self.recorder.set_device_info(dev.name, firmware=dev.firmware,
                                      serial_timeout_s=dev.serial_timeout_set_s,
                                      battery_v=dev.battery_v)

    def _build_link(self) -> None:
        if self.link is None and self.cfg.link.enabled:
            try:
                from raptor.link.robot import make_robot_link
            except ModuleNotFoundError as exc:
                log.warning("link disabled: %s", exc)
                return
            self.link = make_robot_link(self.cfg.link)
        if self.link is not None:
            self.sink = self.link

    # ---- the supervisor -------------------------------------------------------------------

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        if self.recorder is not None and self.plan is not None:
            self.recorder.log_json("/plan", {"plan": self.plan.to_json(),
                                             "start": self.start_at_first_pose}, loop.time())
        self._build_link()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self.request_shutdown, sig.name)
        # everything built so far (modules, numpy, the estimator's tables) lives for the whole
        # run: keep it out of the collector's full passes, which would otherwise stall ticks
        gc.collect()
        gc.freeze()
        code = 0
        try:
            async with asyncio.TaskGroup() as tg:
                self._device_tasks = [tg.create_task(dev.run(), name=dev.name)
                                      for dev in self.roboclaws]
                tg.create_task(self.hedgehog.run(), name="hedgehog")
                tg.create_task(self._journal_task(), name="journal")
                if self.link is not None:
                    tg.create_task(self._link_task(), name="link")
                tg.create_task(self._control_loop(), name="control")
                tg.create_task(self._until_shutdown(), name="shutdown")
        except* _Shutdown:
            code = 0
        except* Exception as group:
            for exc in group.exceptions:
                log.critical("unhandled error, stopping the motors: %r", exc, exc_info=exc)
            self.exit_reason = f"unhandled error: {group.exceptions[0]!r}"
            self._shutdown.set()
            self.notifier.stopping(f"stopping: {self.exit_reason}")
            code = 1
        finally:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(sig)
            await self._stop_motors()
            self.notifier.close()
            gc.unfreeze()
        log.info("exit %d (%s)", code, self.exit_reason)
        return code

    def request_shutdown(self, reason: str = "shutdown requested") -> None:
        if not self._shutdown.is_set():
            self.exit_reason = reason
            self._shutdown.set()

    async def _until_shutdown(self) -> None:
        await self._shutdown.wait()
        # the moment the shutdown acts (a loop iteration after the request): the device tasks
        # and the control loop key off it, so a replay that requests it then does the same
        self.shutting_down = True
        if self.recorder is not None:
            self.recorder.log_json("/shutdown", {"reason": self.exit_reason},
                                   asyncio.get_running_loop().time())
        log.info("%s: stopping the motors", self.exit_reason)
        self.notifier.stopping(f"stopping: {self.exit_reason}")
        for dev in self.roboclaws:
            dev.finish()
        # each device task sends its last stop and returns, rather than being cancelled
        # mid-transaction; a wedged one is cancelled after the timeout, counted from this
        # moment — not from after the journal write, whose thread and fsync take a time no
        # capture holds (a replay could not cancel at the recorded moment)
        try:
            async with asyncio.timeout(SHUTDOWN_STOP_TIMEOUT_S):
                await asyncio.gather(*self._device_tasks, return_exceptions=True)
        except TimeoutError:
            log.warning("device tasks did not finish within %.1f s", SHUTDOWN_STOP_TIMEOUT_S)
        await self._journal_final()
        raise _Shutdown(self.exit_reason)

    async def _journal_final(self) -> None:
        """The last progress and pose, so a restart resumes from exactly here (after any
        write in flight, so nothing older lands on top of it)."""
        p = self.mission.progress()
        if p.plan_id is not None:
            e = self.estimate
            pose = None if e is None else (e.x_m, e.y_m, e.yaw_rad)
            self._journal_pending = None
            async with self._journal_lock:
                await self._write_journal(JournalEntry.from_progress(p, self._now, pose))

    async def _stop_motors(self) -> None:
        """Zero speed on every controller directly (their tasks are gone by now); a port that
        looks lost is reopened once for it."""
        from drivers.roboclaw import RoboclawPortLost

        for dev in self.roboclaws:
            for attempt in range(2):
                try:
                    async with asyncio.timeout(SHUTDOWN_STOP_TIMEOUT_S):
                        if attempt:
                            await asyncio.sleep(dev.client.reconnect_interval_s)
                            await dev.client.reconnect()
                        await dev.client.stop()
                    break
                except RoboclawPortLost as exc:
                    if attempt:
                        log.warning("%s: could not send stop at shutdown: %r", dev.name, exc)
                except Exception as exc:
                    log.warning("%s: could not send stop at shutdown: %r", dev.name, exc)
                    break
            try:
                await dev.client.close()
            except Exception as exc:
                log.warning("%s: close: %r", dev.name, exc)

    async def _link_task(self) -> None:
        """The link never takes the robot down: it is restarted after a failure."""
        while True:
            try:
                await self.link.run(self)
                return
            except Exception as exc:
                log.error("link failed, restarting in 1 s: %r", exc, exc_info=exc)
                await asyncio.sleep(1.0)

    async def _journal_task(self) -> None:
        """Writes the latest progress. The write and its fsyncs run in a worker thread: files
        have no non-blocking I/O, and an SD card's fsync can take tens of milliseconds, which
        must not delay a control tick. Only one write is in flight; newer progress replaces
        older progress that was not written yet."""
        while True:
            await self._journal_wake.wait()
            self._journal_wake.clear()
            entry, self._journal_pending = self._journal_pending, None
            if entry is not None:
                async with self._journal_lock:
                    await self._write_journal(entry)

    async def _write_journal(self, entry: JournalEntry) -> None:
        try:
            await asyncio.to_thread(self.journal.write, entry)
        except OSError as exc:
            self.journal_errors += 1
            log.error("journal write failed: %s", exc)

    # ---- the control loop -----------------------------------------------------------------

    async def _control_loop(self) -> None:
        if self.tick_times is not None:
            await self._replay_ticks(self.tick_times)
            return
        loop = asyncio.get_running_loop()
        period = self.period_s
        t_next = loop.time()
        while True:
            now = loop.time()
            # a tick already due runs at once, letting no device task in between (one that
            # was to take the previous set-point takes this one): /tick logs whether the loop
            # ``waited``, and replay does the same
            self._tick_waited = now < t_next
            if self._tick_waited:
                await asyncio.sleep(t_next - now)
                now = loop.time()
            if self.shutting_down:
                return  # no tick after a shutdown request: the device tasks stop the motors
            late = now - t_next
            missed = math.floor(late / period) if late > period else 0
            t_nom = t_next + missed * period
            self.timing.record(now - t_nom, missed, now)
            self._tick(t_nom, late, period * (missed + 1), now)
            t_next = t_nom + period

    async def _replay_ticks(self, times: Sequence[float | tuple]) -> None:
        """Ticks on a recorded schedule: each item a nominal time, or (nominal time, how late
        the recorded tick ran[, whether the loop waited for it]) — then it runs that late
        again, so overruns replay too, and a tick that did not wait runs right after the
        previous one without yielding, as it did."""
        loop = asyncio.get_running_loop()
        period = self.period_s
        last: float | None = None
        for item in times:
            t_nom, late, waited = (item, 0.0, True) if not isinstance(item, tuple) else (
                (*item, True) if len(item) == 2 else item)
            now = loop.time()
            if waited:
                await asyncio.sleep(max(0.0, t_nom + late - now))
            if self.shutting_down:
                return
            wake = t_nom + late
            gap = period if last is None else t_nom - last
            missed = max(0, round(gap / period) - 1)
            # computed as the live loop computes them: dt = t_nom - last is off by float
            # rounding (1e-12 s), which the rate limiters turn into commands that differ in the
            # last bit; late is measured from the tick that was scheduled
            self._tick_waited = waited
            self.timing.record(wake - t_nom, missed, wake)
            self._tick(t_nom, wake - (t_nom if last is None else last + period),
                       period * (missed + 1), wake)
            last = t_nom
        # no tick after the recorded ones: the replay requests the shutdown at the recorded
        # moment, which a stalled recording reached later than the next tick was due

    def _tick(self, t: float, late_s: float, dt_s: float, wake_s: float) -> None:
        self._now = t
        self._tick_no += 1
        self._feed(t)
        if self.estimator is None:
            self._maybe_first_pose(t)
        est = self.estimate = self.estimator.estimate(t) if self.estimator else None
        self._update_holds(t, est)
        self._update_faults(t, late_s, wake_s)
        cmd = self.mission.step(t, est) if est is not None else STILL
        silent = [d for d in self.roboclaws if not self._answering(d, t)]
        cut = self.mission.motors_cut or self.shutting_down or bool(silent)
        if cut:
            self.mixer.reset()
            for dev in self.roboclaws:
                dev.cut()
            out = STILL
        else:
            out = self.mixer.limit(cmd, dt_s)
            wheels = self.mixer.wheels(out)
            for dev in self.roboclaws:
                dev.command(*self.mixer.qpps(wheels, dev.cfg))
        self._watchdog(t)
        self._publish(t, est)
        self._journal_progress(t)
        if self.recorder is not None:
            self.recorder.log_json("/tick", {
                "n": self._tick_no, "nominal_s": t, "t_s": t, "start_s": wake_s, "late_s": late_s,
                "pose": None if est is None else [est.x_m, est.y_m, est.yaw_rad],
                "end_s": asyncio.get_running_loop().time(), "overrun": late_s > self.period_s,
                "state": self.mission.state.value, "v_m_s": out.v_m_s,
                "omega_rad_s": out.omega_rad_s, "cut": cut, "waited": self._tick_waited}, t)

    def _answering(self, dev: RoboclawDevice, t: float) -> bool:
        return dev.ready_at(t) and dev.silent_for(t) <= self.cfg.limits.device_timeout_s

    def _feed(self, t: float) -> None:
        """Every measurement stamped at or before ``t``, in time order, to the estimator."""
        taken = self.hedgehog.take(t)
        items: list[tuple[float, str, tuple]] = [(m.t_s, m.kind, m.values) for m in taken]
        fixes = [m.rx_t_s for m in taken if m.kind == "beacon"]
        if fixes:
            self._last_fix_rx_s = max(self._last_fix_rx_s, *fixes)
        readings = [d.reading_at(t) for d in self.roboclaws]
        if all(r is not None for r in readings) and all(d.ready_at(t) for d in self.roboclaws):
            t_w = max(r.t_s for r in readings)  # type: ignore[union-attr]
            if self._last_wheel_t < t_w <= t:
                front, back = readings
                counts = (front.left_counts, front.right_counts,  # type: ignore[union-attr]
                          back.left_counts, back.right_counts)  # type: ignore[union-attr]
                items.append((t_w, "wheels", counts))
                self._last_wheel_t = t_w
        if self.estimator is None:
            return
        items.sort(key=lambda i: i[0])
        headings = {values[1]: values[0] for _, kind, values in items if kind == "heading"}
        for t_m, kind, values in items:
            if kind == "wheels":
                self.estimator.on_wheels(t_m, values)
            elif kind == "imu":
                # the fused heading of the same IMU sample (same device time), when used
                self.estimator.on_imu(t_m, values[0], headings.get(values[1]))
            elif kind == "beacon":
                self.estimator.on_beacon(t_m, values[0], values[1])

    def _maybe_first_pose(self, t: float) -> None:
        """Once both controllers answered and a beacon fix exists: start the estimator there,
        tell systemd we are ready, and resume or start the mission if asked to."""
        fix = self.hedgehog.first_fix
        if (fix is None or fix.rx_t_s > t or fix.t_s > t
                or not all(d.ready_at(t) for d in self.roboclaws)):
            return
        from raptor.estimation import PoseEstimator

        yaw = self._restart_yaw(fix.values)
        if yaw is None:
            yaw = self.cfg.mission.initial_yaw_rad
        lx, ly = self.cfg.estimator.beacon_lever_arm_m
        x = fix.values[0] - (math.cos(yaw) * lx - math.sin(yaw) * ly)
        y = fix.values[1] - (math.sin(yaw) * lx + math.cos(yaw) * ly)
        self.estimator = PoseEstimator(self.cfg.estimator, t, (x, y, yaw))
        log.info("first pose (%.3f, %.3f, %.3f rad); ready", x, y, yaw)
        self.ready_sent = True
        self.notifier.ready(self._status_text())
        self._auto_start(t)

    def _restart_yaw(self, fix_xy: tuple[float, ...]) -> float | None:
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
        if math.dist(entry.pose[:2], fix_xy[:2]) > RESTART_POSE_TOLERANCE_M + coast_m:
            return None
        log.info("heading %.3f rad from the journal (robot where it was left)", entry.pose[2])
        return entry.pose[2]

    def _auto_start(self, t: float) -> None:
        if self.plan is None:
            return
        pid = plan_hash(self.plan)
        entry = self.journal.load(pid) if self.cfg.mission.resume_after_restart else None
        resumable = entry is not None and entry.state in (
            {s.value for s in ACTIVE} | {State.PAUSED.value})
        if resumable:
            assert entry is not None
            log.info("resuming plan %s after a restart at motion %d (rows done: %s)", pid,
                     entry.resume_index, list(entry.rows_completed))
            self.mission.start(self.plan, t, resume_index=entry.resume_index,
                               rows_completed=entry.rows_completed)
        elif self.start_at_first_pose:
            self.journal.discard()
            self.mission.start(self.plan, t)

    def _update_holds(self, t: float, est: Any) -> None:
        m = self.mission
        if est is not None:
            lost = est.health.value == "lost"
            m.set_hold("estimator", f"estimator lost (position sigma {est.position_sigma_m:.2f}"
                       " m)" if lost else None, t)
        age = t - self._last_fix_rx_s
        m.set_hold("beacon", f"no beacon fix for {age:.1f} s"
                   if age > self.cfg.mission.beacon_timeout_s else None, t)
        for dev in self.roboclaws:
            reason = None if self._answering(dev, t) else \
                f"{dev.name} not answering ({dev.last_error or 'not connected'})"
            m.set_hold(f"device:{dev.name}", reason, t)

    def _update_faults(self, t: float, late_s: float, wake_s: float) -> None:
        reasons = []
        # a late loop loses control only of a mission under way: before it starts and after
        # it is done the motors are commanded to zero (overruns are still counted)
        if ((r := self.overrun.update(wake_s, late_s)) is not None
                and self.mission.state not in (State.IDLE, State.DONE)):
            reasons.append(r)
        for dev in self.roboclaws:
            if (dev.status is not None and dev.status_t_s <= t
                    and (r := status_fault(dev.name, dev.status))):
                reasons.append(r)
            if dev.battery_t_s is not None and dev.battery_v is not None and dev.battery_t_s <= t:
                r = self.batteries[dev.name].update(dev.battery_t_s, dev.battery_v)
                if r is not None:
                    reasons.append(f"{dev.name}: {r}")
        if reasons and self.mission.state not in (State.FAULT, State.ESTOP):
            log.error("fault: %s", "; ".join(reasons))
            self.mission.fault(t, reasons[0])

    def _watchdog(self, t: float) -> None:
        if not self.watchdog.due(t):
            return
        progressing = all(d.heartbeat_s is not None and t - d.heartbeat_s < DEVICE_STALL_S
                          for d in self.roboclaws)
        progressing = progressing and self.hedgehog.alive
        if progressing and self.ready_sent:
            self.notifier.watchdog()
            self.watchdog_pings += 1
            self.watchdog.pinged(t)

    # ---- mission events, journal, publishing ----------------------------------------------

    def _on_transition(self, tr: Transition) -> None:
        self._state_dirty = True
        self.notifier.status(self._status_text())
        if self.recorder is not None:
            self.recorder.log_json("/mission/state", {
                "state": tr.state.value, "previous": tr.previous.value, "reason": tr.reason,
                "row": self.mission.progress().row}, tr.t_s)
            flush = getattr(self.recorder, "request_flush", None)
            if flush is not None:
                flush()  # a mission event is worth writing out now

    def _status_text(self) -> str:
        p = self.mission.progress()
        row = f", row {p.row}/{p.n_rows}" if p.row is not None else ""
        return f"{p.state.value}{row}: {p.reason}"

    def _journal_progress(self, t: float) -> None:
        p = self.mission.progress()
        if p.plan_id is None:
            return
        key = (p.state, p.motion_index, p.rows_completed, p.resume_index)
        moving = self.mission.state in ACTIVE
        if key != self._journal_key or (
                moving and t - self._journal_t >= self.cfg.mission.journal_period_s):
            self._journal_key, self._journal_t = key, t
            e = self.estimate
            pose = None if e is None else (e.x_m, e.y_m, e.yaw_rad)
            self._journal_pending = JournalEntry.from_progress(p, t, pose)
            self._journal_wake.set()

    def _due(self, name: str, t: float, rate_hz: float) -> bool:
        if t - self._published.get(name, -math.inf) >= 1.0 / rate_hz - 1e-9:
            self._published[name] = t
            return True
        return False

    def pose_dict(self, t: float) -> dict[str, Any] | None:
        e = self.estimate
        if e is None:
            return None
        return {"t_s": t, "x_m": e.x_m, "y_m": e.y_m, "yaw_rad": e.yaw_rad, "v_m_s": e.v_m_s,
                "omega_rad_s": e.omega_rad_s, "position_sigma_m": e.position_sigma_m,
                "health": e.health.value}

    def state_dict(self, t: float) -> dict[str, Any]:
        p = self.mission.progress()
        return {"t_s": t, "state": p.state.value, "reason": p.reason, "plan_id": p.plan_id,
                "motion_index": p.motion_index, "n_motions": p.n_motions, "row": p.row,
                "n_rows": p.n_rows, "distance_along_row_m": p.distance_along_row_m,
                "rows_completed": list(p.rows_completed)}

    def health_dict(self, t: float) -> dict[str, Any]:
        e = self.estimate
        estimator = {"health": None if e is None else e.health.value,
                     "position_sigma_m": None if e is None else e.position_sigma_m,
                     "beacon_age_s": _finite(t - self._last_fix_rx_s)}
        if self.estimator is not None:
            estimator["counters"] = self.estimator.stats
        devices = {d.name: d.snapshot(t) for d in self.roboclaws}
        devices["hedgehog"] = self.hedgehog.snapshot(t)
        fault = self.mission.reason if self.mission.state is State.FAULT else None
        return {"t_s": t, "estimator": estimator, "devices": devices,
                "holds": list(self.mission.holds.values()), "fault": fault}

    def telemetry_dict(self, t: float) -> dict[str, Any]:
        return {
            "t_s": t,
            "battery_v": {d.name: d.battery_v for d in self.roboclaws},
            "currents_a": {d.name: d.currents_a and list(d.currents_a) for d in self.roboclaws},
            "temperature_c": {d.name: d.temperature_c for d in self.roboclaws},
            "drivers": {**{d.name: d.client.stats.as_dict() for d in self.roboclaws},
                        "hedgehog": dict(self.hedgehog.reader.stats)},
            "estimator": None if self.estimator is None else self.estimator.stats,
            "loop": self.timing.as_dict(),
            "notify": {"sent": self.notifier.sent, "errors": self.notifier.errors,
                       "watchdog_pings": self.watchdog_pings},
        }

    def status_dict(self) -> dict[str, Any]:
        t = self._now
        return self.state_dict(t) | {"pose": self.pose_dict(t), "health": self.health_dict(t)}

    def _publish(self, t: float, est: Any) -> None:
        link = self.cfg.link
        if est is not None and self._due("pose", t, link.pose_rate_hz):
            pose = self.pose_dict(t)
            self.sink.publish_pose(pose)  # type: ignore[arg-type]
            if self.recorder is not None:
                self.recorder.log_json("/pose", pose, t)
        if self._state_dirty or self._due("state", t, link.state_rate_hz):
            self._state_dirty = False
            self.sink.publish_state(self.state_dict(t))
        if self._due("telemetry", t, link.telemetry_rate_hz):
            self.sink.publish_health(self.health_dict(t))
            self.sink.publish_telemetry(self.telemetry_dict(t))

    # ---- commands (the link's seam) -------------------------------------------------------

    async def handle_command(self, verb: str, args: dict[str, Any]) -> dict[str, Any]:
        from raptor.runtime.commands import dispatch

        reply = dispatch(self, verb, args)
        if verb == "estop":
            timeout_s = self.cfg.limits.device_timeout_s
            acked = await asyncio.gather(*(d.wait_stopped(timeout_s) if d.ready
                                           else _false() for d in self.roboclaws))
            reply = {**reply, "motors_stopped": all(acked)}
        if self.recorder is not None:
            self.recorder.log_json("/cmd", {"verb": verb, "args": args, "reply": reply},
                                   asyncio.get_running_loop().time())
        return reply

    def store_plan(self, plan: Plan) -> str:
        """Keep ``plan`` as the current one, also on disk for a restart; returns its id."""
        pid = plan_hash(plan)
        self.plans[pid] = self.plan = plan
        self.state_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.state_dir / "plan.json.tmp"
        tmp.write_text(json.dumps(plan.to_json()))
        tmp.replace(self.state_dir / "plan.json")
        return pid


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


async def _false() -> bool:
    """A controller that is not connected cannot acknowledge a stop (its own serial timeout
    stops its motors)."""
    return False
