"""Shared pieces of the mission tests: the example config's control section and a small plan."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from raptor.config import parse_config
from raptor.mission.controller import Command
from raptor.plan import Plan, Pose2D, Rotate, Straight, plan_from_json

EXAMPLE = Path(__file__).resolve().parents[2] / "systemd" / "raptor.toml"


@dataclasses.dataclass(frozen=True)
class NoEkf:
    pass


def example_config():
    doc = tomllib.loads(EXAMPLE.read_text())
    doc["estimator"] = {}
    return parse_config(doc, str(EXAMPLE), NoEkf)


def two_row_plan(length_m: float = 2.0, width_m: float = 1.0) -> Plan:
    """The 2 × 1 m, 2-row zig-zag of the end-to-end tests."""
    x0, x1, y0, y1 = 0.3, length_m - 0.3, 0.3, width_m - 0.3
    return plan_from_json({
        "schema": "raptor.plan/1",
        "bed": {"length_m": length_m, "width_m": width_m},
        "start": {"x_m": x0, "y_m": y0, "yaw_rad": 0.0},
        "motions": [
            {"kind": "straight", "from_m": [x0, y0], "to_m": [x1, y0], "row": 0},
            {"kind": "rotate", "at_m": [x1, y0], "heading_rad": math.pi / 2},
            {"kind": "straight", "from_m": [x1, y0], "to_m": [x1, y1], "row": None},
            {"kind": "rotate", "at_m": [x1, y1], "heading_rad": math.pi},
            {"kind": "straight", "from_m": [x1, y1], "to_m": [x0, y1], "row": 1},
        ],
    })


@dataclasses.dataclass
class KinematicPose:
    """A unicycle that does exactly what it is told: the pose the machine sees."""

    x_m: float
    y_m: float
    yaw_rad: float
    v_m_s: float = 0.0
    omega_rad_s: float = 0.0

    def apply(self, cmd: Command, dt_s: float) -> None:
        self.v_m_s, self.omega_rad_s = cmd.v_m_s, cmd.omega_rad_s
        self.yaw_rad += cmd.omega_rad_s * dt_s
        self.x_m += cmd.v_m_s * math.cos(self.yaw_rad) * dt_s
        self.y_m += cmd.v_m_s * math.sin(self.yaw_rad) * dt_s


def zigzag_rows(length_m: float, width_m: float, ys: tuple[float, ...],
                margin_m: float = 0.35) -> Plan:
    """Rows along x at ``ys`` from ``margin_m`` to ``length_m - margin_m``, driven alternately
    out and back, joined by quarter turns and straights (the replan tests' plan)."""
    x0, x1 = margin_m, length_m - margin_m
    motions: list[Straight | Rotate] = []
    for k, y in enumerate(ys):
        a, b = (x0, x1) if k % 2 == 0 else (x1, x0)
        if k:
            prev = ys[k - 1]
            motions += [Rotate((a, prev), math.pi / 2), Straight((a, prev), (a, y)),
                        Rotate((a, y), 0.0 if k % 2 == 0 else math.pi)]
        motions.append(Straight((a, y), (b, y), row=k))
    return Plan(length_m, width_m, Pose2D(x0, ys[0], 0.0), tuple(motions))


#: the replan tests' 3 × 1.8 m bed and its three rows
REPLAN_BED = (3.0, 1.8)
REPLAN_YS = (0.35, 0.9, 1.45)


def three_rows() -> Plan:
    """The replan tests' plan: three rows over :data:`REPLAN_BED` at :data:`REPLAN_YS`."""
    return zigzag_rows(*REPLAN_BED, REPLAN_YS)


def row_lengths_m(plan: Plan) -> dict[int, float]:
    """Metres of each row a plan still drives (a row cut in pieces is summed)."""
    out: dict[int, float] = {}
    for m in plan.motions:
        if isinstance(m, Straight) and m.row is not None:
            out[m.row] = out.get(m.row, 0.0) + m.length_m
    return out
