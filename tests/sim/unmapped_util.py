"""Driving a :class:`SimWorld` without its devices: wheel set-points straight into the motor
models, the world stepped by hand (shared by the unmapped-world and blocked-detection tests)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from raptor.sim.world import SimWorld

TRACK_M = 0.30


def box(x0: float, y0: float, x1: float, y1: float, kind: str = "obstacle") -> dict[str, Any]:
    return {"type": "Feature", "properties": {"kind": kind},
            "geometry": {"type": "Polygon",
                         "coordinates": [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]}}


def rod(x: float, y: float, radius_m: float = 0.01) -> dict[str, Any]:
    return {"type": "Feature", "properties": {"kind": "rod", "radius_m": radius_m},
            "geometry": {"type": "Point", "coordinates": [x, y]}}


def write_unmapped(path: Path, *features: dict[str, Any]) -> Path:
    path.write_text(json.dumps({"schema": "raptor.bed/1", "features": list(features)}))
    return path


def command(world: SimWorld, v_m_s: float, omega_rad_s: float) -> None:
    """Every wheel's speed set-point for a body speed and yaw rate (no slip)."""
    left = v_m_s - omega_rad_s * TRACK_M / 2
    right = v_m_s + omega_rad_s * TRACK_M / 2
    m_per_count = world._m_per_count
    for sim, maps in ((world.front, world.config.front_map), (world.back, world.config.back_map)):
        for motor, m in zip(sim.motors, maps, strict=True):
            speed = left if m.side == "left" else right
            motor.command_speed(round(m.sign * speed / m_per_count))


def run(world: SimWorld, seconds: float, dt_s: float = 0.005) -> None:
    for _ in range(round(seconds / dt_s)):
        world.step(dt_s)


def currents(world: SimWorld) -> list[float]:
    return [abs(m.current_a) for sim in (world.front, world.back) for m in sim.motors]


def encoder_m(world: SimWorld) -> float:
    """Mean forward wheel travel from the encoders (counts are unsigned 32-bit)."""
    total = 0.0
    for sim, maps in ((world.front, world.config.front_map), (world.back, world.config.back_map)):
        for motor, m in zip(sim.motors, maps, strict=True):
            c = motor.encoder_counts
            c = c - (1 << 32) if c >= 1 << 31 else c
            total += m.sign * c * world._m_per_count
    return total / 4
