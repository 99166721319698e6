"""The robot's parameters for the planner's time and energy predictions.

Why: the planner selects and reports plans by their predicted mission time and energy
(:func:`raptor.energy.predict`). With the defaults those are a default robot's; the robot that
will drive the plan has its own limits (speeds, accelerations, turn law, the estimator's
``track_slip_factor``) and, after ``raptor energy fit``, its own energy parameters.

Two file forms are read (:func:`load_robot_config`):

* a runtime config (``raptor.toml``, as ``systemd/raptor.toml``; recognised by its
  ``[robot]`` table): validated as ``raptor run`` validates it; the limits follow from it as
  :meth:`raptor.energy.MotionLimits.from_config` derives them, the energy model is its
  ``[energy]`` table;
* the file ``raptor energy fit --out`` writes: an ``[energy]`` table alone (the limits stay the
  defaults).

Either becomes the plan request's ``robot_config`` object — ``{"limits": {...}, "energy":
{...}}``, every field of :class:`~raptor.energy.MotionLimits` and
:class:`~raptor.energy_model.EnergyModel` optional — which is what travels to the planner
service; :func:`parse_robot_config` validates that object, naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from raptor.energy import MotionLimits
from raptor.energy_model import EnergyModel
from raptor.errors import ConfigError, UsageError

KEY = "robot_config"


def _as_request(limits: MotionLimits, model: EnergyModel) -> dict[str, dict[str, float]]:
    return {"limits": dataclasses.asdict(limits), "energy": dataclasses.asdict(model)}


def load_robot_config(path: str | Path) -> dict[str, dict[str, float]]:
    """The request's ``robot_config`` from a file (see the module docstring); raises
    :class:`~raptor.errors.ConfigError` naming the file and the key."""
    path = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(path, "(file)", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(path, "(file)", "not a text file") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "(file)", f"not TOML: {exc}") from None
    if "robot" in doc:
        from raptor.config import parse_config
        cfg = parse_config(doc, path)
        return _as_request(MotionLimits.from_config(cfg), cfg.energy)
    extra = sorted(set(doc) - {"energy"})
    if extra or "energy" not in doc:
        what = f"unknown table [{extra[0]}]" if extra else "no [energy] table"
        raise ConfigError(path, extra[0] if extra else "energy",
                          f"{what}: expected a runtime config (with [robot]) or the [energy] "
                          "table `raptor energy fit` writes")
    table = doc["energy"]
    if not isinstance(table, dict):
        raise ConfigError(path, "energy", "must be a table")
    try:
        model = _build(EnergyModel, table, "energy")
    except UsageError as exc:
        raise ConfigError(path, exc.option, str(exc).split(": ", 1)[1]) from None
    return _as_request(MotionLimits(), model)


def _build(cls: type, values: Any, where: str) -> Any:
    if not isinstance(values, dict):
        raise UsageError(where, f"must be an object, got {values!r}")
    names = [f.name for f in dataclasses.fields(cls)]
    for key, value in values.items():
        if key not in names:
            raise UsageError(f"{where}.{key}", f"unknown key; allowed: {', '.join(names)}")
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise UsageError(f"{where}.{key}", f"must be a number, got {value!r}")
    try:
        return cls(**{k: float(v) for k, v in values.items()})
    except ValueError as exc:
        raise UsageError(where, str(exc)) from None


def parse_robot_config(value: Any) -> tuple[MotionLimits, EnergyModel]:
    """The request's ``robot_config`` object (absent: the defaults); errors name the key
    (``robot_config.energy.c_rr``)."""
    if value is None:
        return MotionLimits(), EnergyModel()
    if not isinstance(value, dict):
        raise UsageError(KEY, f"must be an object with limits and energy, got {value!r}")
    bad = sorted(set(value) - {"limits", "energy"})
    if bad:
        raise UsageError(f"{KEY}.{bad[0]}", "unknown key; allowed: energy, limits")
    return (_build(MotionLimits, value.get("limits", {}), f"{KEY}.limits"),
            _build(EnergyModel, value.get("energy", {}), f"{KEY}.energy"))
