"""The supervisor: one asyncio process that owns the robot — the shell around the control core.

Under one TaskGroup: an owner task per device (front and back RoboClaw, the hedgehog), the
fixed-rate control loop, the journal writer and the link it was handed. At every nominal tick
``t`` (``rate_hz``, :mod:`raptor.runtime.schedule`) the shell reads what the devices know and
the control core (:class:`raptor.runtime.core.ControlCore`, no I/O) does steps 1–3:

1. feeds the estimator every measurement stamped at or before ``t`` (encoders of both
   controllers, IMU, beacon fixes), in time order, and takes the estimate at ``t``;
2. raises or clears the mission's holds (estimator lost, beacon gone, a controller silent) and
   its faults (controller status, low battery, the loop itself losing its rate);
3. steps the mission, limits and mixes (v, ω) to QPPS and hands each controller its set-point
   — or cuts the motors (e-stop, fault, a controller gone, shutting down);
4. the shell carries it out: set-points or cuts to the device tasks, pings the systemd watchdog
   (only while every device task makes progress), publishes to the link's sink
   (:mod:`raptor.runtime.telemetry`), hands progress to the journal writer, and logs the tick
   to the recorder.

A replan after a blocked robot's back-off is the shell's too, off the tick: the core's output
carries the request (:attr:`TickOutput.replan`), a task of the TaskGroup works it out in a
worker thread (the planner service over the link, then the local replan:
:func:`raptor.runtime.blocked_replan.run_replan`) while the robot holds still, and the next tick
after it is done hands the result to the core (recorded on ``/replan`` with that tick's number,
so a replay — given ``replan_results`` — hands it in at the same tick).

It computes with the nominal tick time, never the time it woke up, so a replay on a virtual
clock reproduces every command. Whatever ends the process — SIGTERM/SIGINT (exit 0), an
unhandled error (exit 1) — the motors are commanded to zero first; and should the process die
without that, the controllers' serial timeout (set at connection) stops them.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import os
import signal
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from drivers.transport import TappedTransport, Transport, open_transport
from raptor.config import Config
from raptor.estimation import PoseEstimator
from raptor.mission.journal import Journal, JournalEntry
from raptor.mission.machine import MissionMachine
from raptor.plan import Plan
from raptor.runtime.api import NullSink, RobotLink, TelemetrySink
from raptor.runtime.blocked_replan import (
    PlannerClient,
    ReplanRequest,
    ReplanResult,
    run_replan,
)
from raptor.runtime.commands import dispatch
from raptor.runtime.core import ControlCore, ControllerInput, TickOutput, TransitionEvent
from raptor.runtime.devices import HedgehogDevice, RoboclawDevice
from raptor.runtime.energy_watch import motion_json
from raptor.runtime.notify import Notifier, WatchdogPacer
from raptor.runtime.recorder import NullRecorder, Recorder
from raptor.runtime.safety import LoopTiming
from raptor.runtime.schedule import Tick, TickTime, live_ticks, recorded_ticks
from raptor.runtime.telemetry import Devices, Publisher, status_dict

log = logging.getLogger("raptor.runtime")

#: a device task that has not gone round its loop for this long (loop seconds) is wedged
DEVICE_STALL_S = 2.0
SHUTDOWN_STOP_TIMEOUT_S = 0.5

#: ``transport_factory(port, path, baudrate)``: each device's transport, for replay
TransportFactory = Callable[[str, str, int], Transport]


class _Shutdown(Exception):
    """Raised inside the TaskGroup to end it on SIGTERM/SIGINT."""


class Runtime:
    """``await Runtime(config, ...).run()`` → exit code. See the module docstring; what the
    robot decides is :attr:`core`'s (:class:`raptor.runtime.core.ControlCore`), the I/O is this
    shell's.

    ``plan``: the current plan at start-up (else the last uploaded one from the state
    directory); ``start``: start it as soon as the first pose exists. ``recorder`` (optional):
    a started :class:`raptor.runtime.recorder.Recorder`; its owner closes it. ``link``: a
    :class:`raptor.runtime.api.RobotLink` its owner built (``raptor.programs.run`` builds the
    Zenoh one from ``[link]``), or ``None`` for none.

    For replay: ``transport_factory(port, path, baudrate)`` gives each device's transport
    (ports ``roboclaw_front``, ``roboclaw_back``, ``hedgehog``) instead of opening ``path``, and
    ``tick_times`` are the ticks to run (the recorded ``/tick`` ``nominal_s``, or
    ``(nominal_s, start_s - nominal_s[, waited])`` to replay when each ran, overruns too); after
    the last one no tick runs, and the caller requests the shutdown when the recorded one acted.
    ``tap_transports=False``: the recorder gets the decoded channels but no bytes (a replay's
    transports see every byte already; tapping them costs a call per read and write).
    ``replan_results``: the recorded ``/replan`` results by tick number (a replay): handed to
    the core at those ticks instead of replanning.

    A link that can ask the planner service (:class:`raptor.runtime.blocked_replan.
    PlannerClient`, the Zenoh link) is the one a blocked robot's replan asks first.
    """

    def __init__(self, config: Config, *, notifier: Notifier | None = None,
                 plan: Plan | None = None, start: bool = False,
                 recorder: Recorder | None = None, link: RobotLink | None = None,
                 journal_fsync: bool = True, transport_factory: TransportFactory | None = None,
                 tick_times: Sequence[TickTime] | None = None,
                 tap_transports: bool = True,
                 replan_results: dict[int, ReplanResult] | None = None) -> None:
        self.cfg = config
        self.transport_factory = transport_factory
        self.tick_times = tick_times
        self.notifier = notifier or Notifier()
        self.recording = recorder is not None
        self.tapping = self.recording and tap_transports
        self.recorder: Recorder = recorder if recorder is not None else NullRecorder()
        self.link = link
        self.sink: TelemetrySink = link if link is not None else NullSink()
        self.state_dir = Path(config.mission.state_dir)
        self.journal = Journal(self.state_dir / "journal.json", fsync=journal_fsync)
        self.core = ControlCore(config, self.journal, plan=plan or self._stored_plan(),
                                start_at_first_pose=start)
        if self.core.plan is not None:  # the exact bed check is long: before the loop runs
            self.core.ceiling.precheck(self.core.plan)
        self.period_s = self.core.period_s
        self.publisher = Publisher(config.link, self.sink, self.recorder)
        self.roboclaws: list[RoboclawDevice] = []
        self._device_tasks: list[asyncio.Task[None]] = []
        self.hedgehog: HedgehogDevice = self._build_devices()
        self.devices = Devices(self.roboclaws, self.hedgehog)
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
        self._waiting_text = ""
        self.planner: PlannerClient | None = link if isinstance(link, PlannerClient) else None
        self.replan_results = replan_results
        self._replan_done: ReplanResult | None = None
        self._tg: asyncio.TaskGroup | None = None

    # the core's parts that tests and the benches read
    @property
    def mission(self) -> MissionMachine:
        return self.core.mission

    @property
    def estimator(self) -> PoseEstimator | None:
        return self.core.estimator

    @property
    def timing(self) -> LoopTiming:
        return self.core.timing

    @property
    def plans(self) -> dict[str, Plan]:
        return self.core.plans

    @property
    def replanning(self) -> bool:
        """A blocked robot's replan is due or under way (it holds still, paused, meanwhile)."""
        return self.core.replan_waiting is not None or self.core.blocked.pending_replan is not None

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

    def _transport(self, path: str, baudrate: int, name: str) -> Transport:
        if self.transport_factory is not None:
            transport = self.transport_factory(name, path, baudrate)
        else:
            transport = open_transport(path, baudrate, name=name)
        if self.tapping:
            transport = TappedTransport(transport, self.recorder, port=name)
        return transport

    def _build_devices(self) -> HedgehogDevice:
        from drivers.marvelmind import MarvelmindReader
        from drivers.roboclaw import RoboclawClient
        from raptor.estimation import DeviceClockAligner, HeadingMode

        for rc in self.cfg.devices.roboclaws:
            client = RoboclawClient(self._transport(rc.path, rc.baudrate, rc.name),
                                    address=rc.address, baudrate=rc.baudrate,
                                    retries=rc.retries, margin_s=rc.reply_margin_s, name=rc.name)
            dev = RoboclawDevice(rc, client, self.core.mixer, self.cfg.control.status_period_s,
                                 self.cfg.limits.device_timeout_s, self.period_s)
            if self.recording:
                dev.on_configured = self._record_device_info
            self.roboclaws.append(dev)
        hh = self.cfg.devices.hedgehog
        reader = MarvelmindReader(self._transport(hh.path, hh.baudrate, "hedgehog"),
                                  name="hedgehog")
        return HedgehogDevice(hh, reader, DeviceClockAligner(latency_s=hh.latency_s),
                              DeviceClockAligner(latency_s=0.0),
                              use_heading=self.cfg.estimator.heading_mode is not HeadingMode.OFF)

    def _record_device_info(self, dev: RoboclawDevice) -> None:
        self.recorder.set_device_info(dev.name, firmware=dev.firmware,
                                      serial_timeout_s=dev.serial_timeout_set_s,
                                      battery_v=dev.battery_v)

    # ---- the supervisor -------------------------------------------------------------------

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        log.info("robot %s starting (config %s)", self.cfg.robot_name, self.cfg.path)
        if self.core.plan is not None:
            self.recorder.log_json("/plan", {"plan": self.core.plan.to_json(),
                                             "start": self.core.start_at_first_pose},
                                   loop.time())
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self.request_shutdown, sig.name)
        # everything built so far (modules, numpy, the estimator's tables) lives for the whole
        # run: keep it out of the collector's full passes, which would otherwise stall ticks
        gc.collect()
        gc.freeze()
        code = 0
        try:
            async with asyncio.TaskGroup() as tg:
                self._tg = tg
                self._device_tasks = [tg.create_task(dev.run(), name=dev.name)
                                      for dev in self.roboclaws]
                tg.create_task(self.hedgehog.run(), name="hedgehog")
                tg.create_task(self._journal_task(), name="journal")
                if self.link is not None:
                    tg.create_task(self._link_task(self.link), name="link")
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
            self._tg = None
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
        entry = self.core.final_journal_entry()
        if entry is not None:
            self._journal_pending = None
            async with self._journal_lock:
                await self._write_journal(entry)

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

    async def _link_task(self, link: RobotLink) -> None:
        """The link never takes the robot down: it is restarted after a failure."""
        while True:
            try:
                await link.run(self)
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
        def stopping() -> bool:
            return self.shutting_down

        ticks = (live_ticks(self.period_s, stopping) if self.tick_times is None
                 else recorded_ticks(self.tick_times, self.period_s, stopping))
        async for tick in ticks:
            self.timing.record(tick.wake_s - tick.t_s, tick.missed, tick.wake_s)
            self._tick(tick)

    def _tick(self, tick: Tick) -> None:
        """Read what the devices know at the tick, run the core's tick, carry out its output."""
        t = tick.t_s
        inputs = [self._controller_input(d, t) for d in self.roboclaws]
        replanned = self._take_replan(self.core.tick_no + 1)
        out = self.core.tick(t, late_s=tick.late_s, dt_s=tick.dt_s, wake_s=tick.wake_s,
                             measurements=self.hedgehog.take(t), controllers=inputs,
                             waited=tick.waited, shutting_down=self.shutting_down,
                             replan_result=replanned)
        if replanned is not None:
            self.recorder.log_json("/replan", {"n": out.record.n,
                                               "result": replanned.to_json()}, t)
        if out.replan is not None and self.replan_results is None and self._tg is not None:
            self._tg.create_task(self._replan(out.replan), name="replan")
        if out.ready_status is not None:
            self.ready_sent = True
            self.notifier.ready(out.ready_status)
        elif not self.ready_sent:
            self._say_waiting(t)
        self._report(out.events)
        if out.setpoints is None:
            for dev in self.roboclaws:
                dev.cut()
        else:
            for dev, (m1, m2) in zip(self.roboclaws, out.setpoints, strict=True):
                dev.command(m1, m2)
        self._watchdog(t)
        self.publisher.publish(self.core, self.devices, self.notifier, self.watchdog_pings, t)
        self._hand_to_journal(out)
        if self.recording:
            for m in out.energy:
                self.recorder.log_json("/energy", {"motion": motion_json(m)}, t)
            self.recorder.log_json("/tick", out.record.to_json(
                asyncio.get_running_loop().time()), t)

    def _take_replan(self, n: int) -> ReplanResult | None:
        """The replan result for tick ``n``: the recorded one in a replay, else the worker's
        once it is done."""
        if self.replan_results is not None:
            return self.replan_results.get(n)
        done, self._replan_done = self._replan_done, None
        return done

    async def _replan(self, req: ReplanRequest) -> None:
        """The replan's work in a worker thread (CPU, and a blocking ask of the planner
        service that waits at most ``[blocked] replan_timeout_s``); the next tick hands the
        result to the core."""
        ask = self.planner.ask_replan if self.planner is not None else None
        self._replan_done = await asyncio.to_thread(run_replan, req, ask,
                                                    self.core.ceiling.check_plan)

    @staticmethod
    def _controller_input(dev: RoboclawDevice, t: float) -> ControllerInput:
        return ControllerInput(dev.name, dev.ready_at(t), dev.reading_at(t), dev.silent_for(t),
                               dev.last_error, dev.status, dev.status_t_s, dev.battery_v,
                               dev.battery_t_s, dev.take_energy(t))

    def _say_waiting(self, t: float) -> None:
        """Before READY=1, what the start-up waits for goes to systemd's STATUS= (shown by
        ``systemctl status``) whenever it changes; the device tasks log the reasons."""
        waiting = [f"{d.name} ({d.outage.reason or 'not configured yet'})"
                   for d in self.roboclaws if not d.ready_at(t)]
        if self.hedgehog.outage.down:
            waiting.append(f"hedgehog ({self.hedgehog.outage.reason})")
        elif self.hedgehog.fixes == 0:
            waiting.append("hedgehog (no valid fix yet)")
        elif self.core.start_fix is None:
            waiting.append("hedgehog (recent fixes do not agree on a position yet)")
        text = "waiting for " + ", ".join(waiting) if waiting else "waiting for a first pose"
        if text != self._waiting_text:
            self._waiting_text = text
            self.notifier.status(text)

    def _hand_to_journal(self, out: TickOutput) -> None:
        if out.journal is not None:
            self._journal_pending = out.journal
            self._journal_wake.set()

    def _report(self, events: Sequence[TransitionEvent]) -> None:
        """Mission transitions: to systemd's status line, the capture, the state topic."""
        for ev in events:
            tr = ev.transition
            self.publisher.state_dirty = True
            self.notifier.status(ev.status_text)
            if self.recording:
                self.recorder.log_json("/mission/state", {
                    "state": tr.state.value, "previous": tr.previous.value, "reason": tr.reason,
                    "row": ev.row}, tr.t_s)
                self.recorder.request_flush()  # a mission event is worth writing out now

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

    # ---- commands (the link's seam) -------------------------------------------------------

    def status_dict(self) -> dict[str, Any]:
        return status_dict(self.core, self.devices)

    def state_dict(self, t: float) -> dict[str, Any]:
        from raptor.runtime.telemetry import state_dict

        return state_dict(self.core, t)

    async def handle_command(self, verb: str, args: dict[str, Any]) -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        await self._precheck_plan(verb, args)
        try:
            reply = dispatch(self.core, verb, args, loop.time(), self.status_dict)
        finally:
            self._report(self.core.take_events())
        if verb == "estop":
            for dev in self.roboclaws:
                dev.cut()
            timeout_s = self.cfg.limits.device_timeout_s
            acked = await asyncio.gather(*(d.wait_stopped(timeout_s) if d.ready
                                           else _false() for d in self.roboclaws))
            reply = {**reply, "motors_stopped": all(acked)}
        self.recorder.log_json("/cmd", {"verb": verb, "args": args, "reply": reply},
                               loop.time())
        return reply


    async def _precheck_plan(self, verb: str, args: dict[str, Any]) -> None:
        """An uploaded plan parsed (with the bed it may carry) and checked against the bed in
        a worker thread — on a big bed that takes longer than many ticks; the command then
        finds both done (:meth:`raptor.runtime.ceiling.Ceiling.prepare_upload`)."""
        doc = args.get("plan") if verb in ("plan", "start") and isinstance(args, dict) else None
        if isinstance(doc, dict):
            await asyncio.to_thread(self.core.ceiling.prepare_upload, doc)


async def _false() -> bool:
    """A controller that is not connected cannot acknowledge a stop (its own serial timeout
    stops its motors)."""
    return False
