"""Battery-aware missions: refuse a plan the battery cannot finish, and stop safely in time.

Why: a robot that runs flat in a ceiling void must be fetched by hand — or falls through a
hatch it was parked beside. So the mission is held to what the battery has left
(:mod:`raptor.estimation.battery`), against what the plan is predicted to cost
(:func:`raptor.energy.predict`, the same model the planner optimised).

Contract (pure; one :class:`BatteryPolicy` per plan, built at start):

* :func:`energy_left_j` — what the battery has for the mission: its energy down to the
  policy's ``cutoff_soc`` (the ``have_j`` below).
* :func:`check_start` — before starting (or resuming at ``start_index``): the rest of the
  plan's predicted energy × (1 + ``margin``) against the battery's usable energy. Not enough:
  ``ok`` False and a one-line reason with both figures and how much of the plan would fit
  (motions, rows, whole cells).
* :meth:`BatteryPolicy.decide` — every tick (or at each energy update), with the machine's
  motion index, the distance driven along the current row and the energy left. The robot must
  never begin a row it cannot finish and still reach a hatch: when what is left is less than
  (the rest of this motion, through the *next* row, to the first safe stop after it, and on
  to the nearest hatch) × (1 + margin), or the state of charge is below ``cutoff_soc``, the
  decision is to stop at the first *safe stop* at or after the current motion — the current
  row is ended first. The decision latches (the same one is returned until :meth:`rearm`, a
  battery swap); the caller hands it to :meth:`raptor.mission.machine.MissionMachine.pause_after`,
  publishes and journals its reason, and the machine's journaled cursor lets ``resume`` go on
  from there — after a swap or across a restart.
* A *safe stop* is a motion whose end point keeps the body's turning disc at least
  ``safe_gap_m`` from every opening of the bed (voids, hatches, outline holes): a robot
  waiting there can turn, be bumped or drift without a wheel over an opening. A plan without a
  bed (a rectangle) has none, so every motion end is safe.
* The way to the nearest hatch is estimated, not planned: the straight-line distance from the
  stop to within :data:`raptor.bed.HATCH_REACH_M` of the hatch, × ``detour_factor``, driven at
  the transition speed, plus two quarter turns. A bed without hatches (the robot is lifted out
  where it stands) costs nothing to reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from raptor.bed import HATCH_REACH_M, Bed
from raptor.energy import EnergyModel, MotionLimits, predict, straight_cost, turn_cost
from raptor.estimation.battery import LipoPack
from raptor.geofence import DEFAULT_BODY, BodyGeometry
from raptor.plan import MotionRole, Plan, Rotate, Straight


@dataclass(frozen=True)
class BatteryPolicyConfig:
    margin: float = 0.25          # predicted energy × (1 + margin) must be there
    cutoff_soc: float = 0.10      # below this state of charge: end the row and stop
    safe_gap_m: float = 0.15      # a safe stop's turning disc keeps this from every opening
    detour_factor: float = 1.5    # the way to the hatch against the straight line

    def __post_init__(self) -> None:
        if not (self.margin >= 0 and 0 <= self.cutoff_soc < 1 and self.safe_gap_m >= 0
                and self.detour_factor >= 1):
            raise ValueError(f"battery policy: margin ≥ 0, cutoff_soc in [0, 1), safe_gap_m "
                             f"≥ 0, detour_factor ≥ 1, got {self}")


def energy_left_j(pack: LipoPack, soc: float, config: BatteryPolicyConfig | None = None,
                  load_a: float = 0.0) -> float:
    """What the policy may spend: the pack's energy from ``soc`` down to the policy's cutoff
    (or the pack's, if higher) at ``load_a`` — the ``have_j`` of :func:`check_start` and
    :meth:`BatteryPolicy.decide`, so a plan that passes the start check is not stopped by the
    cutoff before its end."""
    cutoff = max((config or BatteryPolicyConfig()).cutoff_soc, pack.cutoff_soc)
    return pack.energy_j(soc, cutoff, load_a)


@dataclass(frozen=True)
class StartCheck:
    ok: bool
    predicted_j: float            # the rest of the plan, as predicted
    need_j: float                 # × (1 + margin)
    have_j: float
    fits_motions: int             # of the rest, from the start index, within have_j
    n_motions: int
    fits_rows: int
    n_rows: int
    fits_cells: int
    n_cells: int
    reason: str


def _fmt_j(j: float) -> str:
    return f"{j / 1000:.1f} kJ ({j / 3600:.2f} Wh)" if j >= 1000 else f"{j:.0f} J"


def check_start(plan: Plan, have_j: float, *, start_index: int = 0,
                limits: MotionLimits | None = None, model: EnergyModel | None = None,
                margin: float = 0.25) -> StartCheck:
    """See the module docstring."""
    costs = np.array([c.energy_j for c in predict(plan, limits or MotionLimits(),
                                                  model or EnergyModel()).motions])
    rest = plan.motions[start_index:]
    cum = np.cumsum(costs[start_index:]) * (1.0 + margin)
    predicted = float(costs[start_index:].sum())
    need = predicted * (1.0 + margin)
    fits = int(np.searchsorted(cum, have_j + 1e-9, side="right"))
    rows = [i for i, m in enumerate(rest) if m.role is MotionRole.ROW]
    last_of_cell: dict[int, int] = {}
    for i, m in enumerate(rest):
        if m.cell is not None:
            last_of_cell[m.cell] = i
    fit_rows = sum(1 for i in rows if i < fits)
    fit_cells = sum(1 for i in last_of_cell.values() if i < fits)
    ok = need <= have_j
    where = f" from motion {start_index}" if start_index else ""
    if ok:
        reason = (f"battery: the plan{where} needs {_fmt_j(need)} ({_fmt_j(predicted)} "
                  f"predicted + {margin:.0%}), {_fmt_j(have_j)} left")
    else:
        cells = f", {fit_cells} of {len(last_of_cell)} cells" if last_of_cell else ""
        reason = (f"battery: the plan{where} needs {_fmt_j(need)} ({_fmt_j(predicted)} "
                  f"predicted + {margin:.0%}) but only {_fmt_j(have_j)} is left: "
                  f"{fit_rows} of {len(rows)} rows{cells} would fit ({fits} of {len(rest)} "
                  f"motions)")
    return StartCheck(ok, predicted, need, have_j, fits, len(rest), fit_rows, len(rows),
                      fit_cells, len(last_of_cell), reason)


@dataclass(frozen=True)
class BatteryDecision:
    """Stop once motion ``stop_after`` is complete (the machine's ``pause_after``)."""

    stop_after: int
    reason: str
    have_j: float
    need_j: float
    stop_gap_m: float             # the turning disc's distance to the nearest opening there


class BatteryPolicy:
    """See the module docstring. ``bed`` None: a rectangle plan (no openings, no hatches)."""

    def __init__(self, plan: Plan, bed: Bed | None = None,
                 config: BatteryPolicyConfig | None = None, *,
                 limits: MotionLimits | None = None, model: EnergyModel | None = None,
                 body: BodyGeometry = DEFAULT_BODY) -> None:
        config = config or BatteryPolicyConfig()
        self.plan, self.bed, self.config = plan, bed, config
        lim, mod = limits or MotionLimits(), model or EnergyModel()
        pred = predict(plan, lim, mod)
        self._energy = np.array([c.energy_j for c in pred.motions])
        self._cum = np.concatenate([[0.0], np.cumsum(self._energy)])   # before motion i
        ends = [m.at_m if isinstance(m, Rotate) else m.to_m for m in plan.motions]
        n = len(plan.motions)
        self._gap = np.full(n, math.inf)
        hatch_j = np.zeros(n)
        if bed is not None:
            pts = shapely.points(np.array(ends))
            if not bed.openings.is_empty:
                self._gap = shapely.distance(pts, bed.openings) - body.turn_radius_m
            if bed.hatches:
                d = np.min([shapely.distance(pts, h.geometry) for h in bed.hatches], axis=0)
                travel = np.maximum(d - HATCH_REACH_M, 0.0) * config.detour_factor
                _, e_drive = straight_cost(travel, lim, mod, speed_m_s=lim.transition_speed_m_s)
                _, e_turn = turn_cost(math.pi / 2, lim, mod)
                hatch_j = np.where(travel > 0, e_drive + 2 * float(e_turn), 0.0)
        self._hatch_j = hatch_j
        safe = self._gap >= config.safe_gap_m
        self._safe_stop = np.full(n + 1, n - 1)
        for i in range(n - 1, -1, -1):
            self._safe_stop[i] = i if safe[i] else self._safe_stop[i + 1]
        self._next_row = np.full(n + 1, -1)
        for i in range(n - 1, -1, -1):
            self._next_row[i] = i if plan.motions[i].role is MotionRole.ROW \
                else self._next_row[i + 1]
        # the per-tick reads as lists (a numpy scalar read costs several times a list's; the
        # values are the same floats and ints)
        self._energy_l: list[float] = self._energy.tolist()
        self._cum_l: list[float] = self._cum.tolist()
        self._hatch_l: list[float] = self._hatch_j.tolist()
        self._safe_stop_l: list[int] = self._safe_stop.tolist()
        self._next_row_l: list[int] = self._next_row.tolist()
        self._decision: BatteryDecision | None = None

    @property
    def decision(self) -> BatteryDecision | None:
        return self._decision

    def rearm(self) -> None:
        """A fresh battery: forget the latched decision."""
        self._decision = None

    def safe_stop(self, motion_index: int) -> int:
        """The first safe stop at or after ``motion_index`` (the plan's last motion if none)."""
        return self._safe_stop_l[motion_index]

    def need_j(self, motion_index: int, distance_along_m: float = 0.0) -> float:
        """Energy (no margin) to go on through the next row, stop safely and reach a hatch."""
        n = len(self.plan.motions)
        nxt = self._next_row_l[min(motion_index + 1, n)]
        stop = self.safe_stop(nxt) if nxt >= 0 else n - 1
        return self._to_end_of(motion_index, distance_along_m, stop) + self._hatch_l[stop]

    def decide(self, motion_index: int, distance_along_m: float, have_j: float,
               soc: float | None = None) -> BatteryDecision | None:
        """None: go on. Otherwise where to stop and why (latched; see the module docstring)."""
        if self._decision is not None:
            return self._decision
        n = len(self.plan.motions)
        if not 0 <= motion_index < n:
            return None
        cfg = self.config
        need = self.need_j(motion_index, distance_along_m) * (1.0 + cfg.margin)
        low_soc = soc is not None and soc < cfg.cutoff_soc
        if have_j >= need and not low_soc:
            return None
        stop = self.safe_stop(motion_index)
        m = self.plan.motions[motion_index]
        row = f"ending row {m.row}, " if isinstance(m, Straight) and m.row is not None else ""
        why = (f"state of charge {soc:.0%} below the cutoff {cfg.cutoff_soc:.0%}" if low_soc
               else f"{_fmt_j(have_j)} left, going on needs {_fmt_j(need)} (the next row, a "
                    f"safe stop and the way to a hatch, + {cfg.margin:.0%})")
        gap = float(self._gap[stop])
        clear = "" if math.isinf(gap) else f" ({gap:.2f} m clear of openings)"
        self._decision = BatteryDecision(
            stop, f"battery: {why}: {row}stopping after motion {stop}{clear} for a swap",
            have_j, need, gap)
        return self._decision

    def _to_end_of(self, motion_index: int, distance_along_m: float, last: int) -> float:
        m = self.plan.motions[motion_index]
        done = 0.0
        if isinstance(m, Straight) and m.length_m > 0:
            done = min(max(distance_along_m / m.length_m, 0.0), 1.0)
        cum = self._cum_l
        rest = cum[last + 1] - cum[motion_index + 1] if last > motion_index else 0.0
        return (1.0 - done) * self._energy_l[motion_index] + rest
