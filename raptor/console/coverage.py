"""What the camera has seen so far: the plan's footprint painted along the *estimated* path.

The console knows a robot's camera (height, field of view) and mount (the paper's x, y, α, β)
from the plan it is driving (``camera`` and ``design`` of a ``raptor.plan/1`` document). For
every pose estimate it places the footprint polygon (:func:`raptor.footprint.camera.
footprint_robot`) at that pose, takes the convex hull with the previous copy — exact for a
straight move between two samples — and rasterises it on a :class:`BedGrid` with the same
scan-line rasteriser as the true-coverage model. Turns are split into steps of at most
:data:`MAX_STEP_RAD` so the hull of two copies stays close to the swept arc; a jump longer than
:data:`MAX_JUMP_M` (a re-initialised estimator) paints only the new copy. Poses whose estimator
health is ``lost`` paint nothing.

Each update returns the newly seen cells as row runs ``[flat_start, length, ...]`` (flat index
``iy * nx + ix``), which is what the page adds to its picture; :meth:`LiveCoverage.bits` is the
whole raster for a page that connects late (packed bits, base64).
"""

from __future__ import annotations

import base64
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from raptor.footprint.coverage_raster import BedGrid, rasterise_convex

MAX_STEP_RAD = 0.1
MAX_JUMP_M = 0.5


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of a set of 2-D points (Andrew's monotone chain)."""
    pts = sorted(set(map(tuple, np.round(points, 9))))
    if len(pts) < 3:
        return np.asarray(pts, dtype=float).reshape(-1, 2)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.asarray(lower[:-1] + upper[:-1], dtype=float)


def place(poly_robot: np.ndarray, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return poly_robot @ np.array([[c, s], [-s, c]]) + np.array([x_m, y_m])


def runs(mask: np.ndarray) -> list[int]:
    """Row runs of the True cells of a (ny, nx) mask: ``[flat_start, length, ...]``."""
    ny, nx = mask.shape
    padded = np.zeros((ny, nx + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    d = np.diff(padded, axis=1)
    rs, cs = np.nonzero(d == 1)
    re, ce = np.nonzero(d == -1)
    starts = rs * nx + cs
    lengths = ce - cs
    assert (rs == re).all()
    out = np.empty(2 * len(starts), dtype=np.int64)
    out[0::2], out[1::2] = starts, lengths
    return out.tolist()


def pack_bits(mask: np.ndarray) -> str:
    """Row-major packed bits (most significant first), base64 — what the page unpacks."""
    return base64.b64encode(np.packbits(mask.astype(bool).ravel()).tobytes()).decode()


@dataclass(frozen=True)
class Footprint:
    """The camera's footprint for one plan: a CCW polygon in the robot frame, and the bed."""

    polygon_robot: np.ndarray
    bed_length_m: float
    bed_width_m: float

    @classmethod
    def of_plan(cls, doc: dict[str, Any]) -> Footprint | None:
        """The footprint of a plan document, or None when it carries no camera or design."""
        from raptor.footprint.camera import CameraModel, footprint_robot

        # a missing table reads as an empty one: its first key is then missing
        cam, design, bed = (doc.get("camera") or {}, doc.get("design") or {},
                            doc.get("bed") or {})
        try:
            camera = CameraModel(height_m=float(cam["height_m"]), fov_rad=float(cam["fov_rad"]))
            mount = tuple(float(design[k]) for k in ("x_m", "y_m", "alpha_rad", "beta_rad"))
            length_m, width_m = float(bed["length_m"]), float(bed["width_m"])
        except (KeyError, TypeError, ValueError):
            return None
        poly = footprint_robot(camera, mount)
        if len(poly) < 3:
            return None
        return cls(poly, length_m, width_m)

    def to_json(self) -> list[list[float]]:
        return [[round(float(x), 5), round(float(y), 5)] for x, y in self.polygon_robot]


class LiveCoverage:
    """The raster of what has been seen along the estimated path (see the module docstring)."""

    def __init__(self, footprint: Footprint, resolution_m: float = 0.02) -> None:
        self.footprint = footprint
        self.grid = BedGrid(footprint.bed_length_m, footprint.bed_width_m, resolution_m)
        self.covered = np.zeros((self.grid.ny, self.grid.nx), dtype=bool)
        self._last: tuple[float, float, float] | None = None

    @property
    def fraction(self) -> float:
        return float(self.covered.mean())

    def add_pose(self, x_m: float, y_m: float, yaw_rad: float) -> list[int]:
        """Paint the sweep from the previous pose to this one; returns the new cells' runs."""
        poly = self.footprint.polygon_robot
        last, self._last = self._last, (x_m, y_m, yaw_rad)
        if last is None or math.dist(last[:2], (x_m, y_m)) > MAX_JUMP_M:
            shapes = [place(poly, x_m, y_m, yaw_rad)]
        else:
            dyaw = math.remainder(yaw_rad - last[2], 2 * math.pi)
            steps = max(1, math.ceil(abs(dyaw) / MAX_STEP_RAD))
            poses = [(last[0] + (x_m - last[0]) * k / steps, last[1] + (y_m - last[1]) * k / steps,
                      last[2] + dyaw * k / steps) for k in range(steps + 1)]
            copies = [place(poly, *p) for p in poses]
            shapes = [_hull(np.vstack([a, b])) for a, b in itertools.pairwise(copies)]
        mask = rasterise_convex(self.grid, [s[None] for s in shapes if len(s) >= 3])
        new = mask & ~self.covered
        if not new.any():
            return []
        self.covered |= new
        return runs(new)

    def forget_last(self) -> None:
        """The next pose starts a new stroke (after an estimator loss or a gap)."""
        self._last = None

    def to_json(self) -> dict[str, Any]:
        g = self.grid
        return {"nx": g.nx, "ny": g.ny, "length_m": g.length_m, "width_m": g.width_m,
                "bits": pack_bits(self.covered), "fraction": self.fraction,
                "footprint_robot": self.footprint.to_json()}
