"""The robot's ceiling: its bed, the plan checks at upload and start, and the per-tick geofence.

Why: the runtime must never drive the body over a void or hatch, into an obstacle or a rod, or
out of the outline (issue 15 §1). The robot's bed is ``[mission] bed_file`` (parsed once, at
config time: :attr:`raptor.config.Config.bed`), else today's ``bed_length_m`` × ``bed_width_m``
rectangle.

Contract (synchronous; one :class:`Ceiling` per runtime):

* :meth:`Ceiling.check_plan` — at upload and start. A plan is *exact* when the robot has a
  ``bed_file`` or the plan names the bed it was made for (``bed_ref``): then it must be made
  for the robot's bed (the hash; a mismatch is refused naming both beds) and keep the body
  clear everywhere (:func:`raptor.mission.geofence_guard.check_upload`). Otherwise (a
  rectangle robot, a plan without a bed) the points-in-the-rectangle check of before — so
  existing configs and plans behave exactly as they did. Raises PlanError.
* The exact check costs a polygon distance per placement (and ``prepare``'s corridors): for a
  big bed, far more than a tick. :meth:`Ceiling.precheck` does both and remembers the result
  by plan hash; the shell runs it in a worker thread before the command reaches the core,
  so the core's :meth:`check_plan` finds it done. A plan checked nowhere else (the config's
  plan at start-up) is checked before the loop starts. Parsing a plan that carries its bed
  (``bed_file``) parses that bed too (≈0.5 s for B4): :meth:`prepare_upload` parses in the
  worker thread as well, and :meth:`parse` hands the command that very plan.
* :meth:`Ceiling.check_command` — each tick, for an exact plan under way: the mission's
  command at the estimated pose against the bed
  (:meth:`raptor.mission.geofence_guard.GeofenceGuard.check_command`, with the plan's
  corridors). Not ok: the caller faults the mission with the verdict's reason.
* :meth:`Ceiling.check_approach` — before a start or resume enters motion ``index`` from
  where the robot stands (a resume, a restart).
"""

from __future__ import annotations

import threading

from raptor.bed import Bed
from raptor.config import Config
from raptor.errors import PlanError
from raptor.geofence import DEFAULT_BODY
from raptor.mission.geofence_guard import (
    OK,
    GeofenceGuard,
    GuardVerdict,
    PlanCorridors,
    check_upload,
)
from raptor.plan import Plan, Pose2D, check_fits_bed, plan_from_json, plan_hash


class Ceiling:
    """See the module docstring."""

    def __init__(self, config: Config) -> None:
        self.cfg = config
        self.bed: Bed = config.bed
        self.has_bed_file = bool(config.mission.bed_file)
        lim = config.limits
        self.guard = GeofenceGuard(self.bed, DEFAULT_BODY,
                                   react_s=2.0 / config.control.rate_hz,
                                   decel_m_s2=lim.max_accel_m_s2,
                                   decel_rad_s2=lim.max_alpha_rad_s2)
        self._lock = threading.Lock()
        self._checked: dict[str, PlanError | None] = {}
        self._corridors: dict[str, PlanCorridors] = {}
        self._parsed: tuple[object, Plan] | None = None

    def prepare_upload(self, doc: object) -> None:
        """A command's plan document: parse it and :meth:`precheck` it (for a worker thread;
        never raises — a bad document is the command's own error)."""
        try:
            plan = plan_from_json(doc)
        except PlanError:
            return
        self.precheck(plan)
        self._parsed = (doc, plan)

    def parse(self, doc: object) -> Plan:
        """The plan of ``doc``: the one :meth:`prepare_upload` parsed from this very object,
        else parsed now (PlanError)."""
        parsed, self._parsed = self._parsed, None
        if parsed is not None and parsed[0] is doc:
            return parsed[1]
        return plan_from_json(doc)

    def exact(self, plan: Plan) -> bool:
        """Whether the plan is held to the bed's polygons (see the module docstring)."""
        return self.has_bed_file or plan.bed_ref is not None

    def precheck(self, plan: Plan) -> None:
        """:meth:`check_plan`'s work, remembered (for a worker thread; never raises)."""
        if not self.exact(plan):
            return
        pid = _key(plan)
        with self._lock:
            if pid in self._checked:
                return
        error: PlanError | None = None
        try:
            check_upload(plan, self.bed)
        except PlanError as exc:
            error = exc
        corridors = self.guard.prepare(plan) if error is None else None
        with self._lock:
            self._checked[pid] = error
            if corridors is not None:
                self._corridors[pid] = corridors

    def check_plan(self, plan: Plan) -> None:
        """Refuse (PlanError) a plan for another bed or that does not fit this one."""
        if not self.exact(plan):
            m = self.cfg.mission
            check_fits_bed(plan, m.bed_length_m, m.bed_width_m, m.bed_margin_m)
            return
        self.precheck(plan)
        with self._lock:
            error = self._checked[_key(plan)]
        if error is not None:
            raise error

    def check_command(self, plan: Plan, motion_index: int, pose: Pose2D, v_m_s: float,
                      omega_rad_s: float) -> GuardVerdict:
        """The tick's command for ``plan`` (OK for a plan that is not exact)."""
        if not self.exact(plan):
            return OK
        corridors = self._corridors.get(_key(plan))
        return self.guard.check_command(pose, v_m_s, omega_rad_s, corridors, motion_index)

    def check_approach(self, plan: Plan, index: int, pose: Pose2D) -> GuardVerdict:
        """The aligning path from ``pose`` onto motion ``index`` (OK when not exact, or past
        the plan's end)."""
        if not self.exact(plan) or index >= len(plan.motions):
            return OK
        return self.guard.check_approach(
            pose, plan, index, self.cfg.control.position_tolerance_m)


def _key(plan: Plan) -> str:
    """What a check depends on: what the robot drives and the bed the plan names."""
    return f"{plan_hash(plan)}:{'' if plan.bed_ref is None else plan.bed_ref.hash}"
