"""The simulator's plant on a real ceiling: cost of one physics step with the exact collision and
fall checks, on the shipped B4 office (``b4-office-20x12``: 20 × 12 m, 207 features) against
the empty bed.

The world steps every 5 ms of loop time, so at ``raptor sim --speed K`` it takes
``200 · K`` steps per wall second; ``cpu_share_speed5`` is the whole world's physics (motors
and plant) at K = 5 on the worst of the rows measured.

``python -m tools.bench.sim_ceiling`` prints the figures; ``python -m tools.bench --only
sim_ceiling`` puts them in the table.
"""

from __future__ import annotations

import sys
import tempfile
import time

from raptor.bed import Bed, load_bed, rectangle
from raptor.sim.plant import SkidSteerPlant
from raptor.sim.world import SimWorld, WorldConfig
from tools.bench import Result

TICK_S = 0.005


def _us_per_step(bed: Bed, y_m: float, steps: int) -> tuple[float, float]:
    """Drive along a row at ``y_m`` (turning back at the ends); µs per step and the fraction
    of steps that needed the polygon tests."""
    plant = SkidSteerPlant(bed, (0.5, y_m, 0.0), seed=1)
    forward = (0.2, 0.2, 0.2, 0.2)
    checks0 = plant.ceiling.polygon_checks
    t0 = time.process_time()
    for i in range(steps):
        plant.step(TICK_S, forward if (i // 3000) % 2 == 0 else (-0.2, -0.2, -0.2, -0.2))
    cpu = time.process_time() - t0
    if plant.collisions or plant.fall is not None:
        raise RuntimeError(f"the bench row at y = {y_m} m touches the bed: fix the bench")
    return cpu / steps * 1e6, (plant.ceiling.polygon_checks - checks0) / steps


def _world_step_us(steps: int) -> float:
    """A whole physics step (four motor models and the plant) on the empty 20 × 12 bed."""
    with tempfile.TemporaryDirectory() as tmp:
        world = SimWorld(WorldConfig(bed_length_m=20.0, bed_width_m=12.0,
                                     start=(1.0, 1.0, 0.0)), tmp)
        for sim in (world.front, world.back):
            sim.motors[0].command_speed(1000)
            sim.motors[1].command_speed(-1000)
        t0 = time.process_time()
        for _ in range(steps):
            world.step(TICK_S)
        return (time.process_time() - t0) / steps * 1e6


def measure(quick: bool = False) -> dict[str, float]:
    steps = 6000 if quick else 24000
    b4 = load_bed("b4-office-20x12")
    _us_per_step(rectangle(20.0, 12.0), 2.4, steps // 4)
    empty_us, _ = _us_per_step(rectangle(20.0, 12.0), 2.4, steps)
    rows_us, rows_frac = _us_per_step(b4, 2.4, steps)
    near_us, near_frac = _us_per_step(b4, 1.8 + 0.2, steps)
    wall_us, wall_frac = _us_per_step(b4, 0.175 + 0.025, steps)
    world_us = _world_step_us(steps // 4)
    worst_us = world_us - empty_us + max(near_us, wall_us)
    return {"features": len(b4.features), "world_step_us": world_us,
            "empty_us": empty_us, "rows_us": rows_us,
            "rows_polygon_fraction": rows_frac, "near_rods_us": near_us,
            "near_polygon_fraction": near_frac, "near_wall_us": wall_us,
            "wall_polygon_fraction": wall_frac,
            "worst_world_us": worst_us, "cpu_share_speed5": worst_us * 1e-6 * 200 * 5}


def run(quick: bool = False) -> list[Result]:
    m = measure(quick)
    return [
        Result("sim_ceiling", "plant step, B4 rows between rods", m["rows_us"], "µs",
               "empty 20x12 bed", m["empty_us"]),
        Result("sim_ceiling", "plant step, B4 row 2 cm from a rod line", m["near_rods_us"], "µs",
               "empty 20x12 bed", m["empty_us"]),
        Result("sim_ceiling", "plant step, B4 row 2.5 cm from a wall", m["near_wall_us"], "µs",
               "empty 20x12 bed", m["empty_us"]),
        Result("sim_ceiling", "whole world step (motors + plant), empty bed",
               m["world_step_us"], "µs"),
        Result("sim_ceiling", "world physics on B4's worst row / on the empty bed",
               m["worst_world_us"] / m["world_step_us"], "ratio", target="<= 1.5",
               ok=m["worst_world_us"] <= 1.5 * m["world_step_us"]),
        Result("sim_ceiling", "CPU share at --speed 5, worst row", m["cpu_share_speed5"],
               "fraction of a core"),
    ]


if __name__ == "__main__":
    figures = measure("--quick" in sys.argv)
    for k, v in figures.items():
        print(f"{k}: {v:.4g}")
