"""The simulator's configuration (``raptor sim --config sim.toml``) and the runtime config it
writes for ``raptor run``.

``sim.toml`` has the tables ``[world]`` (fields of :class:`~raptor.sim.world.WorldConfig`:
``bed_length_m``, ``bed_width_m``, ``bed_file``, ``start = [x_m, y_m, yaw_rad]``,
``wheel_diameter_m``, ``encoder_counts_per_rev``, ``tick_s``, ``seed``, …), ``[body]``
(:class:`~raptor.sim.plant.BodyConfig`), ``[battery]`` (:class:`~raptor.sim.plant.BatteryConfig`),
``[hedgehog]`` (:class:`~raptor.sim.world.HedgehogConfig`, with ``outages = [[start_s,
duration_s], …]``) and ``[faults.roboclaw_front]`` / ``[faults.roboclaw_back]``
(``corrupt_rate``, ``drop_rate``, ``delay_s``). Every table and key is optional; every key given
is checked like the runtime's own config (errors name the file and the dotted key).

:func:`runtime_config` writes the ``raptor run`` configuration that matches the simulated
robot — the same geometry, motor mapping and bed, the simulator's device paths — so the two can
never disagree.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from drivers.marvelmind.sim import Outage
from drivers.roboclaw.sim import SimFaults
from raptor.errors import ConfigError
from raptor.sim.plant import BatteryConfig, BodyConfig
from raptor.sim.world import HedgehogConfig, WorldConfig
from raptor.tomlcheck import Table, build_dataclass, read_toml

_NESTED = ("body", "battery", "hedgehog", "front_faults", "back_faults", "front_map",
           "back_map")


def parse_world_config(doc: dict[str, Any], path: str = "<sim config>") -> WorldConfig:
    root = Table(path, "", doc)
    empty: dict[str, Any] = {}

    def table(parent: Table, name: str) -> Table:
        return parent.table(name, required=False) or Table(path, parent.key(name), empty)

    body = build_dataclass(table(root, "body"), BodyConfig)
    battery = build_dataclass(table(root, "battery"), BatteryConfig)
    h = table(root, "hedgehog")
    outages: tuple[Outage, ...] = ()
    if "outages" in h.doc:
        raw = h._raw("outages", None)
        if (not isinstance(raw, list) or not all(
                isinstance(o, list) and len(o) == 2
                and all(isinstance(v, int | float) and not isinstance(v, bool) and v >= 0
                        for v in o) for o in raw)):
            raise h.error("outages", f"must be a list of [start_s, duration_s] pairs >= 0, "
                                     f"got {raw!r}")
        outages = tuple(Outage(float(s), float(d)) for s, d in raw)
        h.doc = {k: v for k, v in h.doc.items() if k != "outages"}
    hedgehog = build_dataclass(h, HedgehogConfig, {"outages": outages})
    faults = table(root, "faults")
    front_faults = build_dataclass(table(faults, "roboclaw_front"), SimFaults)
    back_faults = build_dataclass(table(faults, "roboclaw_back"), SimFaults)
    faults.finish()
    world = table(root, "world")
    for name in _NESTED:
        if name in world.doc:
            raise world.error(name, "is not set here (use its own table)")
    cfg = build_dataclass(world, WorldConfig, {
        "body": body, "battery": battery, "hedgehog": hedgehog,
        "front_faults": front_faults, "back_faults": back_faults})
    root.finish()
    if not (0 < cfg.bed_length_m <= 100 and 0 < cfg.bed_width_m <= 100):
        raise ConfigError(path, "world.bed_length_m", "bed sides must be in (0, 100] m")
    if len(cfg.start) != 3:
        raise ConfigError(path, "world.start", "must be [x_m, y_m, yaw_rad]")
    return cfg


def with_bed_bounds(cfg: WorldConfig) -> WorldConfig:
    """``cfg`` with ``bed_length_m``/``bed_width_m`` set to its bed file's bounding box (what
    the runtime's rectangle settings and the shipped tools expect); the bed is loaded, so a bad
    file fails here, before anything starts."""
    from raptor.bed import load_bed

    _, _, max_x, max_y = load_bed(cfg.bed_file).bounds
    return dataclasses.replace(cfg, bed_length_m=float(max_x), bed_width_m=float(max_y))


def load_world_config(path: str | Path) -> WorldConfig:
    doc = read_toml(path)
    return parse_world_config(doc, str(path))


def runtime_config(world: WorldConfig, device_paths: dict[str, str], state_dir: Path, *,
                   robot_name: str = "raptor-sim", listen: tuple[str, ...] = (),
                   connect: tuple[str, ...] = (), mode: str = "peer",
                   link_enabled: bool = True, capture_dir: Path | None = None,
                   speed: float = 1.0, replan: str | None = None) -> dict[str, Any]:
    """The ``raptor run`` configuration document for this simulated robot; ``replan``: its
    ``[blocked] replan`` (None: no ``[blocked]`` section, the runtime's default).

    The tolerances that absorb the *host's* scheduling delays (reply margin, device timeout,
    loop-overrun limit, the controllers' serial timeout) are real-time figures; on a clock
    running ``speed`` times faster, one wall millisecond of a busy CPU is ``speed`` loop
    milliseconds, so they are scaled by ``speed`` (≥ 1) to keep the same wall-time slack."""
    k = max(1.0, speed)
    def motors(maps) -> dict[str, dict[str, Any]]:
        return {f"m{i + 1}": {"side": m.side, "sign": m.sign} for i, m in enumerate(maps)}

    def roboclaw(name: str, address: int, maps) -> dict[str, Any]:
        return {"path": device_paths[name], "baudrate": 38400, "address": address,
                "serial_timeout_s": min(25.5, round(0.5 * k, 1)),
                "reply_margin_s": 0.015 * k, **motors(maps)}

    return {
        "robot": {"name": robot_name},
        "devices": {
            "roboclaw_front": roboclaw("roboclaw-front", world.front_address, world.front_map),
            "roboclaw_back": roboclaw("roboclaw-back", world.back_address, world.back_map),
            "hedgehog": {"path": device_paths["hedgehog"], "baudrate": 115200},
        },
        "geometry": {
            "wheel_diameter_m": world.wheel_diameter_m,
            "track_m": world.body.track_m,
            "encoder_counts_per_rev": world.encoder_counts_per_rev,
            "body_length_m": world.body.length_m,
            "body_width_m": world.body.width_m,
        },
        "limits": {
            "max_speed_m_s": 0.3, "max_accel_m_s2": 0.5, "max_omega_rad_s": 1.0,
            "max_alpha_rad_s2": 3.0, "max_wheel_speed_m_s": 0.45, "battery_cutoff_v": 10.5,
            "battery_cutoff_delay_s": 2.0, "max_overrun_s": 0.2 * k,
            "device_timeout_s": 0.25 * k,
        },
        "control": {},
        "mission": {
            "bed_length_m": world.bed_length_m, "bed_width_m": world.bed_width_m,
            "state_dir": str(state_dir), "initial_yaw_rad": world.start[2],
            **({"bed_file": _bed_file_ref(world.bed_file)} if world.bed_file else {}),
        },
        "estimator": {"track_slip_factor": 1.0 + world.body.turn_slip},
        "link": {"enabled": link_enabled, "mode": "client" if connect and not listen else mode,
                 "listen": list(listen), "connect": list(connect)},
        "capture": {"enabled": capture_dir is not None,
                    "directory": str(capture_dir or state_dir / "captures")},
        **({} if replan is None else {"blocked": {"replan": replan}}),
    }


def _bed_file_ref(bed_file: str) -> str:
    """The world's bed for ``[mission] bed_file`` (the robot's geofence is the mapped bed; the
    unmapped file stays the world's): a file as an absolute path, since the runtime resolves a
    relative one against the config's folder; a shipped bed's name as it is."""
    p = Path(bed_file)
    return str(p.resolve()) if p.exists() else bed_file


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write {value!r} to TOML")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _toml_value(dataclasses.asdict(value))
    raise ValueError(f"cannot write {type(value).__name__} to TOML")


def dumps_toml(doc: dict[str, Any]) -> str:
    """TOML text for a document of tables (one level of ``[a.b]`` nesting, inline tables
    below) — all the runtime config needs."""
    lines: list[str] = []

    def emit(name: str, table: dict[str, Any]) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) or name.count(".")}
        subtables = {k: v for k, v in table.items() if k not in scalars}
        lines.append(f"[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        lines.append("")
        for k, v in subtables.items():
            emit(f"{name}.{k}", v)

    for name, table in doc.items():
        emit(name, table)
    return "\n".join(lines)
