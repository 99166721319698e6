"""The blocked detector against the simulated world: blocked, stuck, turning into a rod, and the
cases that must not fire (ordinary driving with turn slip, a beacon outage, T-bar webs).

The world (:class:`raptor.sim.world.SimWorld`, the real plant, motor models and unmapped
features) is stepped by hand at 5 ms; the detector gets what the runtime would: the encoders
every 20 ms, beacon fixes at 16 Hz (2 cm noise, stamped with their measurement time, handed
over 60 ms later as the hedgehog's latency delays them), the gyro
at 100 Hz (noise and bias), a heading with a small error. Deterministic per seed.

    python -m tools.blocked_scenarios [--seeds 5]

prints, per scenario and seed, the time from first contact to detection (or "none") and the
number of false detections.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raptor.mission.blocked import BlockedConfig, BlockedDetector, Detection
from raptor.sim.world import SimWorld, WorldConfig
from tests.sim.unmapped_util import box, command, rod, write_unmapped

DT_S = 0.005
WHEEL_PERIOD_S = 0.02
FIX_PERIOD_S = 1 / 16
#: a fix reaches the runtime this long after it was measured (the hedgehog's latency)
FIX_LATENCY_S = 0.06
GYRO_PERIOD_S = 0.01
#: the energy meter polls each controller's currents every second cycle while moving (25 Hz)
CURRENT_PERIOD_S = 0.04
TRACK_SLIP = 1.25


@dataclass(frozen=True)
class Outcome:
    name: str
    seed: int
    first_contact_s: float | None
    detections: tuple[Detection, ...]
    collisions: int

    @property
    def latency_s(self) -> float | None:
        if self.first_contact_s is None or not self.detections:
            return None
        return self.detections[0].t_s - self.first_contact_s


Script = Callable[[float], tuple[float, float]]


def run(name: str, script: Script, duration_s: float, *, seed: int = 0,
        features: tuple[dict, ...] = (), start=(0.4, 0.5, 0.0), bed=(6.0, 4.0),
        outage: tuple[float, float] | None = None, webs_x_m: tuple[float, ...] = (),
        outlier_rate: float = 0.0, cfg: BlockedConfig | None = None,
        currents: bool = True) -> Outcome:
    """Drive ``script(t) -> (v, omega)`` for ``duration_s``; see the module docstring.
    ``webs_x_m``: T-bar webs across the bed at these x — each axle crossing one loses half its
    travel for 0.1 s (the wheels climb the lip); ``outlier_rate``: fixes off by 0.3–1.5 m (an
    ultrasound reflection); ``currents``: the motors' currents reach the detector at 25 Hz
    (as the energy meter polls them), else it has the beacon alone."""
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        unmapped = str(write_unmapped(Path(tmp) / "u.json", *features)) if features else ""
        wcfg = WorldConfig(bed_length_m=bed[0], bed_width_m=bed[1], start=start,
                           unmapped_file=unmapped, seed=seed)
        world = SimWorld(wcfg, Path(tmp) / "dev")
    m_per_count = world._m_per_count
    det = BlockedDetector(cfg or BlockedConfig(), metres_per_count=m_per_count,
                          track_eff_m=0.30 * TRACK_SLIP)
    plant = world.plant
    yaw_err = float(rng.normal(0.0, 0.02))
    gyro_bias = float(rng.normal(0.0, 0.002))
    detections: list[Detection] = []
    first_contact: float | None = None
    next_wheel = next_fix = next_gyro = next_current = 0.0
    web_until: dict[tuple[float, str], float] = {}
    fixes: list[tuple[float, float, float, float]] = []
    t = 0.0
    while t < duration_s:
        v, w = script(t)
        command(world, v, w)
        x0, y0 = plant.x_m, plant.y_m
        world.step(DT_S)
        t += DT_S
        if webs_x_m:
            _cross_webs(world, webs_x_m, x0, y0, t, web_until)
        if first_contact is None and plant.collisions:
            first_contact = t
        yaw = plant.yaw_rad + yaw_err
        if t >= next_wheel:
            next_wheel += WHEEL_PERIOD_S
            det.on_wheels(t, _counts(world), yaw)
        if t >= next_gyro:
            next_gyro += GYRO_PERIOD_S
            det.on_gyro(t, plant.omega_rad_s + gyro_bias + float(rng.normal(0.0, 0.002)))
        if currents and t >= next_current:
            next_current += CURRENT_PERIOD_S
            for name, sim in (("front", world.front), ("back", world.back)):
                det.on_currents(t, name, tuple(m.current_a for m in sim.motors))
        if t >= next_fix:
            next_fix += FIX_PERIOD_S
            if outage is None or not outage[0] <= t < outage[0] + outage[1]:
                nx, ny = rng.normal(0.0, 0.02, 2)
                if outlier_rate and rng.random() < outlier_rate:
                    a, r = rng.uniform(0, 2 * math.pi), rng.uniform(0.3, 1.5)
                    nx, ny = nx + r * math.cos(a), ny + r * math.sin(a)
                fixes.append((t, plant.x_m + float(nx), plant.y_m + float(ny), yaw))
        while fixes and fixes[0][0] + FIX_LATENCY_S <= t:
            det.on_fix(*fixes.pop(0))
        if (d := det.update(t, plant.x_m, plant.y_m, yaw)) is not None:
            detections.append(d)
            command(world, 0.0, 0.0)
            break
    return Outcome(name, seed, first_contact, tuple(detections), plant.collisions)


def _counts(world: SimWorld) -> tuple[int, int, int, int]:
    out = {}
    for pos, sim, maps in (("front", world.front, world.config.front_map),
                           ("back", world.back, world.config.back_map)):
        for motor, m in zip(sim.motors, maps, strict=True):
            c = motor.encoder_counts
            out[f"{pos}-{m.side}"] = m.sign * (c - (1 << 32) if c >= 1 << 31 else c)
    return out["front-left"], out["front-right"], out["back-left"], out["back-right"]


def _cross_webs(world: SimWorld, webs: tuple[float, ...], x0: float, y0: float, t: float,
                until: dict[tuple[float, str], float]) -> None:
    p = world.plant
    c = math.cos(p.yaw_rad)
    held = False
    for web in webs:
        for axle, off in (("front", 0.12), ("back", -0.12)):
            before, after = x0 + off * c, p.x_m + off * c
            if (before - web) * (after - web) <= 0 and before != after:
                until[(web, axle)] = t + 0.1
            held = held or until.get((web, axle), -1.0) > t
    if held:
        p.x_m, p.y_m = (x0 + p.x_m) / 2, (y0 + p.y_m) / 2


# ---- the scenarios ----------------------------------------------------------------------

def straight(v: float) -> Script:
    return lambda t: (v, 0.0)


def lawnmower(t: float) -> tuple[float, float]:
    """4 m rows at 0.2 m/s, in-place 90° turns at 0.8 rad/s (the wheels claim 1.0: the
    skid-steer's turn slip), 0.35 m shifts (open loop)."""
    row, turn, shift = 4.0 / 0.2, (math.pi / 2) / 0.8, 0.35 / 0.2
    cycle = 2 * (row + 2 * turn + shift)
    tt = t % cycle
    sign = 1.0
    if tt >= cycle / 2:
        tt -= cycle / 2
        sign = -1.0
    if tt < row:
        return 0.2, 0.0
    tt -= row
    if tt < turn:
        return 0.0, 0.8 * TRACK_SLIP * sign
    tt -= turn
    if tt < shift:
        return 0.2, 0.0
    return 0.0, 0.8 * TRACK_SLIP * sign


# ---- a long free run without the world (fast: the false-positive rate over a mission) ---------

def shuttle(t: float) -> tuple[float, float]:
    """4 m rows at 0.2 m/s back and forth, 180° in-place turns at 0.8 rad/s (the wheels claim
    1.0: the turn slip), alternately left and right (the robot stays on its 4 m line)."""
    row, turn = 4.0 / 0.2, math.pi / 0.8
    tt = t % (2 * (row + turn))
    sign = 1.0
    if tt >= row + turn:
        tt -= row + turn
        sign = -1.0
    return (0.2, 0.0) if tt < row else (0.0, 0.8 * TRACK_SLIP * sign)


def free_run(duration_s: float, seed: int, cfg: BlockedConfig | None = None,
             script: Script = shuttle, currents_a: float | None = None
             ) -> tuple[Detection, ...]:
    """Every detection over ``duration_s`` of ``script`` on open floor, the detector fed as in
    :func:`run` (encoders 50 Hz, fixes 16 Hz with 2 cm noise delivered 60 ms late, gyro
    100 Hz, a heading error) but the body moved kinematically with the plant's slip (1 %
    rolling, 25 % turn slip, the plant's slip noise), not by the world: ~50 times faster, for
    the long runs a mission is made of. The detector is reset after a detection (as the
    monitor does) and the run goes on. ``currents_a``: every motor's current, reported at
    25 Hz (None: no currents, the beacon alone)."""
    rng = np.random.default_rng(seed)
    m_per_count = math.pi * 0.065 / 1920.0
    track_m = 0.30
    det = BlockedDetector(cfg or BlockedConfig(), metres_per_count=m_per_count,
                          track_eff_m=track_m * TRACK_SLIP)
    yaw_err = float(rng.normal(0.0, 0.02))
    gyro_bias = float(rng.normal(0.0, 0.002))
    x, y, yaw = 0.5, 0.5, 0.0
    left_m = right_m = 0.0
    omega = 0.0
    detections: list[Detection] = []
    fixes: list[tuple[float, float, float, float]] = []
    next_wheel = next_fix = next_gyro = next_current = 0.0
    t = 0.0
    steps = round(duration_s / DT_S)
    slip = rng.normal(0.0, 0.02, (steps, 2))
    for i in range(steps):
        v_cmd, w_cmd = script(t)
        dl = (v_cmd - w_cmd * track_m / 2) * DT_S
        dr = (v_cmd + w_cmd * track_m / 2) * DT_S
        left_m += dl
        right_m += dr
        v = (dl + dr) / 2 / DT_S * (1 - 0.01) * (1 + 0.1 * slip[i, 0])
        omega = (dr - dl) / DT_S / (track_m * (1 + 0.25 * (1 + slip[i, 1])))
        mid = yaw + omega * DT_S / 2
        x += v * math.cos(mid) * DT_S
        y += v * math.sin(mid) * DT_S
        yaw += omega * DT_S
        t += DT_S
        seen_yaw = yaw + yaw_err
        if t >= next_wheel:
            next_wheel += WHEEL_PERIOD_S
            cl, cr = round(left_m / m_per_count), round(right_m / m_per_count)
            det.on_wheels(t, (cl, cr, cl, cr), seen_yaw)
        if t >= next_gyro:
            next_gyro += GYRO_PERIOD_S
            det.on_gyro(t, omega + gyro_bias + float(rng.normal(0.0, 0.002)))
        if currents_a is not None and t >= next_current:
            next_current += CURRENT_PERIOD_S
            det.on_currents(t, "front", (currents_a, -currents_a))
        if t >= next_fix:
            next_fix += FIX_PERIOD_S
            nx, ny = rng.normal(0.0, 0.02, 2)
            fixes.append((t, x + float(nx), y + float(ny), seen_yaw))
        while fixes and fixes[0][0] + FIX_LATENCY_S <= t:
            det.on_fix(*fixes.pop(0))
        if (d := det.update(t, x, y, seen_yaw)) is not None:
            detections.append(d)
    return tuple(detections)


SCENARIOS: dict[str, Callable[[int], Outcome]] = {
    "blocked-box": lambda s: run("blocked-box", straight(0.2), 8.0, seed=s,
                                 features=(box(1.2, 0.3, 1.5, 0.7),)),
    "blocked-box-oblique": lambda s: run(
        "blocked-box-oblique", straight(0.2), 8.0, seed=s, start=(0.4, 0.5, 0.5),
        features=(box(1.0, 0.3, 1.3, 1.6),)),
    "blocked-rod": lambda s: run("blocked-rod", straight(0.2), 8.0, seed=s,
                                 features=(rod(1.2, 0.55, 0.01),)),
    "blocked-reversing": lambda s: run("blocked-reversing", straight(-0.2), 6.0, seed=s,
                                       start=(1.6, 0.5, 0.0),
                                       features=(box(0.9, 0.3, 1.2, 0.7),)),
    "stuck-step": lambda s: run("stuck-step", straight(0.2), 8.0, seed=s,
                                features=(box(1.2, 0.0, 1.25, 4.0, kind="step"),)),
    "turn-into-rod": lambda s: run("turn-into-rod", lambda t: (0.0, 0.8), 4.0, seed=s,
                                   features=(rod(0.61, 0.4, 0.01),)),
    "ordinary-lawnmower": lambda s: run("ordinary-lawnmower", lawnmower, 60.0, seed=s,
                                        start=(0.5, 0.5, 0.0)),
    "ordinary-outage": lambda s: run("ordinary-outage", lawnmower, 30.0, seed=s,
                                     start=(0.5, 0.5, 0.0), outage=(5.0, 3.0)),
    "ordinary-outliers": lambda s: run("ordinary-outliers", lawnmower, 30.0, seed=s,
                                       start=(0.5, 0.5, 0.0), outlier_rate=0.05),
    "ordinary-webs": lambda s: run("ordinary-webs", lawnmower, 30.0, seed=s,
                                   start=(0.5, 0.5, 0.0),
                                   webs_x_m=(0.6, 1.2, 1.8, 2.4, 3.0, 3.6, 4.2)),
}
BLOCKING = ("blocked-box", "blocked-box-oblique", "blocked-rod", "stuck-step", "turn-into-rod")
#: blocked, but slower than 0.5 s at the defaults (see docs/runtime.md)
SLOW = ("blocked-reversing",)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.blocked_scenarios")
    p.add_argument("--seeds", type=int, default=5)
    args = p.parse_args(argv)
    print(f"{'scenario':22} {'seed':>4} {'contact s':>9} {'latency s':>9} {'detections':>10}")
    for name, scenario in SCENARIOS.items():
        for seed in range(args.seeds):
            o = scenario(seed)
            lat = "none" if o.latency_s is None else f"{o.latency_s:.3f}"
            contact = "-" if o.first_contact_s is None else f"{o.first_contact_s:.2f}"
            print(f"{name:22} {seed:>4} {contact:>9} {lat:>9} {len(o.detections):>10}"
                  + (f"  ({o.detections[0].evidence})" if o.detections and name not in
                     BLOCKING + SLOW else ""), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
