"""CPU time per call of the per-tick pieces of a real-ceiling mission.

* the runtime geofence (``raptor.mission.geofence_guard``) on bed B4, three runs of: 300 poses
  along the free lane between B4's rod rows (y = 4.8 m) with a row command (0.2 m/s,
  0.05 rad/s) — inside the plan's corridors, then with the bed alone — the same poses turning
  in place (1 rad/s), and 100 refusals (driving at troffer 0 from 1.2 cm);
* ``BatteryPolicy.decide``, one ``EnergyMeter`` tick (two controllers' duty and currents and
  ``advance``) and ``BatteryEstimator.update``, 5000 calls each.

CPU time (``time.process_time``), since the wall time on a shared machine mostly measures the
others.

    python -m tools.bench_mission_ticks
"""

from __future__ import annotations

import math
import time

from raptor.bed import load_bed
from raptor.energy_meter import EnergyMeter, tags_for_plan
from raptor.estimation.battery import BatteryEstimator
from raptor.mission.battery_policy import BatteryPolicy
from raptor.mission.geofence_guard import GeofenceGuard, PlanCorridors
from raptor.plan import BedRef, Plan, Pose2D, Rotate, Straight


def cost_us(guard: GeofenceGuard, poses: list[Pose2D], v_m_s: float, omega_rad_s: float,
            corridors: PlanCorridors | None = None) -> float:
    guard.check_command(poses[0], v_m_s, omega_rad_s, corridors, 0)
    t0 = time.process_time()
    for p in poses:
        guard.check_command(p, v_m_s, omega_rad_s, corridors, 0)
    return (time.process_time() - t0) / len(poses) * 1e6


def main() -> None:
    bed = load_bed("b4-office-20x12")
    guard = GeofenceGuard(bed)
    row = Straight((1.0, 4.8), (16.0, 4.8), row=0)
    plan = Plan(bed.length_m, bed.width_m, Pose2D(1.0, 4.8, 0.0), (row,),
                bed_ref=BedRef.of(bed))
    corridors = guard.prepare(plan)
    lane = [Pose2D(1.0 + 0.05 * k, 4.8, 0.0) for k in range(300)]
    near = [Pose2D(3.6, 3.0 + 0.195 + 0.012 + 0.0001 * k, -math.pi / 2) for k in range(100)]
    for _ in range(3):
        print(f"corridor {cost_us(guard, lane, 0.2, 0.05, corridors):.0f} µs  "
              f"bed only {cost_us(guard, lane, 0.2, 0.05):.0f} µs  "
              f"turn {cost_us(guard, lane, 0.0, 1.0):.0f} µs  "
              f"refusal {cost_us(guard, near, 0.2, 0.0):.0f} µs")
    lanes = [Straight((1.0, 4.8 + 2.4 * k), (16.0, 4.8 + 2.4 * k), row=k) for k in range(2)]
    plan = Plan(bed.length_m, bed.width_m, Pose2D(1.0, 4.8, 0.0),
                (lanes[0], Rotate((16.0, 4.8), 1.5708), lanes[1]), bed_ref=BedRef.of(bed))
    policy = BatteryPolicy(plan, bed)
    n = 5000
    t0 = time.process_time()
    for k in range(n):
        policy.decide(k % 3, 0.3, 1e9, 0.5)
    decide_us = (time.process_time() - t0) / n * 1e6
    meter, tags = EnergyMeter(("front", "back")), tags_for_plan(plan)
    for name in meter.controllers:
        meter.battery(name, 0.0, 120)
    t0 = time.process_time()
    for k in range(n):
        t = k * 0.02
        if k % 100 == 0:
            meter.set_motion(t, tags[(k // 100) % len(tags)])
        for name in meter.controllers:
            meter.duty(name, t, 16000, 16000)
            meter.currents(name, t, 100, 100)
        meter.advance(t)
    meter_us = (time.process_time() - t0) / n * 1e6
    battery = BatteryEstimator()
    t0 = time.process_time()
    for k in range(n):
        battery.update(k * 0.02, 12.0, 1.0)
    battery_us = (time.process_time() - t0) / n * 1e6
    print(f"BatteryPolicy.decide {decide_us:.1f} µs  EnergyMeter tick {meter_us:.1f} µs  "
          f"BatteryEstimator.update {battery_us:.1f} µs")
    with open("/proc/loadavg") as f:
        print("load average", f.read().split()[0])


if __name__ == "__main__":
    main()
