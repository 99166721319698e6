"""The control core's blocked-robot monitor: detect, stop pushing, back off, mark, ask.

The core feeds it what it feeds the estimator (encoders, gyro, beacon fixes, in time order) and
calls :meth:`BlockedMonitor.step` every tick after the mission's step. While the mission drives
(``aligning``, ``row``, ``transition``, ``turning``) the detector (:mod:`raptor.mission.blocked`)
watches; when it fires:

1. **Stop pushing**: this tick's command is zero and the mixer's ramps are reset (no
   deceleration ramp into the obstacle).
2. **Same place, or nowhere to go**: a contact within ``same_place_m`` of an obstacle already
   marked is a *fault* ("blocked again ... an operator must clear it"): the motors are cut and
   stay cut until ``stop``. So is a detection while backing off against the way back (one in
   the direction of the push just detected is its wheels running down: only zero again).
3. Otherwise **mark** a keep-out of ``keepout_m`` at the contact point in the working copy of
   the bed (:class:`raptor.mission.obstacles.ObstacleStore`, journalled before the tick returns)
   and **back off** (:meth:`raptor.mission.machine.MissionMachine.back_off`) ``backoff_m``
   opposite to the push — when the straight sweep of the body back there lies in the free part
   of the bed as known *before* this mark (mapped features and earlier marks, not the new one,
   which the body overlaps); else it only stops. Then the mission pauses, the reason naming
   the obstacle, and (``[blocked] replan = "service"``, the default, or ``"local"``) the core
   has the rest replanned around the keep-out, off the tick, and carries on
   (:attr:`pending_replan`, :attr:`replans`, :mod:`raptor.runtime.blocked_replan`); with
   ``"none"``, or when no admissible way on exists, it waits for an operator.

Every detection is counted (:attr:`detections`) and kept with where it happened (:attr:`events`:
the health topic's ``blocked`` field, the state's reason, ``raptor ctl status``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from raptor.bed import Bed
from raptor.geofence import DEFAULT_BODY, BodyGeometry, swept_straight
from raptor.mission.blocked import BlockedConfig, BlockedDetector, Detection
from raptor.mission.machine import ACTIVE, MissionMachine, State
from raptor.mission.obstacles import Obstacle, ObstacleStore
from raptor.runtime.blocked_replan import Replan

log = logging.getLogger("raptor.runtime")

WATCHED = ACTIVE | {State.BACKING}


@dataclass(frozen=True)
class BlockedEvent:
    """One detection and what the monitor did: ``action`` is ``"backed-off"``, ``"stopped"``
    (the way back was not free, or it was turning) or ``"fault"``."""

    detection: Detection
    action: str
    obstacle: Obstacle | None
    reason: str

    def to_json(self) -> dict[str, object]:
        d = self.detection
        return {"t_s": d.t_s, "motion": d.motion.value, "x_m": round(d.x_m, 3),
                "y_m": round(d.y_m, 3), "yaw_rad": round(d.yaw_rad, 3),
                "contact_m": [round(d.contact_m[0], 3), round(d.contact_m[1], 3)],
                "action": self.action,
                "obstacle": None if self.obstacle is None else self.obstacle.index,
                "reason": self.reason}


class BlockedMonitor:
    """See the module docstring."""

    def __init__(self, cfg: BlockedConfig, detector: BlockedDetector, store: ObstacleStore,
                 body: BodyGeometry = DEFAULT_BODY) -> None:
        self.cfg = cfg
        self.detector = detector
        self.store = store
        self.body = body
        self.bed: Bed = store.working_bed()
        self.events: list[BlockedEvent] = []
        self._watching = False
        self._pushed = 0
        #: the motion index blocked on, while a local replan is due after the back-off
        #: (``[blocked] replan = "local"``; the core does it, :meth:`ControlCore.tick`)
        self.pending_replan: int | None = None
        self.replans: list[Replan] = []

    @property
    def detections(self) -> int:
        return len(self.events)

    def step(self, t_s: float, pose: tuple[float, float, float],
             mission: MissionMachine) -> bool:
        """After the mission's step: True when this tick must command zero (a detection)."""
        watching = mission.state in WATCHED
        if watching and not self._watching:
            self.detector.reset()
        self._watching = watching
        d = self.detector.update(t_s, *pose)
        if d is None or not watching:
            return False
        if mission.state is State.BACKING and d.direction == self._pushed:
            return True   # the wheels running down from the push that was detected
        self._react(t_s, d, mission)
        return True

    def _react(self, t_s: float, d: Detection, mission: MissionMachine) -> None:
        cfg = self.cfg
        cx, cy = d.contact_m
        where = f"({cx:.2f}, {cy:.2f}) m"
        near = self.store.nearest(cx, cy)
        if mission.state is State.BACKING or (near is not None and near[1] <= cfg.same_place_m):
            if mission.state is State.BACKING:
                why = f"blocked again while backing off, at {where}"
            else:
                assert near is not None
                why = (f"blocked again at {where}, {near[1]:.2f} m from obstacle "
                       f"{near[0].index} marked at ({near[0].x_m:.2f}, {near[0].y_m:.2f}) m")
            reason = f"{why}: an operator must clear it or change the plan ({d.evidence})"
            log.error("blocked: %s", reason)
            mission.fault(t_s, reason)
            self.events.append(BlockedEvent(d, "fault", None, reason))
            return
        self._pushed = d.direction
        local = cfg.replan != "none"
        self.pending_replan = mission.motion_index if local else None
        before = self.bed
        ob = self.store.add(cx, cy, cfg.keepout_m, t_s, d.motion.value, d.evidence,
                            (d.x_m, d.y_m, d.yaw_rad), cfg.contact_margin_m)
        self.bed = self.store.working_bed()
        found = (f"blocked ({d.motion.value}) at {where}: keep-out {ob.index} "
                 f"({cfg.keepout_m:g} m) marked")
        then = f"{found}; " + ("replanning around it" if local else
                                "waiting for an operator (resume drives on, stop ends)")
        back = self._way_back(before, d)
        if back is None and d.direction != 0 and cfg.backoff_m > 0:
            log.warning("blocked: %s; backing off %.2f m (%s)", found, cfg.backoff_m,
                        d.evidence)
            mission.back_off(t_s, cfg.backoff_m, cfg.backoff_speed_m_s, d.direction,
                             f"{found}; backing off {cfg.backoff_m:g} m", then)
            self.events.append(BlockedEvent(d, "backed-off", ob, found))
            return
        why = back or "it was turning"
        log.warning("blocked: %s; not backing off: %s (%s)", found, why, d.evidence)
        mission.back_off(t_s, 0.0, cfg.backoff_speed_m_s, 0, f"{found}; stopping", then)
        self.events.append(BlockedEvent(d, "stopped", ob, f"{found}; not backing off: {why}"))

    def _way_back(self, bed: Bed, d: Detection) -> str | None:
        """None when the body's straight sweep ``backoff_m`` back lies in ``bed``'s free part;
        else why not."""
        if d.direction == 0 or self.cfg.backoff_m <= 0:
            return None
        s = -d.direction * self.cfg.backoff_m
        end = (d.x_m + s * math.cos(d.yaw_rad), d.y_m + s * math.sin(d.yaw_rad))
        sweep = swept_straight((d.x_m, d.y_m), end, self.body, heading_rad=d.yaw_rad)
        if bed.free.covers(sweep):
            return None
        return (f"the way back ({self.cfg.backoff_m:g} m to ({end[0]:.2f}, {end[1]:.2f}) m) "
                f"leaves the free bed")
