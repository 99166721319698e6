"""The energy model's parameters from recorded missions (`raptor energy fit`).

Why: :class:`raptor.energy.EnergyModel`'s friction coefficients are assumptions until measured
on the robot, and the plans' energy (and the battery policy) is only as good as they are.

What it reads (read only, :mod:`raptor.capture.reader`): each RoboClaw port's requests and
replies, decoded with ``drivers/roboclaw/parser.py`` — command 49 (motor currents), 48 (PWM
duty) and 24 (main battery voltage) — and the ``/tick`` channel (the mission state and the pose
estimate each control tick). The ticks are cut into *segments*, each a maximal run of one moving
state (``row``, ``transition``, ``turning``, ``aligning``); a segment's distance is the path of
the pose estimate and its turn the sum of its heading changes, both counted outside a dead band
that rejects the estimate's jitter (:func:`segments_of`). The replies feed the
:class:`raptor.energy_meter.EnergyMeter` (battery-side motor energy V·Σ d·I, trapezoidal),
which attributes that energy to the segments.

The fit: the model's motor energy of a segment is ``k_d · d + k_θ · |θ|`` with
``k_d = C_rr·m·g/η`` and ``k_θ = m·g·(μ_lat·a + C_rr·c)/η`` (:mod:`raptor.energy`), so linear
least squares over the segments gives k_d and k_θ. Identifiable from motor currents are only
those two: ``C_rr/η`` and ``μ_lat/η`` (with m, a, c known). So the efficiency η, the mass and
the geometry (a, c) are *fixed* (from ``--config``'s ``[energy]`` table, else the defaults) and
C_rr and μ_lat are fitted; the constant draw ``p0_w`` is fixed too — the RoboClaws do not see
the Pi, the beacon or the camera (measure it once with a meter or a shunt). ``settle_s`` is
kept. The output is the ``[energy]`` table the robot's and the planner's configuration take,
with the fit's residuals as comments.

A capture without command 49 replies (or without 48 or 24, which the battery-side power
needs), or without moving ticks, is a one-line error (exit 2).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raptor.capture import format as fmt
from raptor.capture.reader import Capture, read_capture
from raptor.energy import EnergyModel
from raptor.energy_meter import EnergyMeter, MotionTag
from raptor.errors import RaptorError
from raptor.plan import MotionRole

#: mission states that move the robot, and the role their segments are counted under
MOVING = {"row": MotionRole.ROW, "transition": MotionRole.TRANSITION,
          "turning": MotionRole.TURN, "aligning": MotionRole.CONNECTOR}
_CURRENTS, _PWMS, _BATTERY = 49, 48, 24
#: the dead band of a segment's distance and turn (see :func:`segments_of`): above the pose
#: estimate's jitter, below anything the energy of a motion notices
STEP_M, STEP_RAD = 0.02, 0.02


class EnergyFitError(RaptorError):
    """The captures cannot be fitted (one line: which file, what is missing)."""


@dataclass(frozen=True)
class Reading:
    t_s: float
    port: str
    cmd: int
    values: tuple[int, ...]


@dataclass(frozen=True)
class Segment:
    capture: str
    index: int
    role: MotionRole
    t0_s: float
    t1_s: float
    distance_m: float
    turn_rad: float
    motor_j: float = 0.0
    measured: bool = True


@dataclass(frozen=True)
class Fit:
    model: EnergyModel
    k_d_j_per_m: float
    k_theta_j_per_rad: float
    segments: tuple[Segment, ...]
    residuals_j: tuple[float, ...]
    captures: tuple[str, ...]

    @property
    def rms_j(self) -> float:
        return math.sqrt(float(np.mean(np.square(self.residuals_j))))

    @property
    def max_abs_j(self) -> float:
        return float(np.max(np.abs(self.residuals_j)))

    @property
    def relative(self) -> float:
        """Σ|residual| / Σ measured motor energy."""
        total = sum(abs(s.motor_j) for s in self.segments)
        return float(np.sum(np.abs(self.residuals_j))) / total if total > 0 else math.inf


# --- reading a capture ----------------------------------------------------------------------


def _roboclaw_ports(cap: Capture) -> list[str]:
    from raptor.capture.frames import ROBOCLAW, device_of
    return [p for p in cap.ports if device_of(p, cap.devices.get(p, {})) == ROBOCLAW]


def roboclaw_readings(cap: Capture, port: str) -> Iterator[Reading]:
    """The replies to commands 24, 48 and 49 on ``port``, in order, decoded and CRC-checked
    (a reply that does not decode is skipped, as the runtime would)."""
    from drivers.roboclaw.codec import ADDRESS_MAX, ADDRESS_MIN
    from drivers.roboclaw.errors import RoboclawError
    from drivers.roboclaw.parser import ReplyDecoder

    wanted = {_CURRENTS, _PWMS, _BATTERY}
    decoder: ReplyDecoder | None = None
    cmd = 0
    for r in cap.port_records(port):
        if r.kind is fmt.Kind.TX and len(r.data) >= 2:
            cmd = r.data[1]
            decoder = (ReplyDecoder(r.data[0], cmd) if cmd in wanted
                       and ADDRESS_MIN <= r.data[0] <= ADDRESS_MAX else None)
        elif r.kind is fmt.Kind.RX and decoder is not None:
            try:
                done = decoder.feed(r.data)
            except RoboclawError:
                decoder = None
                continue
            if done:
                v = decoder.value
                values: tuple[int, ...]
                if cmd == _CURRENTS:
                    values = (round(v.m1_a * 100), round(v.m2_a * 100))
                elif cmd == _PWMS:
                    values = (round(v.m1_fraction * 32767), round(v.m2_fraction * 32767))
                else:
                    values = (round(v * 10),)
                yield Reading(r.t_s, port, cmd, values)
                decoder = None
        elif not r.kind.is_data:
            decoder = None


def segments_of(cap: Capture, name: str) -> list[Segment]:
    """The capture's moving segments from its ``/tick`` channel (see the module docstring).

    The pose estimate jitters (beacon corrections, the filter's noise): summed tick by tick,
    that jitter made a 3.3 m row of a real demo capture turn 0.4–0.9 rad and a turn in place
    drive 4–16 cm, which biased the fit (C_rr 34 % low, μ_lat 28 % high). So distance and turn
    count only motion that leaves a dead band: a step is taken once the pose is
    :data:`STEP_M` from the last counted position (resp. :data:`STEP_RAD` from the last counted
    heading), and the remainder at the segment's end is added (a steady motion is counted
    exactly)."""
    ticks = [r.obj for r in cap.json if r.topic == "/tick" and isinstance(r.obj, dict)]
    out: list[Segment] = []
    state: str | None = None
    t0 = dist = turn = 0.0
    pos: list[float] | None = None
    yaw = 0.0
    last_pose: list[float] | None = None

    def close(role: MotionRole, t1: float) -> None:
        d, th = dist, turn
        if last_pose is not None and pos is not None:
            d += math.dist(last_pose[:2], pos)
            th += abs(_wrap(last_pose[2] - yaw))
        out.append(Segment(name, len(out), role, t0, t1, d, th))

    for tick in ticks:
        t, s, pose = float(tick.get("t_s", 0.0)), tick.get("state"), tick.get("pose")
        if s != state:
            if state in MOVING:
                close(MOVING[state], t)
            state, t0, dist, turn = s, t, 0.0, 0.0
            if last_pose is not None:
                pos, yaw = list(last_pose[:2]), last_pose[2]
        if isinstance(pose, list) and len(pose) == 3:
            if pos is None:
                pos, yaw = list(pose[:2]), pose[2]
            elif state in MOVING:
                step_m = math.dist(pose[:2], pos)
                if step_m >= STEP_M:
                    dist, pos = dist + step_m, list(pose[:2])
                step_rad = abs(_wrap(pose[2] - yaw))
                if step_rad >= STEP_RAD:
                    turn, yaw = turn + step_rad, pose[2]
            else:
                pos, yaw = list(pose[:2]), pose[2]
            last_pose = pose
    if state in MOVING and ticks:
        close(MOVING[state], float(ticks[-1].get("t_s", t0)))
    return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def measure(path: str | Path, p0_w: float = 0.0) -> list[Segment]:
    """One capture's segments with their measured motor energy."""
    name = str(path)
    cap = read_capture(path)
    ports = _roboclaw_ports(cap)
    readings = [r for p in ports for r in roboclaw_readings(cap, p)]
    seen = {r.cmd for r in readings}
    for cmd, what in ((_CURRENTS, "motor currents (command 49)"),
                      (_PWMS, "PWM duty (command 48)"),
                      (_BATTERY, "main battery voltage (command 24)")):
        if cmd not in seen:
            raise EnergyFitError(f"{name}: no {what} replies from the RoboClaws "
                                 f"({', '.join(ports) or 'no RoboClaw port'}): nothing to fit")
    segs = segments_of(cap, name)
    if not segs:
        raise EnergyFitError(f"{name}: no moving ticks on /tick: nothing to fit")
    meter = EnergyMeter(tuple(ports), p0_w=p0_w)
    events: list[tuple[float, int, Reading | Segment | None]] = []
    for r in readings:
        events.append((r.t_s, 1, r))
    for s in segs:
        events.append((s.t0_s, 0, s))
        events.append((s.t1_s, 0, None))
    events.sort(key=lambda e: (e[0], e[1]))
    for t, _, ev in events:
        if isinstance(ev, Reading):
            feed = {_CURRENTS: meter.currents, _PWMS: meter.duty}.get(ev.cmd)
            if feed is not None:
                feed(ev.port, t, ev.values[0], ev.values[1])
            else:
                meter.battery(ev.port, t, ev.values[0])
        elif isinstance(ev, Segment):
            meter.set_motion(t, MotionTag(ev.index, ev.role, length_m=ev.distance_m,
                                          turn_rad=ev.turn_rad))
        else:
            meter.set_motion(t, None)   # a next segment starting now comes after it
    out = []
    for s in segs:
        e = meter.motion(s.index)
        out.append(dataclasses.replace(s, motor_j=0.0 if e is None else e.motor_j,
                                       measured=e is not None and e.unmeasured_s == 0.0))
    return out


# --- the fit ----------------------------------------------------------------------------------


def fit(segments: Sequence[Segment], base: EnergyModel | None = None,
        min_segment_s: float = 0.5) -> Fit:
    """Least squares of motor energy on (distance, turn); see the module docstring."""
    base = base or EnergyModel()
    used = tuple(s for s in segments if s.measured and s.t1_s - s.t0_s >= min_segment_s)
    if len(used) < 2:
        raise EnergyFitError(f"only {len(used)} measured segments of at least "
                             f"{min_segment_s:g} s: nothing to fit")
    a = np.array([[s.distance_m, s.turn_rad] for s in used])
    b = np.array([s.motor_j for s in used])
    if np.linalg.matrix_rank(a, tol=1e-6 * max(float(np.abs(a).max()), 1e-12)) < 2:
        lacking = "turns" if float(a[:, 1].max()) < 1e-6 else "straights"
        raise EnergyFitError(f"the captures have no {lacking}: C_rr and μ_lat cannot be told "
                             f"apart")
    (k_d, k_th), *_ = np.linalg.lstsq(a, b, rcond=None)
    mg_eta = base.mass_kg * base.g_m_s2 / base.efficiency
    c_rr = max(float(k_d) / mg_eta, 0.0)
    mu_lat = max((float(k_th) / mg_eta - c_rr * base.c_m) / base.a_m, 0.0) if base.a_m > 0 \
        else base.mu_lat
    model = dataclasses.replace(base, c_rr=c_rr, mu_lat=mu_lat)
    pred = a @ np.array([model.straight_j_per_m, model.turn_j_per_rad])
    return Fit(model, float(k_d), float(k_th), used, tuple(float(r) for r in b - pred),
               tuple(sorted({s.capture for s in used})))


def energy_table(result: Fit) -> str:
    """The ``[energy]`` TOML table, its provenance and residuals as comments."""
    m = result.model
    n_turn = sum(1 for s in result.segments if s.role is MotionRole.TURN)
    lines = [
        f"# raptor energy fit: {len(result.captures)} capture(s), {len(result.segments)} "
        f"segments ({len(result.segments) - n_turn} straight, {n_turn} turns)",
        f"# fitted: c_rr and mu_lat (k_d = {result.k_d_j_per_m:.4g} J/m, "
        f"k_theta = {result.k_theta_j_per_rad:.4g} J/rad of battery-side motor energy)",
        "# fixed: efficiency, mass_kg, a_m, c_m (motor currents identify only c_rr/efficiency "
        "and mu_lat/efficiency),",
        "#        p0_w (the RoboClaws do not see the Pi, beacon, camera), settle_s",
        f"# residuals: rms {result.rms_j:.3g} J, max {result.max_abs_j:.3g} J, "
        f"{result.relative:.1%} of the measured motor energy",
        "[energy]",
    ]
    for f in dataclasses.fields(EnergyModel):
        lines.append(f"{f.name} = {getattr(m, f.name)!r}")
    return "\n".join(lines) + "\n"


def base_model(path: str | None) -> EnergyModel:
    """The fixed parameters: ``path``'s ``[energy]`` table (absent keys: the defaults)."""
    if path is None:
        return EnergyModel()
    try:
        doc = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise EnergyFitError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise EnergyFitError(f"{path}: not TOML: {exc}") from None
    table = doc.get("energy", {})
    names = {f.name for f in dataclasses.fields(EnergyModel)}
    if not isinstance(table, dict) or set(table) - names:
        bad = sorted(set(table) - names) if isinstance(table, dict) else ["(not a table)"]
        raise EnergyFitError(f"{path}: [energy]: unknown key {bad[0]!r}")
    try:
        return EnergyModel(**{k: float(v) for k, v in table.items()})
    except (TypeError, ValueError) as exc:
        raise EnergyFitError(f"{path}: [energy]: {exc}") from None
