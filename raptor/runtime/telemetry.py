"""What the runtime publishes: the pose, state, health and telemetry dicts, and their rates.

The fields are documented in :mod:`raptor.runtime.api`. :class:`Publisher` decides, per tick,
what is due (``[link]`` rates; the state also on every mission transition) and hands it to the
:class:`~raptor.runtime.api.TelemetrySink`; the pose also goes to the recorder. The dicts are
built from the control core and the device tasks' counters, never by blocking.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from raptor.config import LinkConfig
from raptor.mission.machine import State
from raptor.runtime.api import NullSink, TelemetrySink
from raptor.runtime.core import ControlCore
from raptor.runtime.devices import HedgehogDevice, RoboclawDevice
from raptor.runtime.notify import Notifier
from raptor.runtime.recorder import Recorder


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def pose_dict(core: ControlCore, t: float) -> dict[str, Any] | None:
    e = core.estimate
    if e is None:
        return None
    return {"t_s": t, "x_m": e.x_m, "y_m": e.y_m, "yaw_rad": e.yaw_rad, "v_m_s": e.v_m_s,
            "omega_rad_s": e.omega_rad_s, "position_sigma_m": e.position_sigma_m,
            "health": e.health.value}


def state_dict(core: ControlCore, t: float) -> dict[str, Any]:
    """The state topic. ``cell``/``n_cells``/``cells_completed`` only for a plan with cells
    and ``battery_stop`` only while the battery policy's stop is pending or waited in, so a
    plan without cells publishes exactly the fields it did."""
    p = core.mission.progress()
    out: dict[str, Any] = {
        "t_s": t, "state": p.state.value, "reason": p.reason, "plan_id": p.plan_id,
        "motion_index": p.motion_index, "n_motions": p.n_motions, "row": p.row,
        "n_rows": p.n_rows, "distance_along_row_m": p.distance_along_row_m,
        "rows_completed": list(p.rows_completed)}
    if p.n_cells:
        out |= {"cell": p.cell, "n_cells": p.n_cells, "cells_completed": list(p.cells_completed)}
    if core.battery_stop is not None:
        out["battery_stop"] = {"stop_after": core.battery_stop.stop_after,
                               "reason": core.battery_stop.reason}
    return out


class Devices:
    """The device tasks, as telemetry reads them."""

    def __init__(self, roboclaws: Sequence[RoboclawDevice], hedgehog: HedgehogDevice) -> None:
        self.roboclaws = roboclaws
        self.hedgehog = hedgehog


def health_dict(core: ControlCore, devices: Devices, t: float) -> dict[str, Any]:
    e = core.estimate
    estimator: dict[str, Any] = {
        "health": None if e is None else e.health.value,
        "position_sigma_m": None if e is None else e.position_sigma_m,
        "beacon_age_s": _finite(t - core.last_fix_rx_s)}
    if core.estimator is not None:
        estimator["counters"] = core.estimator.stats
    devs = {d.name: d.snapshot(t) for d in devices.roboclaws}
    devs["hedgehog"] = devices.hedgehog.snapshot(t)
    fault = core.mission.reason if core.mission.state is State.FAULT else None
    return {"t_s": t, "estimator": estimator, "devices": devs,
            "holds": list(core.mission.holds.values()), "fault": fault,
            "blocked": blocked_dict(core)}


def blocked_dict(core: ControlCore) -> dict[str, Any]:
    """The blocked monitor's count, its detections, the obstacles marked (kept), the local
    replans after them and the row length and area they gave up (this run), and whether a
    replan is due or under way (``replanning``: the robot is paused for it, not for an
    operator)."""
    b = core.blocked
    return {"detections": b.detections,
            "replanning": core.replan_waiting is not None or b.pending_replan is not None,
            "events": [e.to_json() for e in b.events[-10:]],
            "obstacles": [o.to_json() for o in b.store.obstacles],
            "replans": [r.to_json() for r in b.replans[-10:]],
            "given_up_row_m": round(sum(r.given_up_row_m for r in b.replans), 3),
            "given_up_m2": round(sum(r.given_up_m2 or 0.0 for r in b.replans), 3)}


def telemetry_dict(core: ControlCore, devices: Devices, notifier: Notifier,
                   watchdog_pings: int, t: float) -> dict[str, Any]:
    rcs = devices.roboclaws
    return {
        "t_s": t,
        "battery_v": {d.name: d.battery_v for d in rcs},
        "currents_a": {d.name: d.currents_a and list(d.currents_a) for d in rcs},
        "temperature_c": {d.name: d.temperature_c for d in rcs},
        "drivers": {**{d.name: d.client.stats.as_dict() for d in rcs},
                    "hedgehog": dict(devices.hedgehog.reader.stats)},
        "estimator": None if core.estimator is None else core.estimator.stats,
        "energy": core.energy.as_dict(),
        "loop": core.timing.as_dict(),
        "notify": {"sent": notifier.sent, "errors": notifier.errors,
                   "watchdog_pings": watchdog_pings},
    }


def status_dict(core: ControlCore, devices: Devices) -> dict[str, Any]:
    """The ``status`` command's reply: the state, the pose and the health as published."""
    t = core.now_s
    return state_dict(core, t) | {"pose": pose_dict(core, t),
                                  "health": health_dict(core, devices, t),
                                  "energy": core.energy.as_dict()}


class Publisher:
    """Per tick: what is due, to the sink (and the pose to the recorder)."""

    def __init__(self, link: LinkConfig, sink: TelemetrySink, recorder: Recorder) -> None:
        self.link = link
        self.sink = sink
        self.recorder = recorder
        self.state_dirty = True
        self._published: dict[str, float] = {}
        self._blocked_sent = 0
        self._replans_sent = 0

    def _due(self, name: str, t: float, rate_hz: float) -> bool:
        if t - self._published.get(name, -math.inf) >= 1.0 / rate_hz - 1e-9:
            self._published[name] = t
            return True
        return False

    def publish(self, core: ControlCore, devices: Devices, notifier: Notifier,
                watchdog_pings: int, t: float) -> None:
        link = self.link
        # each dict is built only when it is due (and health and telemetry only for a sink
        # that takes them): a tick is 20 ms, and most ticks publish nothing
        if core.estimate is not None and self._due("pose", t, link.pose_rate_hz):
            pose = pose_dict(core, t)
            assert pose is not None
            self.sink.publish_pose(pose)
            self.recorder.log_json("/pose", pose, t)
        if self.state_dirty or self._due("state", t, link.state_rate_hz):
            self.state_dirty = False
            self.sink.publish_state(state_dict(core, t))
        events = core.blocked.events
        for event in events[self._blocked_sent:]:   # each detection once, when it happens
            doc = {"t_s": t, **event.to_json(), "obstacle": None if event.obstacle is None
                   else event.obstacle.to_json(), "detections": len(events)}
            self.sink.publish_obstacle(doc)
            self.recorder.log_json("/obstacle", doc, t)
        self._blocked_sent = len(events)
        replans = core.blocked.replans
        for r in replans[self._replans_sent:]:   # each local replan once, after its detection
            doc = {"t_s": t, "action": "replanned" if r.resumes_at is not None
                   else "no-way-on", "replan": r.to_json(), "detections": len(events),
                   "plan_id": core.mission.plan_id}
            self.sink.publish_obstacle(doc)
            self.recorder.log_json("/obstacle", doc, t)
        self._replans_sent = len(replans)
        if self._due("telemetry", t, link.telemetry_rate_hz) and type(self.sink) is not NullSink:
            self.sink.publish_health(health_dict(core, devices, t))
            self.sink.publish_telemetry(telemetry_dict(core, devices, notifier,
                                                       watchdog_pings, t))
